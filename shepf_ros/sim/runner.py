"""Drive one estimator (or the raw fix conversion) over one simulated flight, and score it.

The estimator is stepped at every distinct input/measurement stamp, in stamp order: the
velocity and acceleration samples update the latest input ``u`` (6,) (local NED axes), a fix
becomes ``Measurement.fix``, a barometric altitude ``Measurement.height``; a stamp without a
measurement gives one time-update-only step, a stamp with both a fix and an altitude two steps
(the second with dt = 0). It is initialised from the first
fix with ``initialize_from_fix``. One estimate per distinct stamp (the last step's) is kept.

The raw fix conversion (no filter) converts each fix to NED with the model's projection and
takes the azimuth from the latest velocity sample rotated into the datum's axes; it is scored
at the fix times only (it has no estimate in between).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from itertools import groupby

import numpy as np

from shepf_ros.core.estimators import make_estimator
from shepf_ros.core.geodesy import geodetic_to_ned, great_circle_geodetic_to_ned, rotate_local_ned_to_datum
from shepf_ros.core.model_file import HybridModel
from shepf_ros.core.types import Measurement
from shepf_ros.estimation.samples import AltitudeSample, FixSample, ImuSample, VelocitySample
from shepf_ros.sim import metrics
from shepf_ros.sim.regimes import FilterNoise
from shepf_ros.sim.simulator import SimulatedFlight


@dataclass
class Trace:
    """Estimates of one method on one flight: ``t`` (T,) [s], ``x`` (T, 4), ``alpha`` (T, M) mode
    probabilities (None for the raw conversion), ``map_mode`` (T,) (None likewise), the wall
    time of all ``step`` calls [s], their number, and the estimator's downdate fallbacks."""

    t: np.ndarray
    x: np.ndarray
    alpha: np.ndarray | None
    map_mode: np.ndarray | None
    wall_s: float
    steps: int
    fallbacks: int = 0


def _ticks(flight: SimulatedFlight):
    """Yield (stamp, u (6,) or None, measurements) per distinct stamp, in stamp order.

    ``u`` holds the latest velocity and acceleration (None until both have arrived);
    ``measurements`` lists the Measurements of that stamp, a fix before an altitude.
    """
    v = a = None
    for stamp, group in groupby(flight.samples(), key=lambda s: s.stamp):
        meas = []
        for s in group:
            if isinstance(s, VelocitySample):
                v = s.v_ned
            elif isinstance(s, ImuSample):
                a = s.a_ned
            elif isinstance(s, FixSample):
                meas.insert(0, Measurement.fix(s.lat_deg, s.lon_deg, s.alt_m))
            elif isinstance(s, AltitudeSample):
                meas.append(Measurement.height(s.alt_m))
        u = None if v is None or a is None else np.concatenate([v, a])
        yield stamp, u, meas


def run_estimator(flight: SimulatedFlight, model: HybridModel, method: str, particles: int, seed: int,
                  noise: FilterNoise) -> Trace:
    """Run ``method`` on ``flight`` (see the module docstring)."""
    est = make_estimator(model, method, particles, seed=seed, datum=flight.datum, Q0=noise.Q0, R0=noise.R0)
    ts, xs, alphas = [], [], []
    wall, steps = 0.0, 0
    for stamp, u, meas in _ticks(flight):
        if u is None:
            continue
        if not est.initialized:
            if meas and meas[0].present.all():
                est.initialize_from_fix(stamp, meas[0], u)
            continue
        t0 = time.perf_counter()
        for y in meas or [None]:
            e = est.step(stamp, u, y)
            steps += 1
        wall += time.perf_counter() - t0
        ts.append(stamp)
        xs.append(e.x)
        alphas.append(e.mode_probabilities)
    if not ts:
        raise ValueError("the flight has no fix after its first inputs: nothing to estimate")
    alpha = np.array(alphas)  # (T, M)
    return Trace(np.array(ts), np.array(xs), alpha, np.argmax(alpha, axis=1), wall, steps,
                 est.downdate_fallbacks)


def run_raw(flight: SimulatedFlight, projection: str) -> Trace:
    """The raw fix conversion (see the module docstring)."""
    to_ned = geodetic_to_ned if projection == "tangent_plane" else great_circle_geodetic_to_ned
    ts, xs = [], []
    t0 = time.perf_counter()
    for stamp, u, meas in _ticks(flight):
        if u is None or not meas or not meas[0].present.all():
            continue
        lat, lon, h = meas[0].values
        n, e, d = to_ned(lat, lon, h, flight.datum)
        v = rotate_local_ned_to_datum(u[:3], lat, lon, flight.datum)
        ts.append(stamp)
        xs.append([n, e, d, math.atan2(v[1], v[0]) % (2 * math.pi)])
    wall = time.perf_counter() - t0
    return Trace(np.array(ts), np.array(xs, float), None, None, wall, len(ts))


def score(trace: Trace, flight: SimulatedFlight, projection: str, conv_threshold_m: float,
          conv_hold_s: float) -> dict:
    """Metrics of one trace (see :mod:`shepf_ros.sim.metrics`); JSON-ready floats and lists.

    Convergence uses the 3-D position error. Mode metrics are NaN for the raw conversion.
    """
    x_true = flight.truth_at(trace.t, projection)
    err = metrics.state_errors(trace.x, x_true)
    out = {
        "mse": metrics.mse_per_state(err).tolist(),
        "rmse": metrics.rmse_per_state(err).tolist(),
        "convergence_s": metrics.convergence_time(trace.t, np.linalg.norm(err[:, :3], axis=1),
                                                  conv_threshold_m, conv_hold_s),
        "ms_per_step": 1000.0 * trace.wall_s / max(trace.steps, 1),
        "steps": trace.steps,
        "fallbacks": trace.fallbacks,
    }
    if trace.map_mode is None:
        out.update(mode_episodes=math.nan, mode_wrong_fraction=math.nan,
                   delays_s=[math.nan] * len(flight.switch_times))
    else:
        true_mode = flight.mode_at(trace.t)
        out.update(
            mode_episodes=metrics.wrong_mode_episodes(trace.map_mode, true_mode),
            mode_wrong_fraction=metrics.wrong_mode_fraction(trace.map_mode, true_mode),
            delays_s=metrics.transition_delays(trace.t, trace.map_mode, flight.t, flight.mode_true).tolist(),
        )
    return out
