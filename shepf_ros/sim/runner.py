"""Run one method (or the raw fixes, or the limit) over one simulated flight, and score it.

The estimators run through :class:`shepf_ros.estimation.pipeline.EstimationPipeline`, the same
driver as the node and the replay: one step per sample stamp with every measurement of that
stamp, time updates on the 10 Hz grid between. The samples are passed without their own
covariance (see :mod:`shepf_ros.sim.regimes`).

The raw fix conversion (no filter) converts each fix to NED and takes the azimuth from the
velocity sample of the same stamp; it is scored at the fix times only. The limit rows come from
:mod:`shepf_ros.sim.limit` (an independent Kalman filter and RTS smoother from the true
statistics) on the same samples. :func:`run_estimator_smoothed` also records the filter's steps
and smooths them (``core/smoother.py``): the "... + smoother" rows beside "limit: smoother".
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from shepf_ros.core import smoother
from shepf_ros.core.estimators import make_recording_estimator
from shepf_ros.core.geodesy import projection_to_ned, rotate_local_ned_to_datum
from shepf_ros.core.hybrid_model import HybridModel
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.pipeline import EstimationPipeline
from shepf_ros.estimation.samples import (
    COVARIANCE_TYPE_UNKNOWN,
    AltitudeSample,
    FixSample,
    Sample,
    VelocitySample,
)
from shepf_ros.sim import limit, metrics
from shepf_ros.sim.simulator import SimulatedFlight

DIVERGED_M = 50.0  # a run whose 3-D position error ever exceeds this has diverged
SETTLE_S = 60.0  # "after the first 60 s"
INPUT_TIMEOUT_S = 30.0  # the surveillance gaps (<= 20 s) are predicted through, not restarted


@dataclass
class Trace:
    """Estimates of one method on one flight, at its step times ``t`` (T,) [s]:
    ``x`` (T, 4) n, e, d [m], psi [rad]; ``P`` (T, 4, 4) or None; ``alpha`` (T, M) mode
    probabilities, ``map_mode`` (T,) (None without modes); ``nis`` (T,) NIS per measured row
    (NaN without a measurement); ``n_eff`` / ``particles`` (T,) of the particle method; the
    wall time of the run [s], the number of steps, fallbacks and filter restarts."""

    t: np.ndarray
    x: np.ndarray
    P: np.ndarray | None = None
    alpha: np.ndarray | None = None
    map_mode: np.ndarray | None = None
    nis: np.ndarray | None = None
    n_eff: np.ndarray | None = None
    particles: np.ndarray | None = None
    wall_s: float = 0.0
    steps: int = 0
    fallbacks: int = 0
    restarts: int = 0


def bare_samples(flight: SimulatedFlight) -> list[Sample]:
    """The flight's samples with the fixes' and altitudes' reported variances removed."""
    out: list[Sample] = []
    for s in flight.samples():
        if isinstance(s, FixSample):
            s = dataclasses.replace(s, covariance_enu=None, covariance_type=COVARIANCE_TYPE_UNKNOWN)
        elif isinstance(s, AltitudeSample):
            s = dataclasses.replace(s, var_m2=None)
        out.append(s)
    return out


def run_estimator(flight: SimulatedFlight, model: HybridModel, method: str, particles: int, seed: int,
                  estimator_factory=None) -> Trace:
    """Run ``method`` on ``flight`` through the pipeline (module docstring)."""
    estimates, pipe, wall = _run_pipeline(flight, model, method, particles, seed, estimator_factory)
    return _trace(estimates, pipe, wall)


def run_estimator_smoothed(flight: SimulatedFlight, model: HybridModel, method: str, particles: int,
                           seed: int) -> tuple[Trace, Trace]:
    """``method`` on ``flight`` with its steps recorded, then smoothed: the filter's trace (the
    same as :func:`run_estimator`'s) and the smoother's (its wall time: the backward pass)."""
    factory = make_recording_estimator
    estimates, pipe, wall = _run_pipeline(flight, model, method, particles, seed, factory)
    rec = smoother.SmoothingRecorder(model.layout, model.mode_names)
    for e in estimates:
        rec.add_estimate(e)
    t0 = time.perf_counter()
    sm = rec.smooth()
    wall_s = time.perf_counter() - t0
    alpha = np.array([s.mode_probabilities for s in sm])
    smoothed = Trace(t=np.array([s.t for s in sm]), x=np.array([s.x[:4] for s in sm]),
                     P=np.array([s.P[:4, :4] for s in sm]), alpha=alpha, map_mode=np.argmax(alpha, axis=1),
                     wall_s=wall_s, steps=len(sm), restarts=int(sum(pipe.restarts.values())))
    return _trace(estimates, pipe, wall), smoothed


def _run_pipeline(flight, model, method, particles, seed, estimator_factory):
    d = flight.datum
    params = EstimatorParams(datum=[d.lat_deg, d.lon_deg, d.h_m], method=method, particles=max(particles, 2),
                             seed=seed, rate_hz=10.0, input_timeout_s=INPUT_TIMEOUT_S,
                             future_tolerance_s=3600.0, buffer_limit=10**6)
    pipe = EstimationPipeline(params, model=model, estimator_factory=estimator_factory)
    samples = bare_samples(flight)
    t0 = time.perf_counter()
    estimates = pipe.run(samples)
    wall = time.perf_counter() - t0
    if not estimates:
        raise ValueError(f"{method}: no estimate ({dict(pipe.stats)})")
    return estimates, pipe, wall


def _trace(estimates, pipe, wall) -> Trace:
    alpha = np.array([e.mode_probabilities for e in estimates])
    nis = np.array([np.nan if e.innovation_nis is None else e.innovation_nis for e in estimates])
    rows = np.array([e.diagnostics.get("rows", 0) for e in estimates], float)
    return Trace(
        t=np.array([e.t for e in estimates]), x=np.array([e.x[:4] for e in estimates]),
        P=np.array([e.P[:4, :4] for e in estimates]), alpha=alpha, map_mode=np.argmax(alpha, axis=1),
        nis=np.where(rows > 0, nis / np.maximum(rows, 1), np.nan),
        n_eff=np.array([e.diagnostics.get("n_eff", 1.0) for e in estimates]),
        particles=np.array([e.diagnostics.get("particles", 0) for e in estimates]),
        wall_s=wall, steps=len(estimates),
        fallbacks=int(estimates[-1].diagnostics.get("downdate_fallbacks", 0)),
        restarts=int(sum(pipe.restarts.values())))


def run_raw(flight: SimulatedFlight, projection: str) -> Trace:
    """The raw fix conversion (module docstring)."""
    to_ned = projection_to_ned(projection)
    velocity = {s.stamp: s.v_ned for s in flight.samples() if isinstance(s, VelocitySample)}
    ts, xs = [], []
    t0 = time.perf_counter()
    for s in flight.samples():
        if not isinstance(s, FixSample) or s.stamp not in velocity:
            continue
        n, e, d = to_ned(s.lat_deg, s.lon_deg, s.alt_m, flight.datum)
        v = rotate_local_ned_to_datum(velocity[s.stamp], s.lat_deg, s.lon_deg, flight.datum)
        ts.append(s.stamp)
        xs.append([n, e, d, math.atan2(v[1], v[0]) % (2 * math.pi)])
    return Trace(np.array(ts), np.array(xs, float), wall_s=time.perf_counter() - t0, steps=len(ts))


def run_limits(flight: SimulatedFlight) -> dict[str, Trace]:
    """The limit filter and smoother (sim/limit.py) as traces, position and psi."""
    t0 = time.perf_counter()
    res = limit.run_limit(flight, smoother=True)
    wall = time.perf_counter() - t0
    out = {}
    for label, smoothed in (("limit: filter", False), ("limit: smoother", True)):
        psi, var_psi = res.psi(smoothed)
        P = np.zeros((res.t.size, 4, 4))
        P[:, :3, :3] = res.position_cov(smoothed)
        P[:, 3, 3] = var_psi
        out[label] = Trace(res.t, np.column_stack([res.position(smoothed), psi]), P=P, wall_s=wall,
                           steps=res.t.size)
    return out


def mode_kinds(names) -> np.ndarray:
    """(M, 2) bool (turning, level) of mode names: the simulator's base-turn names, or a model's
    modes given as ModeSpec-like objects with ``lateral`` / ``vertical``."""
    out = []
    for m in names:
        if hasattr(m, "lateral"):
            out.append((m.lateral == "turning", m.vertical == "constant_height"))
        else:
            out.append((m.startswith("TN"), m.endswith("CH")))
    return np.array(out, bool)


def score(trace: Trace, flight: SimulatedFlight, projection: str, model: HybridModel | None,
          conv_threshold_m: float, conv_hold_s: float) -> dict:
    """Metrics of one trace against the flight's truth; JSON-ready floats and lists.

    ``mse`` / ``rmse`` over the whole run, ``mse_settled`` after the first 60 s, ``mse_turns``
    over the true turning modes after 60 s; ``nees`` mean position NEES (3 dof), ``nis`` mean
    NIS per measured row; ``divergent`` if the 3-D error ever exceeds 50 m; mode metrics by the
    modes' kinds (turning x level), so any model can be scored against the base-turn truth.
    """
    x_true = flight.truth_at(trace.t, projection)
    err = metrics.state_errors(trace.x, x_true)
    settled = trace.t >= trace.t[0] + SETTLE_S if trace.t.size else trace.t
    true_kinds = mode_kinds(flight.mode_names)[flight.mode_at(trace.t)]
    turns = settled & true_kinds[:, 0]
    e3 = np.linalg.norm(err[:, :3], axis=1)
    out = {
        "mse": metrics.mse_per_state(err).tolist(),
        "mse_settled": _mse(err[settled]),
        "mse_turns": _mse(err[turns]),
        "nees": math.nan if trace.P is None else float(np.mean(np.einsum(
            "ti,tij,tj->t", err[:, :3], np.linalg.inv(trace.P[:, :3, :3]), err[:, :3]))),
        "nis": math.nan if trace.nis is None else _nanmean(trace.nis),
        "divergent": bool(e3.max() > DIVERGED_M),
        "max_error_m": float(e3.max()),
        "convergence_s": metrics.convergence_time(trace.t, e3, conv_threshold_m, conv_hold_s),
        "ms_per_step": 1000.0 * trace.wall_s / max(trace.steps, 1),
        "steps": trace.steps,
        "fallbacks": trace.fallbacks,
        "restarts": trace.restarts,
    }
    if trace.n_eff is not None and trace.particles is not None and trace.particles.max() > 0:
        out.update(ess_mean=float(np.mean(trace.n_eff)), ess_min=float(np.min(trace.n_eff)),
                   particles_mean=float(np.mean(trace.particles)))
    if trace.map_mode is None or model is None:
        out.update(mode_episodes=math.nan, mode_wrong_fraction=math.nan,
                   delays_s=[math.nan] * len(flight.switch_times))
        return out
    est_kinds = mode_kinds(model.modes)[trace.map_mode]
    wrong = (est_kinds != true_kinds).any(axis=1)
    code = est_kinds @ np.array([2, 1])  # the kind pair as one integer, for the delay metric
    true_code = mode_kinds(flight.mode_names)[flight.mode_true] @ np.array([2, 1])
    out.update(
        mode_episodes=len(metrics._runs(wrong)),
        mode_wrong_fraction=float(np.mean(wrong)),
        delays_s=metrics.transition_delays(trace.t, code, flight.t, true_code).tolist(),
    )
    return out


def _mse(err: np.ndarray) -> list[float]:
    return metrics.mse_per_state(err).tolist() if err.shape[0] else [math.nan] * 4


def _nanmean(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else math.nan

