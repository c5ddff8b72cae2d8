"""A held velocity bridged in the smoothed track: the cubic Hermite between the ends of a hold.

While no velocity sample comes (a gap in the data), the filter holds the last one and widens
the position's process noise as an integrated random walk would (``noise.held_velocity_variance``:
q_a ((h + dt)^3 - h^3) / 3 per step after h seconds of hold). That is the right marginal
variance, but the filter's state has no velocity error, so the smoother's backward pass treats
those increments as independent: it puts the correction that the first fix after the gap
brings in proportion to their running sum, ~h^3, nearly all of it at the end of the hold (on a
real PX4 gap: 12 m off half-way, where a straight line between the fixes is 1 m off).

Under the same model (the velocity a random walk of intensity q_a from its last sample), the
position in a hold given the position and velocity at both of its ends has as mean the cubic
Hermite between them, whatever q_a (the integrated Wiener process's bridge: its mean is the
cubic spline; Wahba 1978). :func:`bridge_holds` puts that mean in place of the smoothed north
and east inside every hold without a used fix, from the smoothed positions at its ends and the
velocities read there, and the track azimuth from its direction. Height, covariances and mode
probabilities stay the smoother's. Numpy only.
"""
from __future__ import annotations

import numpy as np

from .state import TWO_PI

MIN_TURN_SPEED = 0.5  # [m/s] below this the bridge's direction is no track azimuth (dynamics.V_MIN)


def hermite(t0: float, p0: np.ndarray, v0: np.ndarray, t1: float, p1: np.ndarray, v1: np.ndarray,
            t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cubic with position p0 (D,) and velocity v0 (D,) at t0 [s] and p1, v1 at t1 > t0, at
    times t (K,): positions (K, D) and velocities (K, D)."""
    span = t1 - t0
    s = ((np.asarray(t, dtype=float) - t0) / span)[:, None]  # (K, 1)
    s2, s3 = s * s, s * s * s
    p = ((2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * span * v0
         + (3 * s2 - 2 * s3) * p1 + (s3 - s2) * span * v1)
    v = (6 * s2 - 6 * s) / span * (p0 - p1) + (3 * s2 - 4 * s + 1) * v0 + (3 * s2 - 2 * s) * v1
    return p, v


def hold_runs(held_s: np.ndarray, fix_used: np.ndarray, segment: np.ndarray) -> list[tuple[int, int]]:
    """The holds to bridge, as (s, e) step indices: steps s + 1 .. e - 1 read a held velocity
    (``held_s`` (T,) > 0 [s]: step k's velocity, read at step k - 1's time, was that long after
    its sample), step e does not, no step in s + 1 .. e - 1 used a fix (``fix_used`` (T,) bool)
    and step e did (a hold whose first fix after it was gated ends on a position that is no
    better than the hold's: nothing to bridge to), and s .. e are one filter run (``segment``
    (T,) int, the same)."""
    runs = []
    T = held_s.shape[0]
    k = 1
    while k < T:
        if held_s[k] <= 0.0:
            k += 1
            continue
        a = k
        while k < T and held_s[k] > 0.0:
            k += 1
        s, e = a - 1, k  # k: the first step after the run that does not hold (T: none)
        if e < T and fix_used[e] and not fix_used[a:e].any() and segment[s] == segment[e]:
            runs.append((s, e))
    return runs


def bridge_holds(t: np.ndarray, x: np.ndarray, v_read: np.ndarray, held_s: np.ndarray,
                 fix_used: np.ndarray, segment: np.ndarray) -> np.ndarray:
    """The smoothed states ``x`` (T, 4+) n, e, d [m], psi [rad] at steps ``t`` (T,) [s] with the
    north and east inside every hold (:func:`hold_runs`) replaced by the Hermite bridge, psi by
    its direction (where it moves faster than ``MIN_TURN_SPEED``); a copy.
    ``v_read`` (T,) x 3: the velocity [m/s] (n, e, d) read at the start of each step (step k's:
    the velocity at step k - 1's time)."""
    out = np.array(x, dtype=float, copy=True)
    T = t.shape[0]
    for s, e in hold_runs(held_s, fix_used, segment):
        v0 = v_read[s + 1, :2]  # read at t[s]
        v1 = v_read[e + 1, :2] if e + 1 < T and segment[e + 1] == segment[e] else v_read[e, :2]
        inner = slice(s + 1, e)
        p, v = hermite(t[s], out[s, :2], v0, t[e], out[e, :2], v1, t[inner])
        out[inner, :2] = p
        moving = np.hypot(v[:, 0], v[:, 1]) > MIN_TURN_SPEED
        psi = np.mod(np.arctan2(v[:, 1], v[:, 0]), TWO_PI)
        out[inner, 3] = np.where(moving, psi, out[inner, 3])
    return out
