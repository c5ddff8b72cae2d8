"""Helpers shared by the new core's tests: the scratch driver's tick generator, cached flights,
and a linear two-mode hybrid setup (a duck-typed linear observer, its FilterPy twins).

The step from t_prev to t uses the inputs at t_prev (the driver's convention): ``ticks`` yields
``(stamp, u, y)`` with ``u`` the latest velocity / IMU samples *at or before* ``stamp``; the
caller steps with the ``u`` of the previous tick.
"""
from __future__ import annotations

import functools
from itertools import groupby

import numpy as np

from shepf_ros.core import noise
from shepf_ros.core.types import Measurement

try:  # the sample types may move from io to estimation
    from shepf_ros.estimation.samples import AltitudeSample, FixSample, ImuSample, VelocitySample
except ImportError:  # pragma: no cover - the current location
    from shepf_ros.io.samples import AltitudeSample, FixSample, ImuSample, VelocitySample


def ticks(flight):
    """(stamp, u (6,) or None, y Measurement or None) per distinct stamp of a simulated flight."""
    v = a = None
    for stamp, group in groupby(flight.samples(), key=lambda s: s.stamp):
        y = None
        vel = acc = None
        for s in group:
            if isinstance(s, VelocitySample):
                v = vel = np.asarray(s.v_ned, float)
            elif isinstance(s, ImuSample):
                a = acc = np.asarray(s.a_ned, float)
            elif isinstance(s, FixSample):
                m = Measurement.fix(s.lat_deg, s.lon_deg, s.alt_m)
                y = m if y is None else m.merge(y)
            elif isinstance(s, AltitudeSample):
                m = Measurement.baro(s.alt_m)
                y = m if y is None else y.merge(m)
        extra = ([Measurement.track(vel)] if vel is not None else []) + \
                ([Measurement.imu(acc)] if acc is not None else [])
        for m in extra:
            y = m if y is None else y.merge(m)
        u = None if v is None or a is None else np.concatenate([v, a])
        yield stamp, u, y


def run_estimator(est, flight, t_end=None, on_step=None, t_start=None):
    """Drive ``est`` over ``flight`` as the scratch driver does: initialise from the first fix
    with a height (and inputs) at or after ``t_start``, then step from t_prev to t with the
    inputs of t_prev.
    ``on_step(t, estimate, y)`` is called after every step. Returns the list of estimates."""
    out = []
    u_prev = None
    for t, u, y in ticks(flight):
        if t_end is not None and t > t_end:
            break
        if not est.initialized:
            if t_start is not None and t < t_start:
                continue
            if u is not None and y is not None and y.has_fix and np.isfinite(y.h_m):
                est.initialize_from_fix(t, y, u)
                u_prev = u
            continue
        e = est.step(t, u_prev, y)
        out.append(e)
        if on_step is not None:
            on_step(t, e, y)
        if u is not None:
            u_prev = u
    return out


@functools.lru_cache(maxsize=8)
def flight(scale: float = 0.5, seed: int = 0, **changes):
    """A simulated base-turn flight (cached: tests must not modify it)."""
    from dataclasses import replace

    from shepf_ros.sim.simulator import SimConfig, simulate_flight

    cfg = SimConfig().scaled(scale)
    if changes:
        cfg = replace(cfg, **changes)
    return simulate_flight(cfg, seed)



# ------------------------------------------------------------------ a linear two-mode hybrid
# A vehicle with zero horizontal velocity that is either level or descending. The process is
# then exactly linear, so the hybrid engines can be compared with linear Kalman filters:
# * zero horizontal velocity: the horizontal step (V dt along psi, nonlinear in psi) vanishes,
#   since the ground speed is below dynamics.V_MIN;
# * the great-circle projection: its input map keeps the vertical as d = h0 - h, i.e. its last
#   row and column are (0, 0, 1), so the vertical input moves d alone, by v_d dt + a_d dt^2 / 2,
#   wherever the vehicle is (in the tangent plane the map would tilt the vertical input into n
#   and e by a position-dependent angle);
# * the measurement is made linear by a duck-typed observer (LinearObserver) in place of
#   observation.Observer: (n, e, h = -d) read from a Measurement's (lat_deg, lon_deg, h_m).
DT_LIN = 0.1
Q_LIN = {"horizontal": 5.0, "level": 0.2, "vertical": 1.0, "heading_hold": 1e-5}  # per second
R_LIN = np.array([4.0, 4.0, 9.0])
H_LIN = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0]])
P0_LIN = np.array([9.0, 9.0, 9.0, 1e-4])
X0_LIN = np.array([10.0, -20.0, -1500.0, 1.0])


class LinearObserver:
    """What bank.update (layout, rows, value, predict) and the guard features (projection)
    use of an Observer, linear."""

    projection = "great_circle"  # guard feature "down" is then the state's d itself

    def __init__(self, layout):
        self.layout = layout

    @staticmethod
    def rows(y, A, v_input):
        return y.rows

    @staticmethod
    def value(y, rows):
        return np.array([y.lat_deg, y.lon_deg, y.h_m])[: rows.size]

    @staticmethod
    def predict(X, y, rows, A, v_input):
        return X @ H_LIN[: rows.size].T


def linear_model(rates=None, modes=("LEVEL", "DESC"), transitions=None, terminal=None, process=None):
    from shepf_ros.core.model_file import parse_model

    vertical = {"LEVEL": "constant_height", "DESC": "descent"}
    doc = {
        "datum": {"lat_deg": 29.3, "lon_deg": 90.9, "h_m": 0.0},
        "projection": "great_circle",
        "dt_nominal": DT_LIN,
        "track_measurement": False,
        "modes": [{"name": m, "lateral": "heading_hold", "vertical": vertical[m]} for m in modes],
        "initial_mode": modes[0],
        "noise": {"P0": {"position": P0_LIN[:3].tolist(), "psi": float(P0_LIN[3])},
                  "velocity_var": [0.0, 0.0, 0.0], "R0": R_LIN.tolist(),
                  "process": dict(Q_LIN) if process is None else dict(process)},
    }
    if rates is not None:
        doc["imm_rates"] = rates
    if transitions is not None:
        doc["transitions"] = transitions
    if terminal is not None:
        doc["terminal_modes"] = list(terminal)
    return parse_model(doc)


def step_config(model, particles=None, adaptive=False, constant_rates=True):
    """The FilterConfig of a bare bank step (imm.step, rbpf.step) with the model file's settings."""
    from shepf_ros.core.filter_config import FilterConfig

    return FilterConfig("test", particles, adaptive, constant_rates, model.filter_defaults)


def linear_context(u, dt=DT_LIN):
    """StepContext with the great-circle input map at the datum (exactly (0, 0, 1) vertically)."""
    from shepf_ros.core.bank import StepContext
    from shepf_ros.core.dynamics import input_map
    from shepf_ros.core.geodesy import Datum

    A = input_map("great_circle", 29.3, 90.9, 0.0, Datum(29.3, 90.9, 0.0))
    return StepContext(np.asarray(u, float), dt, A, A)


def mode_noise(mode, dt=DT_LIN):
    """Process noise covariance (4, 4) of a mode over dt, from the model's densities."""
    q_d = Q_LIN["level"] if mode == "LEVEL" else Q_LIN["vertical"]
    return np.diag([Q_LIN["horizontal"], Q_LIN["horizontal"], q_d, Q_LIN["heading_hold"]]) * dt


def kalman_filter(mode, x0=X0_LIN, P0=None, dt=DT_LIN):
    """FilterPy KalmanFilter twin of one mode: F = I, B the vertical input (descent only)."""
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=4, dim_z=3, dim_u=6)
    B = np.zeros((4, 6))
    if mode == "DESC":
        B[2, 2], B[2, 5] = dt, 0.5 * dt * dt
    kf.x = np.array(x0, float).copy()
    kf.P = np.diag(P0_LIN) if P0 is None else P0.copy()
    kf.F, kf.B, kf.H = np.eye(4), B, H_LIN.copy()
    kf.Q, kf.R = mode_noise(mode, dt), np.diag(R_LIN)
    return kf


def switching_truth(seed, steps=200, descent=(60, 130), v_d=6.0):
    """Level, descent at v_d, level again: inputs u (6,) and measurements z = (n, e, h)."""
    rng = np.random.default_rng(seed)
    x = X0_LIN.copy()
    out = []
    for k in range(steps):
        u = np.array([0.0, 0.0, v_d, 0.0, 0.0, 0.0])
        mode = "DESC" if descent[0] <= k < descent[1] else "LEVEL"
        if mode == "DESC":
            x[2] += v_d * DT_LIN
        x = x + np.sqrt(np.diag(mode_noise(mode))) * rng.standard_normal(4)
        z = H_LIN @ x + np.sqrt(R_LIN) * rng.standard_normal(3)
        out.append((u, z))
    return out


def metric_fix(z):
    """A Measurement carrying the linear observer's (n, e, h) in its (lat, lon, h) fields."""
    return Measurement.fix(z[0], z[1], z[2])


def smoothed_arrays(rec):
    """A smoother recorder's smoothed track as arrays: t (T,), x (T, n), P (T, n, n), mode
    probabilities (T, M)."""
    out = rec.smooth()
    return (np.array([s.t for s in out]), np.array([s.x for s in out]), np.array([s.P for s in out]),
            np.array([s.mode_probabilities for s in out]))


def feed_fixes(ns, t, p, velocity):
    """Fixes at stamps t (N,) [s] and positions p (N, 2) [m] (model frame n, e) to the noise
    state ``ns`` as an estimator's step does: the input velocity (2,) [m/s] in steps of a fifth
    of each interval, then the fix (``noise.observe_fix_position``, ``noise.observe_fix``)."""
    for k in range(len(t)):
        if k:
            h = (t[k] - t[k - 1]) / 5
            for _ in range(5):
                ns = noise.advance_input(ns, velocity, h)
        ns = noise.observe_fix_position(ns, float(t[k]), p[k])
        ns = noise.observe_fix(ns, float(t[k]))
    return ns
