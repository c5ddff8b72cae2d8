"""Time-ordered input buffer and tick scheduler shared by the estimator node and the replay.

:class:`EstimationPipeline` turns asynchronous, time-stamped samples (``estimation/samples.py``) into
estimator steps. It never looks at arrival times, only at header stamps, so the node and the
offline replay produce identical estimates for the same samples and seed, whatever the tick
times, as long as no sample arrives late (see below). No rclpy import.

Schedule. ``tick(now)`` advances the *horizon* to ``now - latency_s`` and executes, in stamp
order, every step with a time in (previous horizon, horizon]:

* a measurement step at the stamp of each buffered fix or altitude (time update over the
  unequal interval since the previous step, then the measurement update with the rows that
  arrived: a fix gives lat/lon/h, an altitude gives h). A fix and an altitude with the same
  stamp are two steps at the same time (the second with a zero interval);
* a time-update-only step at each point of the stamp grid ``k / rate_hz`` that lies more
  than 1 us away from any measurement, so the output is regular even when fixes are rare.

Inputs. The step from ``t_a`` to ``t_b`` uses ``u = (v(t_a), a(t_a))`` built from the samples
stamped at or before ``t_b`` only: ``v`` is linearly interpolated between the two velocity
samples around ``t_a`` and held (zero-order) after the last one; ``a`` is the IMU acceleration,
interpolated and held the same way, or, without a fresh IMU (or with ``use_imu`` false), the
slope of the velocity between the same two samples (the last two when holding). Velocity
older than ``input_timeout_s`` at ``t_b`` is stale: the filter restarts (datum kept) from the
next valid fix that has a fresh velocity.

Buffering. Samples may arrive out of order; those stamped after the horizon are sorted in.
A sample stamped at or before the horizon is *late*: dropped and counted (this is the one
way live and offline results can differ). Stamps more than ``future_tolerance_s`` after the
clock are rejected. Fixes (altitudes) closer than ``1 / max_measurement_rate_hz`` to the
previous one are dropped, which bounds the work of a burst.

Validity. A fix needs ``status >= STATUS_FIX``, finite values, |lat| <= 90 and |lon| <= 180
deg. Its noise: NavSatFix covariance (ENU m^2) by ``position_covariance_type``: UNKNOWN ->
the ``fix_sigma_*`` parameters; APPROXIMATED / DIAGONAL_KNOWN / KNOWN -> the diagonal,
reordered to the core's (north, east, up) (the core models independent rows, so KNOWN
off-diagonal terms are not used); a non-finite or non-positive diagonal falls back to the
parameters and is counted. Outliers: the estimator's chi-square ``gate`` with the
``*_rejection_threshold`` parameters; a gated measurement is counted, not fused.

Datum: the ``datum`` parameter, else the model file's datum, else the first valid fix.
Each estimate's ``diagnostics`` gains ``source`` ("fix" | "altitude" | "predict") and
``v_ned``: the ground velocity (3,) [m/s] at its time, rotated into the datum's NED axes.
Every reason a sample is refused or dropped is a key of :attr:`stats` (a Counter).
"""
from __future__ import annotations

import bisect
import math
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from ..core.geodesy import Datum, ned_to_geodetic, rotate_local_ned_to_datum
from ..core.types import Estimate, Measurement
from .params import EstimatorParams
from .samples import (
    COVARIANCE_TYPE_KNOWN,
    COVARIANCE_TYPE_UNKNOWN,
    AltitudeSample,
    FixSample,
    ImuSample,
    Sample,
    VelocitySample,
    sample_problem,
)
from .series import InputSeries

MERGE_EPS_S = 1e-6  # a grid point this close to a measurement stamp [s] is not a separate step
ROTATION_REUSE_M = 200.0  # local -> datum axes rotation reused within this distance [m]
CLOCK_JUMP_BACK_S = 1.0  # a clock going back by more than this [s] (bag loop) restarts everything
_KIND_RANK = {"fix": 0, "altitude": 1}


@dataclass(frozen=True)
class _Pending:
    stamp: float
    kind: str  # "fix" | "altitude"
    sample: FixSample | AltitudeSample


class EstimationPipeline:
    """Buffer, validate and schedule samples into an estimator (see the module docstring).

    ``params``: validated :class:`EstimatorParams`; ``model``: a loaded ``HybridModel`` (default:
    ``load_model(params.model_file or None)``); ``estimator_factory``: callable with the
    signature of ``core.estimators.make_estimator`` (default: that function).
    """

    def __init__(self, params: EstimatorParams, model=None, estimator_factory=None):
        params.validate()
        self.params = params
        if model is None:
            from ..core.model_file import load_model

            model = load_model(params.model_file or None)
        if estimator_factory is None:
            from ..core.estimators import make_estimator as estimator_factory
        self.model = model
        self._factory = estimator_factory
        self.mode_names = tuple(model.mode_names)
        self._configured_datum = self._datum_from_config(params.datum)
        self._datum = self._configured_datum
        self.stats: Counter = Counter()
        self.accepted: Counter = Counter()  # samples accepted, by kind
        self.last_error: str | None = None  # message of the last estimator exception
        self.last_estimate: Estimate | None = None
        self._period = 1.0 / params.rate_hz
        self._min_meas_interval = 1.0 / params.max_measurement_rate_hz
        self._clear_buffers()

    # ------------------------------------------------------------------------- state
    def _clear_buffers(self) -> None:
        self._pending: list[tuple[tuple, _Pending]] = []  # sorted by (stamp, kind rank, seq)
        self._seq = 0
        self._velocity = InputSeries()
        self._imu = InputSeries()
        self._horizon = -math.inf
        self._last_now: float | None = None
        self._estimator = None
        self._t = -math.inf  # time of the last estimator step [s]
        self._last_measurement = {"fix": -math.inf, "altitude": -math.inf}
        self._rotation_cache = None  # ((n, e) [m], (3, 3)) of _to_datum_axes

    def _datum_from_config(self, datum) -> Datum | None:
        if datum:
            return Datum(*[float(v) for v in datum])
        return getattr(self.model, "datum", None)

    @property
    def datum(self) -> Datum | None:
        """The NED origin in use (None until the first valid fix when nothing is configured)."""
        return self._datum

    @property
    def initialized(self) -> bool:
        """True once the filter has started from a valid fix and a fresh velocity."""
        return self._estimator is not None

    @property
    def buffered(self) -> int:
        """Number of samples waiting in the buffer (measurements and inputs)."""
        return len(self._pending) + len(self._velocity) + len(self._imu)

    @property
    def horizon(self) -> float:
        """Samples stamped at or before this time [s] have been processed (or are late)."""
        return self._horizon

    def last_fix_stamp(self) -> float:
        """Stamp [s] of the last fix used (-inf if none)."""
        return self._last_measurement["fix"]

    def reset(self, keep_datum: bool = True) -> None:
        """Restart the filter at the next valid fix; buffered samples are kept. With
        ``keep_datum`` false the datum returns to its configured value (or the next fix)."""
        self._estimator = None
        self._t = -math.inf
        self._rotation_cache = None
        if not keep_datum:
            self._datum = self._configured_datum
        self.stats["resets"] += 1

    def set_datum(self, datum) -> None:
        """Re-anchor: ``datum`` = [lat_deg, lon_deg, alt_m] or empty/None (model file's datum,
        else the next fix); restarts the filter. Raises ``ValueError`` for a bad datum."""
        self._configured_datum = self._datum_from_config(datum)
        self.reset(keep_datum=False)

    def reject(self, reason: str) -> str:
        """Count a rejection found outside the pipeline (e.g. a message that did not convert)."""
        self.stats[reason] += 1
        return reason

    # -------------------------------------------------------------------------- input
    def push(self, sample: Sample, now: float | None = None) -> str | None:
        """Buffer one sample. Returns None if buffered, else the rejection reason (counted in
        :attr:`stats`). ``now`` [s] is the current clock for the future-stamp check (default:
        the ``now`` of the last tick; no check before the first tick)."""
        reason = self._check(sample, now)
        if reason is not None:
            return self.reject(reason)
        if isinstance(sample, (FixSample, AltitudeSample)):
            kind = "fix" if isinstance(sample, FixSample) else "altitude"
            self._seq += 1
            item = ((sample.stamp, _KIND_RANK[kind], self._seq), _Pending(sample.stamp, kind, sample))
            bisect.insort(self._pending, item, key=lambda it: it[0])
        elif isinstance(sample, VelocitySample):
            kind = "velocity"
            self._velocity.insert(sample.stamp, np.asarray(sample.v_ned, dtype=float).copy())
        else:
            kind = "imu"
            self._imu.insert(sample.stamp, np.asarray(sample.a_ned, dtype=float).copy())
        self.accepted[kind] += 1
        return None

    def _check(self, sample, now: float | None) -> str | None:
        if not isinstance(sample, (FixSample, AltitudeSample, VelocitySample, ImuSample)):
            raise TypeError(f"not an input sample: {type(sample).__name__}")
        stamp = sample.stamp
        if not isinstance(stamp, (int, float)) or not math.isfinite(stamp):
            return "bad_stamp"
        ref = now if now is not None else self._last_now
        if ref is not None and stamp > ref + self.params.future_tolerance_s:
            return "future_stamp"
        if stamp <= self._horizon:
            return "late"
        if self.buffered >= self.params.buffer_limit:
            return "buffer_full"
        return sample_problem(sample, use_altitude=self.params.altitude_source != "none",
                              use_imu=self.params.use_imu)

    # --------------------------------------------------------------------------- tick
    def tick(self, now: float) -> list[Estimate]:
        """Process every step up to ``now - latency_s`` [s] (module docstring) and return the
        estimates, in time order. A clock that jumps back by more than 1 s clears the buffer
        and restarts the filter (datum kept). ``tick(last stamp + latency_s)`` flushes a replay."""
        if not math.isfinite(now):
            raise ValueError(f"tick time must be finite, got {now!r}")
        if self._last_now is not None and now < self._last_now - CLOCK_JUMP_BACK_S:
            datum = self._datum
            self._clear_buffers()
            self._datum = datum
            self.stats["clock_jumped_back"] += 1
        self._last_now = now
        horizon = now - self.params.latency_s
        if horizon <= self._horizon:
            return []
        self._horizon = horizon
        out: list[Estimate] = []
        while True:
            head = self._pending[0][1] if self._pending and self._pending[0][1].stamp <= horizon else None
            if self._estimator is None:
                if head is None:
                    break
                self._pending.pop(0)
                self._try_initialize(head)
                continue
            t_grid = (math.floor(self._t / self._period + 1e-6) + 1) * self._period
            if head is not None and head.stamp <= t_grid + MERGE_EPS_S:
                self._pending.pop(0)
                if head.stamp < self._last_measurement[head.kind] + self._min_meas_interval:
                    self.stats[f"{head.kind}_rate_limited"] += 1
                    continue
                estimate = self._step(head.stamp, head)
            elif t_grid <= horizon:
                estimate = self._step(t_grid, None)
            else:
                break
            if estimate is not None:
                out.append(estimate)
        self._prune()
        if out:
            self.last_estimate = out[-1]
        return out

    def run(self, samples: Iterable[Sample]) -> list[Estimate]:
        """Offline: push ``samples`` in stamp order, ticking at each stamp (so the buffer stays
        small), then flush. Gives the estimates a live run of the same samples gives."""
        return list(self.iter_run(sorted(samples, key=lambda s: s.stamp)))

    def iter_run(self, samples: Iterable[Sample]) -> Iterator[Estimate]:
        """The offline driver, streaming: push ``samples`` in the order given, ticking at each
        new newest stamp (the replay clock) before the sample is pushed, and yield the
        estimates as they come; when ``samples`` is exhausted, flush with
        ``tick(newest stamp + latency_s)``. A sample stamped at or before the horizon is late,
        as it would be live. An exception raised by ``samples`` (Ctrl-C) ends the run there,
        without the flush."""
        last = -math.inf
        for sample in samples:
            if sample.stamp > last:
                yield from self.tick(sample.stamp)
                last = sample.stamp
            self.push(sample)
        if math.isfinite(last):
            yield from self.tick(last + self.params.latency_s)

    def _step(self, t: float, item: _Pending | None) -> Estimate | None:
        """One estimator step to ``t`` with the measurement ``item`` (or none)."""
        inputs = self._inputs(self._t, t)
        if inputs is None:
            self.stats["input_timeout"] += 1
            if item is not None:
                self.stats[f"{item.kind}_stale_input"] += 1
            self._estimator = None
            return None
        u, v_now = inputs
        y, gate = (None, None) if item is None else self._measurement(item)
        try:
            estimate = self._estimator.step(t, u, y, gate=gate)
        except (ValueError, ArithmeticError) as exc:
            return self._fail("estimator_error", str(exc))
        if not (np.all(np.isfinite(estimate.x)) and np.all(np.isfinite(estimate.P))):
            return self._fail("non_finite_estimate", f"estimate at t={t:.3f} s is not finite")
        self._t = t
        if item is not None:
            self._last_measurement[item.kind] = t
            if estimate.diagnostics.get("rejected"):
                self.stats[f"{item.kind}_gated"] += 1
        estimate.diagnostics["source"] = "predict" if item is None else item.kind
        estimate.diagnostics["v_ned"] = self._to_datum_axes(v_now, estimate.x)
        return estimate

    def _to_datum_axes(self, v_local: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Velocity (3,) in the local NED axes at the estimated position -> the datum's axes.

        The rotation (the meridian convergence, ~1e-5 rad per 100 m) is recomputed when the
        estimate has moved more than ``ROTATION_REUSE_M`` from where it was last computed."""
        cached = self._rotation_cache
        if cached is None or math.hypot(x[0] - cached[0][0], x[1] - cached[0][1]) > ROTATION_REUSE_M:
            lat, lon, _ = ned_to_geodetic(x[0], x[1], x[2], self._datum)
            rot = rotate_local_ned_to_datum(np.eye(3), lat, lon, self._datum).T  # (3, 3) local -> datum
            cached = self._rotation_cache = (np.array(x[:2], dtype=float), rot)
        return cached[1] @ v_local

    def _fail(self, reason: str, message: str) -> None:
        self.stats[reason] += 1
        self.last_error = message
        self._estimator = None
        return None

    def _try_initialize(self, item: _Pending) -> None:
        if item.kind != "fix":
            self.stats["altitude_before_init"] += 1
            return
        fix = item.sample
        inputs = self._inputs(fix.stamp, fix.stamp)
        if inputs is None:
            self.stats["fix_waiting_for_velocity"] += 1
            return
        if self._datum is None:
            self._datum = Datum(fix.lat_deg, fix.lon_deg, fix.alt_m)
        p = self.params
        try:
            estimator = self._factory(
                self.model, method=p.method, particles=p.particles, seed=p.seed, datum=self._datum,
                forgetting_factor=p.forgetting_factor, resample_threshold=p.resample_threshold,
                resampling=p.resampling,
            )
            y, _ = self._measurement(item)
            estimator.initialize_from_fix(fix.stamp, y, inputs[0])
        except (ValueError, ArithmeticError) as exc:
            self._fail("init_failed", str(exc))
            return
        self._estimator = estimator
        self._t = fix.stamp
        self._last_measurement = {"fix": fix.stamp, "altitude": -math.inf}
        self.stats["initializations"] += 1

    def _inputs(self, t_a: float, t_b: float):
        """(u (6,), v(t_b) (3,)) for the step t_a -> t_b, or None when the velocity is stale."""
        timeout = self.params.input_timeout_s
        latest = self._velocity.latest_at(t_b)
        if latest is None or t_b - latest > timeout:
            return None
        v_a, v_slope = self._velocity.evaluate(t_a, t_b, timeout)
        v_b, _ = self._velocity.evaluate(t_b, t_b, timeout)
        accel = v_slope
        latest_imu = self._imu.latest_at(t_b)
        if self.params.use_imu and latest_imu is not None and t_b - latest_imu <= timeout:
            accel = self._imu.evaluate(t_a, t_b, timeout)[0]
        return np.concatenate([v_a, accel]), v_b

    def _measurement(self, item: _Pending) -> tuple[Measurement, float | None]:
        p = self.params
        if item.kind == "fix":
            fix = item.sample
            gate = p.fix_rejection_threshold or None
            return Measurement.fix(fix.lat_deg, fix.lon_deg, fix.alt_m, self._fix_variances(fix)), gate
        alt = item.sample
        var = alt.var_m2 if alt.var_m2 is not None and alt.var_m2 > 0 else p.altitude_sigma_m**2
        return Measurement.height(alt.alt_m, var), (p.altitude_rejection_threshold or None)

    def _fix_variances(self, fix: FixSample) -> np.ndarray:
        """(3,) variances [m^2] (north, east, up) from the fix covariance (module docstring)."""
        p = self.params
        fallback = np.array([p.fix_sigma_horizontal_m**2] * 2 + [p.fix_sigma_vertical_m**2])
        cov_type = fix.covariance_type
        if cov_type is None:
            cov_type = COVARIANCE_TYPE_KNOWN if fix.covariance_enu is not None else COVARIANCE_TYPE_UNKNOWN
        if cov_type == COVARIANCE_TYPE_UNKNOWN or fix.covariance_enu is None:
            return fallback
        cov = np.asarray(fix.covariance_enu, dtype=float).reshape(3, 3)
        variances = np.array([cov[1, 1], cov[0, 0], cov[2, 2]])  # ENU -> NEU
        if not (np.all(np.isfinite(variances)) and np.all(variances > 0)):
            self.stats["fix_covariance_invalid"] += 1
            return fallback
        return variances

    def _prune(self) -> None:
        t = self._t if self._estimator is not None else self._horizon
        if math.isfinite(t):
            self._velocity.prune_before(t)
            self._imu.prune_before(t)

