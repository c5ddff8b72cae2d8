"""Kinematic profile of the paper's base-turn approach (paper sec. 3.1, Fig. 3).

The flight is planned as four segments, each a closed-form function of time for the ground
speed ``V``, the track azimuth ``psi`` (grid, in the datum's NED axes) and the height ``H``
above the aerodrome (``H = h - h0``, h the altitude, h0 the aerodrome elevation):

=====  ==========  ==============================================================
mode   segment     kinematics
=====  ==========  ==============================================================
HH_DT  outbound    IAF -> WPT1: constant V, constant track eta1, constant descent rate
TN_DT  base turn   WPT1 -> WPT2: coordinated turn (trapezoidal turn rate: roll-in,
                   constant rate, roll-out), speed V1 -> V2 (smooth step), descent rate
                   r1 -> r_turn -> r3 (smooth steps at both ends of the turn)
HH_DT  descent     WPT2 -> level-off: constant V2, track eta2, rate r3, then a smooth
                   level-off capture (descent rate r3 -> 0)
HH_CH  level       level-off -> FAF: constant V2, track eta2, constant height H3
=====  ==========  ==============================================================

Segment durations are rounded to the truth step ``dt`` and the rates re-solved, so that every
mode switch falls on a truth sample and the truth passes *exactly* through the drawn switch
values (H1, eta1), (H2, eta2), H3. Velocity and height are continuous everywhere; the
acceleration is continuous except at the ends of the roll-in / roll-out ramps.

Horizontal position is integrated numerically (Simpson on a 1/20 dt grid) from ``V`` and
``psi``; vertical rate and acceleration are analytic.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_simpson

from shepf_ros.core.frames import GRAVITY

# Mode indices in the model-file order ("HH_CH", "TN_CH", "HH_DT", "TN_DT").
HH_CH, TN_CH, HH_DT, TN_DT = 0, 1, 2, 3


@dataclass(frozen=True)
class ProfilePlan:
    """Drawn switch values and the solved segment timing of one flight.

    Heights [m] above the aerodrome, azimuths [deg] grid/true, durations [s], rates [m/s]
    (positive down), speeds [m/s], turn rate [deg/s] (negative = left turn).
    """

    h0_above: float  # IAF height above the aerodrome
    h1: float
    eta1_deg: float
    h2: float
    eta2_deg: float
    h3: float
    t1: float  # outbound duration
    t2: float  # turn duration
    t3: float  # final descent duration (incl. the level-off capture)
    t4: float  # level flight duration
    v1: float
    v2: float
    r1: float  # outbound descent rate
    r_turn: float  # descent rate in the middle of the turn
    r3: float  # final descent rate
    turn_rate_deg_s: float
    roll_s: float
    pitch_s: float
    capture_s: float

    @property
    def switch_times(self) -> tuple[float, float, float]:
        """Times [s] of the switches m3->m4, m4->m3, m3->m1."""
        return (self.t1, self.t1 + self.t2, self.t1 + self.t2 + self.t3)

    @property
    def duration(self) -> float:
        return self.t1 + self.t2 + self.t3 + self.t4


def _smooth(s):
    """Smooth step S(s) = 3 s^2 - 2 s^3 on [0, 1] (clipped outside) and its derivative dS/ds."""
    s = np.clip(s, 0.0, 1.0)
    return 3 * s**2 - 2 * s**3, 6 * s * (1 - s)


def _round_to(value: float, dt: float) -> float:
    return max(1, round(value / dt)) * dt


def plan_profile(
    *,
    dt: float,
    h0_above: float,
    h1: float,
    eta1_deg: float,
    h2: float,
    eta2_deg: float,
    h3: float,
    v1: float,
    v2: float,
    outbound_rate: float,
    final_rate: float,
    turn_rate_deg_s: float,
    bank_limit_deg: float,
    turn_direction: str,
    roll_s: float,
    pitch_s: float,
    capture_s: float,
    level_s: float,
) -> ProfilePlan:
    """Solve the segment timing for the drawn switch values; see the module docstring.

    The turn rate is limited so that the coordinated bank ``atan(V w / g)`` stays within
    ``bank_limit_deg`` at the larger of the two speeds. Raises ``ValueError`` for an
    infeasible plan (e.g. heights not decreasing, a turn shorter than its roll ramps).
    """
    if not h0_above > h1 > h2 > h3:
        raise ValueError(f"heights must decrease IAF > WPT1 > WPT2 > level-off, got {h0_above, h1, h2, h3}")
    if min(v1, v2, outbound_rate, final_rate, turn_rate_deg_s, bank_limit_deg) <= 0:
        raise ValueError("speeds, descent rates, turn rate and bank limit must be positive")
    if turn_direction not in ("left", "right"):
        raise ValueError(f"turn_direction must be 'left' or 'right', got {turn_direction!r}")
    t1 = _round_to((h0_above - h1) / outbound_rate, dt)
    r1 = (h0_above - h1) / t1
    w_max = math.degrees(GRAVITY * math.tan(math.radians(bank_limit_deg)) / max(v1, v2))
    w_c = min(turn_rate_deg_s, w_max)
    delta = (eta1_deg - eta2_deg) % 360.0 if turn_direction == "left" else (eta2_deg - eta1_deg) % 360.0
    t2 = _round_to(delta / w_c + roll_s, dt)
    if t2 <= 2 * roll_s or t2 <= 2 * pitch_s:
        raise ValueError("turn too short for its roll / pitch transitions")
    w_c = delta / (t2 - roll_s)  # exact heading change with the rounded duration
    t3 = _round_to((h2 - h3) / final_rate + capture_s / 2, dt)
    if t3 <= capture_s:
        raise ValueError("final descent too short for its level-off capture")
    r3 = (h2 - h3) / (t3 - capture_s / 2)
    # Turn: height lost = r1 p/2 + r_turn (t2 - p) + r3 p/2 with p = pitch_s.
    r_turn = ((h1 - h2) - (r1 + r3) * pitch_s / 2) / (t2 - pitch_s)
    sign = -1.0 if turn_direction == "left" else 1.0
    return ProfilePlan(
        h0_above=h0_above, h1=h1, eta1_deg=eta1_deg, h2=h2, eta2_deg=eta2_deg, h3=h3,
        t1=t1, t2=t2, t3=t3, t4=_round_to(level_s, dt), v1=v1, v2=v2, r1=r1, r_turn=r_turn,
        r3=r3, turn_rate_deg_s=sign * w_c, roll_s=roll_s, pitch_s=pitch_s, capture_s=capture_s,
    )


@dataclass(frozen=True)
class Kinematics:
    """Planned kinematics on a time grid; all arrays (K,).

    ``V`` [m/s], ``V_dot`` [m/s^2], ``psi`` [rad, unwrapped], ``w`` [rad/s] turn rate,
    ``H`` [m] above the aerodrome, ``H_dot`` [m/s], ``H_ddot`` [m/s^2], ``mode`` (int),
    ``n``, ``e`` [m] flat-plane horizontal position from the IAF.
    """

    t: np.ndarray
    V: np.ndarray
    V_dot: np.ndarray
    psi: np.ndarray
    w: np.ndarray
    H: np.ndarray
    H_dot: np.ndarray
    H_ddot: np.ndarray
    mode: np.ndarray
    n: np.ndarray
    e: np.ndarray


def _turn_profile(plan: ProfilePlan, tau):
    """Turn rate [rad/s] and heading change [rad] at time ``tau`` [s] since WPT1 (trapezoid)."""
    w_c = math.radians(plan.turn_rate_deg_s)
    r, t2 = plan.roll_s, plan.t2
    tau = np.clip(tau, 0.0, t2)
    up = np.minimum(tau, r)  # time spent in the roll-in ramp
    down = np.clip(tau - (t2 - r), 0.0, r)  # time spent in the roll-out ramp
    w = w_c * (up / r - down / r)
    # integral: ramp-in area + constant part + ramp-out area
    dpsi = w_c * (up**2 / (2 * r) + np.clip(tau - r, 0.0, t2 - 2 * r) + down - down**2 / (2 * r))
    return w, dpsi


def _evaluate(plan: ProfilePlan, t: np.ndarray):
    """V, V_dot, psi, w, H_dot, H_ddot, mode at times ``t`` (no position); arrays (K,)."""
    ts1, ts2, ts3 = plan.switch_times
    seg = np.searchsorted(np.array([ts1, ts2, ts3]), t, side="right")  # 0..3
    V = np.empty_like(t)
    V_dot = np.zeros_like(t)
    psi = np.empty_like(t)
    w = np.zeros_like(t)
    vz = np.empty_like(t)  # descent rate -dH/dt [m/s], positive down
    vz_dot = np.zeros_like(t)
    eta1, eta2 = math.radians(plan.eta1_deg), math.radians(plan.eta2_deg)
    mode = np.array([HH_DT, TN_DT, HH_DT, HH_CH])[seg]

    a = seg == 0
    V[a], psi[a], vz[a] = plan.v1, eta1, plan.r1

    b = seg == 1
    tau = t[b] - ts1
    s, ds = _smooth(tau / plan.t2)
    V[b] = plan.v1 + (plan.v2 - plan.v1) * s
    V_dot[b] = (plan.v2 - plan.v1) * ds / plan.t2
    w[b], dpsi = _turn_profile(plan, tau)
    psi[b] = eta1 + dpsi
    p = plan.pitch_s
    s_in, ds_in = _smooth(tau / p)
    s_out, ds_out = _smooth((tau - (plan.t2 - p)) / p)
    vz[b] = plan.r1 + (plan.r_turn - plan.r1) * s_in + (plan.r3 - plan.r_turn) * s_out
    vz_dot[b] = ((plan.r_turn - plan.r1) * ds_in + (plan.r3 - plan.r_turn) * ds_out) / p

    c = seg == 2
    tau = t[c] - ts2
    cap = plan.capture_s
    s_c, ds_c = _smooth((tau - (plan.t3 - cap)) / cap)
    V[c], psi[c] = plan.v2, eta2
    vz[c] = plan.r3 * (1 - s_c)
    vz_dot[c] = -plan.r3 * ds_c / cap

    d = seg == 3
    V[d], psi[d], vz[d] = plan.v2, eta2, 0.0
    # psi must be continuous across the turn end: eta2 equals eta1 + total heading change mod 2 pi.
    unwrapped_eta2 = eta1 + _turn_profile(plan, plan.t2)[1]
    psi[c | d] = unwrapped_eta2
    return V, V_dot, psi, w, vz, vz_dot, mode


def _height(plan: ProfilePlan, t: np.ndarray) -> np.ndarray:
    """Height above the aerodrome [m] at ``t``: closed-form integral of the descent rate."""
    ts1, ts2, ts3 = plan.switch_times
    H = np.empty_like(t)
    a = t < ts1
    H[a] = plan.h0_above - plan.r1 * t[a]
    b = (t >= ts1) & (t < ts2)
    tau = t[b] - ts1
    p = plan.pitch_s
    H[b] = plan.h1 - (plan.r1 * tau + (plan.r_turn - plan.r1) * _int_smooth(tau, 0.0, p)
                      + (plan.r3 - plan.r_turn) * _int_smooth(tau, plan.t2 - p, p))
    c = (t >= ts2) & (t < ts3)
    tau = t[c] - ts2
    H[c] = plan.h2 - plan.r3 * (tau - _int_smooth(tau, plan.t3 - plan.capture_s, plan.capture_s))
    H[t >= ts3] = plan.h3
    return H


def _int_smooth(tau, start: float, width: float):
    """Integral over [0, tau] of S((x - start) / width) dx [s] (S the smooth step)."""
    s = np.clip((tau - start) / width, 0.0, 1.0)
    inside = width * (s**3 - s**4 / 2)  # integral of 3s^2 - 2s^3 is s^3 - s^4/2
    return inside + np.maximum(tau - start - width, 0.0)


def kinematics(plan: ProfilePlan, dt: float, substeps: int = 20) -> Kinematics:
    """Evaluate the plan on the truth grid ``t = 0, dt, ..., duration`` (inclusive)."""
    k = round(plan.duration / dt)
    t = np.arange(k + 1) * dt  # (K,)
    fine = np.linspace(0.0, t[-1], k * substeps + 1)  # (K*substeps+1,)
    Vf, _, psif, *_ = _evaluate(plan, fine)
    n = cumulative_simpson(Vf * np.cos(psif), x=fine, initial=0.0)[::substeps]
    e = cumulative_simpson(Vf * np.sin(psif), x=fine, initial=0.0)[::substeps]
    V, V_dot, psi, w, vz, vz_dot, mode = _evaluate(plan, t)
    return Kinematics(t=t, V=V, V_dot=V_dot, psi=psi, w=w, H=_height(plan, t), H_dot=-vz,
                      H_ddot=-vz_dot, mode=mode, n=n, e=e)
