"""Time-ordered input buffer and tick scheduler: the one driver of the estimator, shared by the
node, the offline replay and the benchmark.

:class:`EstimationPipeline` turns asynchronous, time-stamped samples (``estimation/samples.py``)
into estimator steps. It never looks at arrival times, only at header stamps, so the node and
the offline replay produce identical estimates for the same samples and seed, whatever the tick
times, as long as no sample arrives late (see below). No rclpy import.

Schedule. ``tick(now)`` advances the *horizon* to ``now - latency_s`` and executes, in stamp
order, every step with a time in (previous horizon, horizon]:

* one measurement step per distinct stamp of the buffered fixes, altitudes and velocity
  samples: the time update over the unequal interval since the previous step, then one
  measurement update with every row that arrived at that stamp (a fix gives lat/lon and, when
  it has one, the height; an altitude the baro row; a velocity sample the track row, and with
  an IMU sample at hand the turn-rate row). So there is one estimate per stamp;
* a time-update-only step where measurements are further apart than ``1 / rate_hz``: at the
  first point of the stamp grid ``k / rate_hz`` after the previous step, so the output is
  regular when measurements are rare, and no two estimates are more than a period apart. With
  measurements at least as frequent as the grid (10 Hz velocity), there are no such steps.

Inputs. The step from ``t_a`` to ``t_b`` uses ``u = (v(t_a), a(t_a))`` built from the samples
stamped at or before ``t_b`` only: ``v`` is linearly interpolated between the two velocity
samples around ``t_a``; after the last one it is carried on with the IMU (the last sample plus
the IMU acceleration at the interval's midpoint times its length), or held without an IMU;
``a`` is the IMU acceleration, interpolated and held the same way, or, without a fresh IMU (or
with ``use_imu`` false), the slope of the velocity between the same two samples (the last two
when holding). Velocity
older than ``input_timeout_s`` at ``t_b`` is stale: the filter restarts (datum kept) from the
next valid fix that has a fresh velocity. A track is *lost* when ``track_loss_fixes`` fixes in
a row are refused by the outlier gate, or refused fixes in a row span ``track_loss_s`` (sparse
fixes): the filter restarts from that last fix (no estimate at its stamp). Every restart is
counted with its reason in :attr:`restarts` and the reason kept in :attr:`last_restart`.

Buffering. Samples may arrive out of order; those stamped after the horizon are sorted in.
A sample stamped at or before the horizon is *late*: dropped and counted (this is the one
way live and offline results can differ). Stamps more than ``future_tolerance_s`` after the
clock are rejected. Measurements of one kind closer than ``1 / max_measurement_rate_hz`` to the
previous one are dropped, which bounds the work of a burst. A fix with exactly the position of
the previous one is dropped (``fix_repeated``) when the newest velocity says the vehicle has
since moved more than ``REPEAT_DISTANCE_M``: ADS-B receivers forward-fill a stale position,
which 150 m/s later is far behind the aircraft (a vehicle standing still keeps its fixes).

Validity and noise. A fix needs ``status >= STATUS_FIX``, finite latitude and longitude,
|lat| <= 90 and |lon| <= 180 deg; a NaN altitude (REP 145: none) makes it a horizontal-only
measurement. Its noise: NavSatFix covariance (ENU m^2) by ``position_covariance_type``: UNKNOWN
-> none reported (the model file's R0, adapted by the adaptive methods); APPROXIMATED /
DIAGONAL_KNOWN / KNOWN -> the diagonal, reordered to the core's (north, east, up) (the core
models independent rows, so KNOWN off-diagonal terms are not used); a non-finite or
non-positive diagonal counts as not reported. Outliers: fix and altitude rows whose innovation
is less likely than ``rejection_probability`` (chi-square of those rows) are counted, not fused
(the track and turn-rate rows of the same stamp still are).

Start. The filter starts at a fix with a fresh velocity; its height comes from the fix, or,
for a fix without altitude, from a baro altitude within ``input_timeout_s`` (with no GNSS height
at all, baro is the height and its bias cannot be observed). Datum: the ``datum`` parameter,
else the model file's datum, else the first valid fix. A model file's datum further than
``max_datum_distance_km`` from the first fix is fatal: :attr:`fatal` says why and nothing is
estimated (the model was made for another place).
Each estimate's ``diagnostics`` gains ``source``: the kinds fused at its stamp, joined by "+"
("fix", "altitude", "velocity"), or "predict". Every reason a sample is refused or dropped is
a key of :attr:`stats` (a Counter).
"""
from __future__ import annotations

import bisect
import math
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from ..core.geodesy import Datum
from ..core.types import Estimate, Measurement
from .fix_velocity import FixVelocity, VelocityCheck
from .measurements import altitude_measurement, fix_variances, velocity_measurement
from .params import EstimatorParams
from .samples import (
    AltitudeSample,
    FixSample,
    ImuSample,
    Sample,
    VelocitySample,
    sample_problem,
)
from .series import InputSeries

MERGE_EPS_S = 1e-6  # stamps this close [s] are one step
CLOCK_JUMP_BACK_S = 1.0  # a clock going back by more than this [s] (bag loop) restarts everything
FIX_VELOCITY_AFTER_S = 3.0  # with no velocity sample for this long [s], the velocity comes from the fixes
REPEAT_DISTANCE_M = 0.5  # a repeated fix is stale once the velocity says the vehicle moved this far [m]
KINDS = ("fix", "altitude", "velocity")
_KIND = {FixSample: "fix", AltitudeSample: "altitude", VelocitySample: "velocity", ImuSample: "imu"}


@dataclass(frozen=True)
class _Pending:
    stamp: float
    kind: str  # one of KINDS
    sample: FixSample | AltitudeSample | VelocitySample


class EstimationPipeline:
    """Buffer, validate and schedule samples into an estimator (see the module docstring).

    ``params``: validated :class:`EstimatorParams`; ``model``: a loaded ``HybridModel`` (default:
    :func:`load_configured_model`); ``estimator_factory``: callable with the signature of
    ``core.estimators.make_estimator`` (default: that function).
    """

    def __init__(self, params: EstimatorParams, model=None, estimator_factory=None):
        params.validate()
        self.params = params
        if model is None:
            model = load_configured_model(params)
        if estimator_factory is None:
            from ..core.estimators import make_estimator as estimator_factory
        self.model = model
        self._factory = estimator_factory
        self.mode_names = tuple(model.mode_names)
        self._configured_datum = self._datum_from_config(params.datum)
        self._datum = self._configured_datum
        self.stats: Counter = Counter()
        self.accepted: Counter = Counter()  # samples accepted, by kind
        self.restarts: Counter = Counter()  # filter restarts by reason
        self.last_restart: str | None = None  # the reason of the last restart, with its time
        self.last_error: str | None = None  # message of the last estimator exception
        self.fatal: str | None = None  # why nothing can be estimated (a datum for another place)
        self.last_estimate: Estimate | None = None
        self._period = 1.0 / params.rate_hz
        self._min_meas_interval = 1.0 / params.max_measurement_rate_hz
        self._clear_buffers()

    # ------------------------------------------------------------------------- state
    def _clear_buffers(self) -> None:
        self._pending: list[tuple[tuple, _Pending]] = []  # sorted by (stamp, seq)
        self._pending_velocity = 0  # velocity samples among them
        self._last_fix: tuple | None = None  # (stamp, (lat, lon, alt)) of the last fix accepted
        self._last_recorded_velocity = -math.inf  # stamp [s] of the newest velocity sample pushed
        self._fix_velocity = FixVelocity()
        self._velocity_check = VelocityCheck()
        self._seq = 0
        self._velocity = InputSeries()
        self._imu = InputSeries()
        self._horizon = -math.inf
        self._done_horizon = -math.inf  # the horizon of the last tick that finished its steps
        self._last_now: float | None = None
        self._estimator = None
        self._t = -math.inf  # time of the last estimator step [s]
        self._last_measurement = dict.fromkeys(KINDS, -math.inf)
        self._gated_fixes = 0  # consecutive fixes refused by the gate
        self._gated_since = 0.0  # stamp [s] of the first of them
        self._lost_at: float | None = None  # stamp [s] of the fix that last showed a lost track
        self._last_altitude: tuple[float, float] | None = None  # (stamp, alt) for a start without height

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
        """Number of samples held (measurements waiting, and the inputs kept for interpolation);
        a velocity sample is both a pending measurement and an input, and counts once."""
        return len(self._pending) - self._pending_velocity + len(self._velocity) + len(self._imu)

    @property
    def horizon(self) -> float:
        """Samples stamped at or before this time [s] have been processed (or are late)."""
        return self._done_horizon

    def last_fix_stamp(self) -> float:
        """Stamp [s] of the last fix used (-inf if none)."""
        return self._last_measurement["fix"]

    def reset(self, keep_datum: bool = True) -> None:
        """Restart the filter at the next valid fix; buffered samples are kept. With
        ``keep_datum`` false the datum returns to its configured value (or the next fix)."""
        self._stop("reset")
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

    def _moved(self, t_a: float, t_b: float) -> bool:
        """Whether the newest velocity at ``t_b`` carries the vehicle more than REPEAT_DISTANCE_M
        in t_a -> t_b (False without a velocity): a repeated position is then stale."""
        v = self._velocity.newest_value(t_b)
        return v is not None and float(np.linalg.norm(v)) * (t_b - t_a) > REPEAT_DISTANCE_M

    # -------------------------------------------------------------------------- input
    def push(self, sample: Sample, now: float | None = None) -> str | None:
        """Buffer one sample. Returns None if buffered, else the rejection reason (counted in
        :attr:`stats`). ``now`` [s] is the current clock for the future-stamp check (default:
        the ``now`` of the last tick; no check before the first tick)."""
        reason = self._check(sample, now)
        if reason is None and isinstance(sample, FixSample):
            position = (sample.lat_deg, sample.lon_deg, "nan" if math.isnan(sample.alt_m) else sample.alt_m)
            last = self._last_fix
            if last is not None and position == last[1] and self._moved(last[0], sample.stamp):
                reason = "fix_repeated"  # a receiver forward-filling a stale position: no new measurement
            else:
                self._last_fix = (sample.stamp, position)
        if reason is not None:
            return self.reject(reason)
        if isinstance(sample, VelocitySample):
            if not self._velocity_check.trusts(sample):
                return self.reject("velocity_disagrees_with_fixes")
            self._last_recorded_velocity = max(self._last_recorded_velocity, sample.stamp)
        elif isinstance(sample, AltitudeSample):
            self._fix_velocity.add_height(sample.stamp, sample.alt_m)
        elif isinstance(sample, FixSample):
            derived = self._fix_velocity.update(sample)
            if derived is not None:
                self._velocity_check.derived = derived
            silent = sample.stamp - self._last_recorded_velocity > FIX_VELOCITY_AFTER_S
            if derived is not None and (silent or not self._velocity_check.trusted):
                self._insert(derived)  # before the fix: the fix's step has a velocity at its stamp
                self.stats["velocity_from_fixes"] += 1
        self.accepted[self._insert(sample)] += 1
        return None

    def _insert(self, sample: Sample) -> str:
        """Buffer one accepted sample; returns its kind."""
        kind = _KIND[type(sample)]
        if kind == "imu":
            self._imu.insert(sample.stamp, np.asarray(sample.a_ned, dtype=float).copy())
            return kind
        if kind == "velocity":
            self._velocity.insert(sample.stamp, np.asarray(sample.v_ned, dtype=float).copy())
            self._pending_velocity += 1
        self._seq += 1
        bisect.insort(self._pending, ((sample.stamp, self._seq), _Pending(sample.stamp, kind, sample)),
                      key=lambda it: it[0])
        return kind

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
    def tick(self, now: float, horizon: float | None = None) -> list[Estimate]:
        """Process every step up to ``now - latency_s`` [s] (module docstring) and return the
        estimates, in time order. A clock that jumps back by more than 1 s clears the buffer
        and restarts the filter (datum kept). ``tick(last stamp + latency_s)`` flushes a replay.
        ``horizon`` [s], when given, holds processing further back (never beyond ``now -
        latency_s``): the node's wall-clock wait under a fast simulated clock."""
        if not math.isfinite(now):
            raise ValueError(f"tick time must be finite, got {now!r}")
        if self._last_now is not None and now < self._last_now - CLOCK_JUMP_BACK_S:
            datum = self._datum
            self._stop("clock_jumped_back")
            self._clear_buffers()
            self._datum = datum
            self.stats["clock_jumped_back"] += 1
        self._last_now = now
        limit = now - self.params.latency_s
        horizon = limit if horizon is None else min(horizon, limit)
        if horizon <= self._horizon or self.fatal is not None:
            return []
        self._horizon = horizon
        out: list[Estimate] = []
        while True:
            group = self._head_group(horizon)
            if self._estimator is None:
                if not group:
                    break
                self._try_initialize(group)
                continue
            gap_end = self._t + self._period  # no two steps further apart than one period
            if group and group[0].stamp <= gap_end + MERGE_EPS_S:
                estimate = self._measurement_step(group)
            elif gap_end + MERGE_EPS_S <= horizon:  # every measurement up to gap_end (and a stamp on) is in
                t_grid = (math.floor(self._t / self._period + 1e-6) + 1) * self._period
                estimate = self._step(t_grid, None, ())
            else:
                break
            if estimate is not None:
                out.append(estimate)
        self._prune()
        if out:
            self.last_estimate = out[-1]
        self._done_horizon = horizon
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

    # -------------------------------------------------------------------------- steps
    def _head_group(self, horizon: float) -> list[_Pending]:
        """The pending measurements of the earliest stamp at or before the horizon (peeked)."""
        if not self._pending or self._pending[0][1].stamp > horizon:
            return []
        t0 = self._pending[0][1].stamp
        group = []
        for _, item in self._pending:
            if item.stamp > t0 + MERGE_EPS_S:
                break
            group.append(item)
        return group

    def _pop(self, group: list[_Pending]) -> list[_Pending]:
        """Remove ``group`` from the buffer; returns the items not rate-limited, counting the others."""
        del self._pending[:len(group)]
        self._pending_velocity -= sum(1 for item in group if item.kind == "velocity")
        kept = []
        for item in group:
            if item.stamp < self._last_measurement[item.kind] + self._min_meas_interval:
                self.stats[f"{item.kind}_rate_limited"] += 1
            else:
                kept.append(item)
        return kept

    def _measurement_step(self, group: list[_Pending]) -> Estimate | None:
        stamp = group[0].stamp
        items = self._pop(group)
        if not items:
            return None
        present = {it.kind for it in items}
        estimate = self._step(stamp, self._measurement(stamp, items), tuple(k for k in KINDS if k in present))
        if self._lost_at == stamp:
            self._initialize_from(items)  # the fix that showed the loss starts the new track
            return None
        return estimate

    def _step(self, t: float, y: Measurement | None, kinds: tuple[str, ...]) -> Estimate | None:
        """One estimator step to ``t`` with the measurement ``y`` (or none) of ``kinds``."""
        u = self._inputs(self._t, t)
        if u is None:
            self.stats["input_timeout"] += 1
            for kind in kinds:
                self.stats[f"{kind}_stale_input"] += 1
            self._stop("input_timeout", t)
            return None
        gate = self.params.rejection_probability or None
        try:
            estimate = self._estimator.step(t, u, y, gate=gate)
        except (ValueError, ArithmeticError) as exc:
            return self._fail("estimator_error", str(exc), t)
        if not (np.all(np.isfinite(estimate.x)) and np.all(np.isfinite(estimate.P))):
            return self._fail("non_finite_estimate", f"estimate at t={t:.3f} s is not finite", t)
        self._t = t
        for kind in kinds:
            self._last_measurement[kind] = t
        if estimate.diagnostics.get("rejected"):
            self.stats["+".join(kinds) + "_gated"] += 1
        estimate.diagnostics["source"] = "+".join(kinds) if kinds else "predict"
        if "fix" in kinds:
            gated = bool(estimate.diagnostics.get("rejected"))
            self._gated_fixes = self._gated_fixes + 1 if gated else 0
            if self._gated_fixes == 1:
                self._gated_since = t
            by_count = self.params.track_loss_fixes and self._gated_fixes >= self.params.track_loss_fixes
            by_time = (self.params.track_loss_s and self._gated_fixes >= 2
                       and t - self._gated_since >= self.params.track_loss_s)
            if by_count or by_time:
                self.stats["track_lost"] += 1
                self._stop("track_lost", t)
                self._lost_at = t
                self._fix_velocity.restart()  # no derived velocity across the jump
        return estimate

    def _stop(self, reason: str, t: float | None = None) -> None:
        """Stop the running filter (it restarts at the next valid fix), recording why."""
        if self._estimator is not None:
            self.restarts[reason] += 1
            self.last_restart = reason if t is None else f"{reason} at t={t:.3f} s"
        self._estimator = None
        self._t = -math.inf
        self._gated_fixes = 0

    def _fail(self, reason: str, message: str, t: float) -> None:
        self.stats[reason] += 1
        self.last_error = message
        self._stop(reason, t)
        return None

    def _try_initialize(self, group: list[_Pending]) -> None:
        """Start the filter at the head group if it holds a fix with a height and a velocity is at hand."""
        self._initialize_from(self._pop(group))

    def _initialize_from(self, items: list[_Pending]) -> None:
        """Start the filter from the fix among ``items`` (the rows of one stamp), if it can."""
        for it in items:
            if it.kind == "altitude":
                self._last_altitude = (it.stamp, it.sample.alt_m)
        fix = next((it.sample for it in items if it.kind == "fix"), None)
        if fix is None:
            for it in items:
                self.stats[f"{it.kind}_before_init"] += 1
            return
        height = fix.alt_m
        if not math.isfinite(height):
            alt = self._last_altitude
            if alt is None or fix.stamp - alt[0] > self.params.input_timeout_s:
                self.stats["fix_without_height_before_init"] += 1
                return
            height = alt[1]
            self.stats["started_on_baro_height"] += 1
        u = self._inputs(fix.stamp, fix.stamp)
        if u is None:
            self.stats["fix_waiting_for_velocity"] += 1
            return
        if self._datum is None:
            self._datum = Datum(fix.lat_deg, fix.lon_deg, height)
        elif self._configured_datum is not None and not self.params.datum:
            far = _distance_km(self._datum, fix.lat_deg, fix.lon_deg)
            if far > self.params.max_datum_distance_km:
                d = self._datum
                self.fatal = (f"the model file's datum ({d.lat_deg:.4f}, {d.lon_deg:.4f}) is {far:.0f} km "
                              "from the first fix: that model is for another place; give a datum, or a "
                              "model without one")
                self.stats["datum_too_far"] += 1
                return
        p = self.params
        try:
            estimator = self._factory(self.model, method=p.method, particles=p.particles, seed=p.seed,
                                      datum=self._datum, forgetting_factor=p.forgetting_factor or None,
                                      resampling=p.resampling or None)
            start = Measurement.fix(fix.lat_deg, fix.lon_deg, height, self._reported_variances(fix))
            estimator.initialize_from_fix(fix.stamp, start, u)
        except (ValueError, ArithmeticError) as exc:
            self._fail("init_failed", str(exc), fix.stamp)
            return
        self._estimator = estimator
        self._t = fix.stamp
        self._last_measurement = dict.fromkeys(KINDS, -math.inf)
        self._last_measurement["fix"] = fix.stamp
        self.stats["initializations"] += 1

    def _inputs(self, t_a: float, t_b: float) -> np.ndarray | None:
        """u (6,) for the step t_a -> t_b, or None when the velocity is stale."""
        timeout = self.params.input_timeout_s
        latest = self._velocity.latest_at(t_b)
        if latest is None or t_b - latest > timeout:
            return None
        v_a, v_slope = self._velocity.evaluate(t_a, t_b, timeout)
        accel = self._imu_at(t_a, t_b)
        if accel is not None and t_a > latest:  # holding: carry the last sample on with the IMU
            mid = self._imu_at(0.5 * (latest + t_a), t_b)
            v_a = v_a + (t_a - latest) * (accel if mid is None else mid)
        return np.concatenate([v_a, v_slope if accel is None else accel])

    def _imu_at(self, t: float, t_b: float) -> np.ndarray | None:
        """IMU acceleration (3,) at t from the samples stamped <= t_b, None without a fresh one."""
        latest = self._imu.latest_at(t_b)
        if not self.params.use_imu or latest is None or t_b - latest > self.params.input_timeout_s:
            return None
        return self._imu.evaluate(t, t_b, self.params.input_timeout_s)[0]

    # --------------------------------------------------------------------- measurements
    def _measurement(self, stamp: float, items: list[_Pending]) -> Measurement:
        """One Measurement with every row that arrived at ``stamp``."""
        y = Measurement()
        for it in items:
            if it.kind == "fix":
                part = self._fix_measurement(it.sample)
            elif it.kind == "altitude":
                self._last_altitude = (it.stamp, it.sample.alt_m)
                part = altitude_measurement(it.sample)
            else:
                part = velocity_measurement(it.sample, self._imu_at(stamp, stamp))
            y = y.merge(part)
        return y

    def _fix_measurement(self, fix: FixSample) -> Measurement:
        return Measurement.fix(fix.lat_deg, fix.lon_deg, fix.alt_m, self._reported_variances(fix))

    def _reported_variances(self, fix: FixSample) -> np.ndarray | None:
        variances, invalid = fix_variances(fix)
        if invalid:
            self.stats["fix_covariance_invalid"] += 1
        return variances

    def _prune(self) -> None:
        t = self._t if self._estimator is not None else self._horizon
        if math.isfinite(t):
            held_since = self._velocity.latest_at(t)  # a held velocity is carried on with the IMU since then
            self._velocity.prune_before(t)
            self._imu.prune_before(t if held_since is None else min(t, held_since))


DEFAULT_MODEL = "aircraft"  # the general flight model, for any recording or live feed without a procedure


def load_configured_model(params: EstimatorParams, default: str = DEFAULT_MODEL):
    """The model file of ``params.model_file``, or the packaged ``default`` when it is empty.
    Raises ``core.model_file.ModelFileError`` (a ValueError) naming the file and field."""
    from ..core.model_file import load_model

    return load_model(params.model_file or default)


def _distance_km(datum: Datum, lat_deg: float, lon_deg: float) -> float:
    """Great-circle distance [km] from the datum to (lat, lon) (haversine, mean earth radius)."""
    p1, p2 = math.radians(datum.lat_deg), math.radians(lat_deg)
    dlon = math.radians(lon_deg - datum.lon_deg)
    a = math.sin(0.5 * (p2 - p1)) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(0.5 * dlon) ** 2
    return 2.0 * 6371.0088 * math.asin(min(1.0, math.sqrt(a)))
