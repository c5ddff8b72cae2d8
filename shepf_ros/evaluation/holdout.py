"""Held-out fixes: how well a track predicts real fixes it was not given.

Real recordings have no truth, so a track is judged by the fixes it did not see. Two protocols
(issue 16), both on the fix stamps [s]:

* :func:`every_nth` holds out every ``n``-th fix (its position only: the baro altitude and the
  velocity of that stamp stay);
* :func:`periodic_gaps` removes ``gap_s`` of every ``period_s`` (every input) and asks for the
  fixes inside the gaps.

A track predicts a held-out fix by linear interpolation in time between its estimates
(:func:`interpolate_track`), where it has estimates: not before its first, after its last or
inside a hole (estimates further apart than the replay's input timeout: the product restarted
there and says so); the baseline is the straight line in time between the neighbouring kept
fixes (:func:`straight_line`). Positions are horizontal (n, e) [m] in one local frame
(the replay's ``map_ned``); :func:`distance_stats` summarises the horizontal distances.
"""
from __future__ import annotations

import numpy as np

FAR_M = 500.0  # an estimate this far from the line between the fixes around it is an excursion
FAR_BRACKET_S = 30.0  # ... where those fixes are at most this far apart [s]


def every_nth(t: np.ndarray, n: int = 5, offset: int = 0) -> np.ndarray:
    """(K,) bool: True for every ``n``-th fix of ``t`` (K,) in stamp order, from index ``offset``;
    the first and the last fix are always kept (a held-out fix needs neighbours on both sides)."""
    t = np.asarray(t, dtype=float)
    if n < 2:
        raise ValueError(f"hold out every n-th fix needs n >= 2, got {n}")
    held = np.zeros(t.size, dtype=bool)
    order = np.argsort(t, kind="stable")
    held[order[offset::n]] = True
    if t.size:
        held[order[0]] = held[order[-1]] = False
    return held


def periodic_gaps(t: np.ndarray, t0: float, gap_s: float = 10.0, period_s: float = 60.0,
                  start_s: float = 50.0) -> np.ndarray:
    """(K,) bool: True for stamps ``t`` (K,) [s] inside the gaps ``[t0 + start_s + k period_s,
    ... + gap_s)``, k = 0, 1, ... (the first gap after ``start_s``, so the filter has started)."""
    t = np.asarray(t, dtype=float)
    if not 0.0 < gap_s < period_s:
        raise ValueError(f"gap {gap_s} s must be in (0, period {period_s} s)")
    phase = np.mod(t - t0 - start_s, period_s)
    return (t - t0 >= start_s) & (phase < gap_s)


def interpolate_track(track_t: np.ndarray, track_x: np.ndarray, t: np.ndarray,
                      max_gap_s: float | None = None, withheld_t: np.ndarray | None = None) -> np.ndarray:
    """(Q, k) positions of the track (T,) stamps, (T, k) positions (n, e [, d] [m]) at the query
    stamps ``t`` (Q,), linear in time between estimates; NaN outside the track's span, where the
    estimates around a stamp are more than ``max_gap_s`` [s] apart, and where the track left out
    estimates between them (``withheld_t``, sorted stamps: a refuted start, ``FilterPass``):
    holes in the track."""
    track_t, track_x, t = np.asarray(track_t, float), np.asarray(track_x, float), np.asarray(t, float)
    out = np.full((t.size, track_x.shape[1]), np.nan)
    if track_t.size < 2:
        return out
    inside = (t >= track_t[0]) & (t <= track_t[-1])
    k = np.searchsorted(track_t, t, side="left")  # (Q,) the first estimate at or after t
    on_estimate = track_t[np.clip(k, 0, track_t.size - 1)] == t
    k = np.clip(k, 1, track_t.size - 1)
    before, after = track_t[k - 1], track_t[k]  # (Q,) the estimates around t
    if max_gap_s is not None:
        inside &= on_estimate | (after - before <= max_gap_s)
    if withheld_t is not None and len(withheld_t):
        w = np.asarray(withheld_t, float)
        left_out = np.searchsorted(w, after, side="left") - np.searchsorted(w, before, side="right")
        inside &= on_estimate | (left_out == 0)
    for j in range(track_x.shape[1]):
        out[inside, j] = np.interp(t[inside], track_t, track_x[:, j])
    return out


def straight_line(kept_t: np.ndarray, kept_ne: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The baseline: (Q, 2) n, e [m] on the straight line in time between the kept fixes (K,)
    stamps, (K, 2) positions that neighbour each query stamp ``t`` (Q,); NaN outside their span."""
    return interpolate_track(kept_t, kept_ne, t)


def line_span(kept_t: np.ndarray, kept_ne: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(Q,) distance [m] between the two kept fixes (K,) stamps, (K, 2) n, e that the straight
    line runs between at each query stamp ``t`` (Q,); NaN outside their span. A held-out fix
    within a small share of it from the line lies on the line: a position a source interpolated,
    not measured (``benchmarks/realdata_holdout.py``)."""
    kept_t, kept_ne, t = np.asarray(kept_t, float), np.asarray(kept_ne, float), np.asarray(t, float)
    out = np.full(t.size, np.nan)
    if kept_t.size < 2:
        return out
    inside = (t >= kept_t[0]) & (t <= kept_t[-1])
    after = np.clip(np.searchsorted(kept_t, t[inside], side="right"), 1, kept_t.size - 1)
    out[inside] = np.hypot(*(kept_ne[after] - kept_ne[after - 1]).T)
    return out


def distance_stats(predicted_ne: np.ndarray, fixes_ne: np.ndarray) -> dict[str, float]:
    """Horizontal distances (Q,) between predictions and held-out fixes, both (Q, 2) [m]:
    ``median``, ``rms``, ``p99`` [m] and ``count`` over the finite pairs (NaN where none)."""
    d = np.hypot(*(np.asarray(predicted_ne, float) - np.asarray(fixes_ne, float)).T)
    d = d[np.isfinite(d)]
    if not d.size:
        return {"median": np.nan, "rms": np.nan, "p99": np.nan, "count": 0}
    return {"median": float(np.median(d)), "rms": float(np.sqrt(np.mean(d**2))),
            "p99": float(np.percentile(d, 99)), "count": int(d.size)}


def excursions(track_t: np.ndarray, track_ne: np.ndarray, fix_t: np.ndarray, fix_ne: np.ndarray) -> int:
    """Estimates (T,) stamps, (T, 2) n, e [m] more than :data:`FAR_M` from the straight line
    between the fixes (K,) stamps, (K, 2) around them, counted where those fixes are at most
    :data:`FAR_BRACKET_S` apart (across a longer gap no fix says where the aircraft was)."""
    track_t, fix_t = np.asarray(track_t, float), np.asarray(fix_t, float)
    if fix_t.size < 2:
        return 0
    after = np.clip(np.searchsorted(fix_t, track_t), 1, fix_t.size - 1)
    short = fix_t[after] - fix_t[after - 1] <= FAR_BRACKET_S
    inside = (track_t >= fix_t[0]) & (track_t <= fix_t[-1]) & short
    off = np.asarray(track_ne, float)[inside] - straight_line(fix_t, fix_ne, track_t[inside])
    return int(np.sum(np.hypot(*off.T) > FAR_M))
