"""The tick scheduler: the one driver of the estimator, shared by the node, the offline replay
and the benchmark. No rclpy import.

:class:`EstimationPipeline` turns asynchronous, time-stamped samples (``estimation/samples.py``)
into estimator steps. It reads header stamps only, never arrival times, so for the same samples
and seed the estimates do not depend on when ticks happen, as long as no sample arrives late.

Units and frames. Stamps and step times [s]; fixes: latitude, longitude [deg], altitude [m];
velocities [m/s] and accelerations [m/s^2] in the local NED axes at the aircraft; estimates
(``core.types.Estimate``) in the NED frame at the :attr:`datum` (``map_ned``): n, e, d [m],
psi [rad].

Horizon. ``tick(now)`` advances the *horizon* to ``now - latency_s`` and executes, in stamp
order, every step with a time in (previous horizon, horizon]; a sample stamped at or before
the horizon is *late* and dropped (the input side, with its admission rules, is
``estimation/buffer.py``). A clock more than ``CLOCK_JUMP_BACK_S`` behind the previous tick (a
bag loop) clears the buffer and restarts the filter (datum kept). The steps:

* one measurement step per distinct stamp of the buffered fixes, altitudes and velocity
  samples: the time update over the unequal interval since the previous step, then one
  measurement update with every row that arrived at that stamp (a fix gives lat/lon and, when
  it has one, the height; an altitude the baro row; a velocity sample the track row, and with
  an IMU sample at hand the turn-rate row). So there is one estimate per stamp;
* a time-update-only step where measurements are further apart than ``1 / rate_hz``: at the
  first point of the stamp grid ``k / rate_hz`` after the previous step, so no two estimates
  are more than a period apart. With measurements at least as frequent as the grid (10 Hz
  velocity), there are no such steps.

A fix measures the position ``fix_delay_s`` before its stamp, a velocity sample the velocity
``velocity_delay_s`` before (a driver that stamps at reception); each is buffered, stepped and
reported at that time.

Measurements of one kind closer than ``1 / max_measurement_rate_hz`` to the previous one are
dropped when their step comes. Fix and altitude rows whose innovation is less likely than
``rejection_probability`` (chi-square of those rows) are counted, not fused (the track and
turn-rate rows of the same stamp still are). A fix's noise is its reported covariance
(``estimation/measurements.py``), else the model file's R0.

Inputs. The step from ``t_a`` to ``t_b`` uses ``u = (v(t_a), a(t_a))`` (6,), read from the
buffered velocity and IMU samples stamped at or before ``t_b`` only (interpolated, held or
carried on with the IMU: :meth:`.buffer.SampleBuffer.inputs`).

Start and restarts. The filter starts at a fix with a fresh velocity; its height comes from the
fix, or, for a fix without altitude, from a baro altitude within ``input_timeout_s``. Datum:
the ``datum`` parameter, else the model file's datum, else the first valid fix. A model file's
datum further than ``max_datum_distance_km`` from the first fix is fatal: :attr:`fatal` says
why and nothing is estimated. Velocity older than ``input_timeout_s`` at ``t_b`` is stale: the
filter restarts (datum kept) from the next valid fix that has a fresh velocity. A lost track
(``estimation/track.py``) restarts it from the fix that showed the loss (no estimate at its
stamp). Every restart is counted with its reason in :attr:`restarts` and the reason kept in
:attr:`last_restart`.

Each estimate's ``diagnostics`` gains ``source``: the kinds fused at its stamp, joined by "+"
("fix", "altitude", "velocity"), or "predict". Every reason a sample is refused or dropped is
a key of :attr:`stats` (a Counter).
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import replace

import numpy as np

from ..core.geodesy import Datum
from ..core.types import Estimate, Measurement
from .buffer import MERGE_EPS_S, Pending, SampleBuffer
from .measurements import MEASURED_KINDS, ROWS
from .model_and_datum import far_datum_problem, load_configured_model
from .params import EstimatorParams
from .samples import Sample
from .track import TrackLoss

CLOCK_JUMP_BACK_S = 1.0  # a clock going back by more than this [s] (bag loop) restarts everything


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
        self.refuted_starts: set[float] = set()  # stamps [s] of the starts their first fix refuted
        self._start_t = math.nan  # stamp [s] of the running filter's start
        self.last_restart: str | None = None  # the reason of the last restart, with its time
        self.last_error: str | None = None  # message of the last estimator exception
        self.fatal: str | None = None  # why nothing can be estimated (a datum for another place)
        self.last_estimate: Estimate | None = None
        self._period = 1.0 / params.rate_hz
        self._min_meas_interval = 1.0 / params.max_measurement_rate_hz
        self._clear_buffers()

    # ------------------------------------------------------------------------- state
    def _clear_buffers(self) -> None:
        self._buffer = SampleBuffer(self.params, self.stats)
        self._done_horizon = -math.inf  # the horizon of the last tick that finished its steps
        self._estimator = None
        self._t = -math.inf  # time of the last estimator step [s]
        self._last_measurement = dict.fromkeys(MEASURED_KINDS, -math.inf)
        self._track = TrackLoss(self.params.track_loss_fixes, self.params.track_loss_s, confirm_start=True)
        self._height = TrackLoss(self.params.track_loss_fixes, self.params.track_loss_s)  # the baro's
        self._lost_at: float | None = None  # stamp [s] of the fix that last showed a lost track
        self._last_altitude: tuple[float, float] | None = None  # (stamp, alt) for a start without height
        self._source_noise = None  # the stopped filter's NoiseState: its measured age change goes on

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

    def start_pending(self, start_s: float) -> bool:
        """Whether the start at ``start_s`` [s] (an estimate's ``diagnostics["start_s"]``) is the
        running filter's and no fix has been fused since: its next fix may refute it
        (:attr:`refuted_starts`, track.py)."""
        return self._estimator is not None and start_s == self._start_t and not self._track.confirmed

    @property
    def buffered(self) -> int:
        """Number of samples held (measurements waiting, and the inputs kept for interpolation);
        a velocity sample is both a pending measurement and an input, and counts once."""
        return len(self._buffer)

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

    # -------------------------------------------------------------------------- input
    def push(self, sample: Sample, now: float | None = None) -> str | None:
        """Buffer one sample. Returns None if buffered, else the rejection reason (counted in
        :attr:`stats`). ``now`` [s] is the current clock for the future-stamp check (default:
        the ``now`` of the last tick; no check before the first tick). A fix (a velocity
        sample) is held at its stamp minus ``fix_delay_s`` (``velocity_delay_s``): the time of
        what it measures."""
        delay = self.params.delay_of(sample.kind)
        if delay > 0.0:
            sample = replace(sample, stamp=sample.stamp - delay)
        reason = self._buffer.add(sample, now)
        if reason is not None:
            return self.reject(reason)
        self.accepted[sample.kind] += 1
        return None

    # --------------------------------------------------------------------------- tick
    def tick(self, now: float, horizon: float | None = None) -> list[Estimate]:
        """Process every step up to ``now - latency_s`` [s] (module docstring) and return the
        estimates, in time order. A clock that jumps back by more than 1 s clears the buffer
        and restarts the filter (datum kept). ``tick(last stamp + latency_s)`` flushes a replay.
        ``horizon`` [s], when given, holds processing further back (never beyond ``now -
        latency_s``): the node's wall-clock wait under a fast simulated clock."""
        if not math.isfinite(now):
            raise ValueError(f"tick time must be finite, got {now!r}")
        last_now = self._buffer.last_now
        if last_now is not None and now < last_now - CLOCK_JUMP_BACK_S:
            datum = self._datum
            self._stop("clock_jumped_back")
            self._clear_buffers()
            self._datum = datum
            self.stats["clock_jumped_back"] += 1
        self._buffer.last_now = now
        limit = now - self.params.latency_s
        horizon = limit if horizon is None else min(horizon, limit)
        if horizon <= self._buffer.horizon or self.fatal is not None:
            return []
        self._buffer.horizon = horizon
        out: list[Estimate] = []
        while True:
            group = self._buffer.head_group(horizon)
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
    def _pop(self, group: list[Pending]) -> list[Pending]:
        """Remove ``group`` from the buffer; returns the items not rate-limited, counting the others."""
        self._buffer.remove(group)
        kept = []
        for item in group:
            if item.stamp < self._last_measurement[item.kind] + self._min_meas_interval:
                self.stats[f"{item.kind}_rate_limited"] += 1
            else:
                kept.append(item)
        return kept

    def _measurement_step(self, group: list[Pending]) -> Estimate | None:
        stamp = group[0].stamp
        items = self._pop(group)
        if not items:
            return None
        present = {it.kind for it in items}
        kinds = tuple(k for k in MEASURED_KINDS if k in present)
        estimate = self._step(stamp, self._measurement(stamp, items), kinds)
        if self._lost_at == stamp:
            self._initialize_from(items)  # the fix that showed the loss starts the new track
            return None
        return estimate

    def _step(self, t: float, y: Measurement | None, kinds: tuple[str, ...]) -> Estimate | None:
        """One estimator step to ``t`` with the measurement ``y`` (or none) of ``kinds``."""
        inputs = self._buffer.step_inputs(self._t, t)
        if inputs is None:
            self.stats["input_timeout"] += 1
            for kind in kinds:
                self.stats[f"{kind}_stale_input"] += 1
            self._stop("input_timeout", t)
            return None
        gate = self.params.rejection_probability or None
        held_s, span_s = inputs.noise_age()
        try:
            estimate = self._estimator.step(t, inputs.u, y, gate=gate, held_s=held_s, span_s=span_s)
        except (ValueError, ArithmeticError) as exc:
            return self._fail("estimator_error", str(exc), t)
        if not (np.all(np.isfinite(estimate.x)) and np.all(np.isfinite(estimate.P))):
            return self._fail("non_finite_estimate", f"estimate at t={t:.3f} s is not finite", t)
        self._t = t
        for kind in kinds:
            self._last_measurement[kind] = t
        for sensor in estimate.diagnostics.get("refused", ()):
            self.stats[f"{sensor}_gated"] += 1
        estimate.diagnostics["source"] = "+".join(kinds) if kinds else "predict"
        estimate.diagnostics["held_s"] = inputs.held_s  # read after its sample (core.hold_bridge)
        estimate.diagnostics["start_s"] = self._start_t  # the stamp of this filter's start
        if "fix" in kinds and self._track.lost(t, bool(estimate.diagnostics.get("rejected"))):
            reason = "start_refuted" if self._track.refuted else "track_lost"
            if self._track.refuted:
                self.refuted_starts.add(self._start_t)
            self.stats[reason] += 1
            self._stop(reason, t)
            self._lost_at = t
            self._buffer.fix_velocity.restart()  # no derived velocity across the jump
        elif "altitude" in kinds and self._height.lost(
                t, "altitude" in estimate.diagnostics.get("refused", ())):
            # the baro refused as often: the height ran away and the gate keeps out what would
            # bring it back (a vertical rate that was wrong); restart on the baro height
            self.stats["height_lost"] += 1
            self._stop("height_lost", t)
            self._lost_at = t
        return estimate

    def _stop(self, reason: str, t: float | None = None) -> None:
        """Stop the running filter (it restarts at the next valid fix), recording why."""
        if self._estimator is not None:
            self._source_noise = self._estimator.source_noise
            self.restarts[reason] += 1
            self.last_restart = reason if t is None else f"{reason} at t={t:.3f} s"
        self._estimator = None
        self._t = -math.inf
        self._track.clear()
        self._height.clear()

    def _fail(self, reason: str, message: str, t: float) -> None:
        self.stats[reason] += 1
        self.last_error = message
        self._stop(reason, t)
        return None

    def _try_initialize(self, group: list[Pending]) -> None:
        """Start the filter at the head group if it holds a fix with a height and a velocity is at hand."""
        self._initialize_from(self._pop(group))

    def _initialize_from(self, items: list[Pending]) -> None:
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
        inputs = self._buffer.step_inputs(fix.stamp, fix.stamp)
        if inputs is None:
            self.stats["fix_waiting_for_velocity"] += 1
            return
        if self._datum is None:
            self._datum = Datum(fix.lat_deg, fix.lon_deg, height)
        elif self._configured_datum is not None and not self.params.datum:
            problem = far_datum_problem(self._datum, fix.lat_deg, fix.lon_deg,
                                        self.params.max_datum_distance_km)
            if problem is not None:
                self.fatal = problem
                self.stats["datum_too_far"] += 1
                return
        p = self.params
        try:
            estimator = self._factory(self.model, method=p.method, particles=p.particles, seed=p.seed,
                                      datum=self._datum, forgetting_factor=p.forgetting_factor or None,
                                      resampling=p.resampling or None)
            start = self._rows(replace(fix, alt_m=height), fix.stamp)  # the fix's row, its height filled
            estimator.initialize_from_fix(fix.stamp, start, inputs.u)
            if self._source_noise is not None:
                estimator.adopt_source_noise(self._source_noise)
        except (ValueError, ArithmeticError) as exc:
            self._fail("init_failed", str(exc), fix.stamp)
            return
        self._estimator = estimator
        self._t = fix.stamp
        self._start_t = fix.stamp
        self._last_measurement = dict.fromkeys(MEASURED_KINDS, -math.inf)
        self._last_measurement["fix"] = fix.stamp
        self.stats["initializations"] += 1

    # --------------------------------------------------------------------- measurements
    def _measurement(self, stamp: float, items: list[Pending]) -> Measurement:
        """One Measurement with every row that arrived at ``stamp``."""
        y = Measurement()
        for it in items:
            if it.kind == "altitude":
                self._last_altitude = (it.stamp, it.sample.alt_m)
            y = y.merge(self._rows(it.sample, stamp))
        return y

    def _rows(self, sample: Sample, stamp: float) -> Measurement:
        """The measurement rows of one sample at the step's ``stamp`` (``measurements.ROWS``),
        counting what its builder found wrong."""
        part, problem = ROWS[sample.kind](sample, stamp, self._buffer)
        if problem is not None:
            self.stats[problem] += 1
        return part

    def _prune(self) -> None:
        self._buffer.prune(self._t if self._estimator is not None else self._buffer.horizon)

