"""The pipeline's sample buffer: what is admitted, held in stamp order until the horizon passes,
and read as the inputs of a step.

Units: stamps [s] (header stamps, never arrival times); velocities [m/s] and accelerations
[m/s^2] in the local NED axes (``estimation/samples.py``).

Admission (:meth:`SampleBuffer.add`). A sample stamped at or before the :attr:`horizon` is
*late* and refused; so is one stamped more than ``future_tolerance_s`` after the clock, one
beyond ``buffer_limit``, and one whose content :func:`~.samples.sample_problem` refuses. A fix
with exactly the position of the previous one is refused (``fix_repeated``) when the newest
velocity says the vehicle has since moved more than ``REPEAT_DISTANCE_M``. A velocity sample
the fixes disagree with (:class:`~.fix_velocity.VelocityCheck`: the input distrusted, or this
one sample far off) is refused; one refused alone has the check's derived velocity in its place
unless one from the fixes is already pending at that stamp. At each fix the
velocity derived from the fixes (:class:`~.fix_velocity.FixVelocity`) is added, just before the
fix, when no velocity sample came for ``FIX_VELOCITY_AFTER_S`` or the velocity input is
distrusted; one added for a silence is withdrawn when a velocity sample that ends the silence (stamped
at most ``FIX_VELOCITY_AFTER_S`` before the fix, or at its stamp) arrives after it, before its
step: the buffer then holds what it would have held had the samples come in stamp order (a table
row of a fix and a velocity every 10 s: the row's fix comes first, and its own velocity, not one
from fixes 10 s apart, is that step's; a bag played at 10x on a busy machine: a velocity sample
can come 3 s of stamps after the fix it precedes).

Holding. Fixes, altitudes and velocity samples wait as pending measurements, sorted by stamp
(arrival order within a stamp); velocity and IMU samples are also kept as input series
(:class:`~.series.InputSeries`) for interpolation.

Inputs (:meth:`SampleBuffer.step_inputs`, a :class:`StepInputs`). The step from ``t_a`` to ``t_b`` uses
``u = (v(t_a), a(t_a))`` (6,) built from the samples stamped at or before ``t_b`` only: ``v`` is
linearly interpolated between the two velocity samples around ``t_a``; after the last one it
is carried on with the IMU (the last sample plus the IMU acceleration integrated since it,
trapezoids between the IMU samples: :meth:`SampleBuffer.imu_carry`), or held where the IMU does
not cover that time (none, or a hole of more than ``IMU_FRESH_S``); ``a`` is the IMU
acceleration, interpolated and held the same way (for at most ``IMU_FRESH_S``), or, without a
fresh IMU (or with
``use_imu`` false), the slope of the velocity between the same two samples (the last two when
holding). Velocity older than
``input_timeout_s`` at ``t_b`` is stale: no inputs. How the velocity was read (held how long,
or interpolated over what interval: ``held_s``, ``span_s``; and how old the samples were at
their stamps, ``lag_s``: a velocity derived from the fixes) goes to the step with ``u``: the
model widens the position's process noise by it (:meth:`StepInputs.noise_age`).
"""
from __future__ import annotations

import bisect
import math
from collections import Counter
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .fix_velocity import FixVelocity, VelocityCheck
from .params import EstimatorParams
from .samples import (
    SAMPLE_TYPES,
    AltitudeSample,
    FixSample,
    Sample,
    VelocitySample,
    sample_problem,
)
from .series import InputSeries

MERGE_EPS_S = 1e-6  # stamps this close [s] are one step
FIX_VELOCITY_AFTER_S = 3.0  # with no velocity sample for this long [s], the velocity comes from the fixes
IMU_FRESH_S = 1.0  # an IMU acceleration older than this [s] is not carried on: held for a whole gap
# it would carry a held velocity on quadratically (PX4, 10 s without input: 75 m off)
REPEAT_DISTANCE_M = 0.5  # a repeated fix is stale once the velocity says the vehicle moved this far [m]


@dataclass(frozen=True)
class Pending:
    """A measurement waiting for its step: stamp [s], kind (the sample's, one of
    ``measurements.MEASURED_KINDS``) and the sample."""

    stamp: float
    kind: str
    sample: Sample


class StepInputs(NamedTuple):
    """What one step reads from the inputs: u (6,) = (v [m/s], a [m/s^2]) in the local NED axes;
    ``held_s`` [s], how long the velocity has been held after its last sample at the step's
    start (0 while interpolated, or carried on by an IMU: its error is then the IMU's);
    ``span_s`` [s], the interval of the two samples it is interpolated between (0 when held);
    ``lag_s`` [s], how long before their stamps the samples it is read from were the vehicle's
    velocity (``series.InputSeries.lag_at``; 0 for measured velocities)."""

    u: np.ndarray
    held_s: float
    span_s: float
    lag_s: float = 0.0

    def noise_age(self) -> tuple[float, float]:
        """``(held_s, span_s)`` for the process noise (``HybridEstimator.step``): a lagged
        velocity (one derived from the fixes) is as far from the vehicle's as one held for its
        lag longer, interpolated or not."""
        if self.lag_s > 0.0:
            return self.held_s + self.lag_s, 0.0
        return self.held_s, self.span_s


class SampleBuffer:
    """The samples admitted and not yet stepped over, and the horizon (see the module docstring).

    ``params``: the validated :class:`EstimatorParams` (its ``future_tolerance_s``,
    ``buffer_limit``, ``altitude_source``, ``use_imu``, ``input_timeout_s``); ``stats``: the
    Counter that counts ``velocity_from_fixes`` and, of them, ``velocity_from_fixes_distrusted``
    (the velocity input distrusted, not silent) (the pipeline's :attr:`stats`).
    """

    def __init__(self, params: EstimatorParams, stats: Counter):
        self.params = params
        self.stats = stats
        self.horizon = -math.inf  # samples stamped at or before this [s] are late
        self.last_now: float | None = None  # the clock [s] of the last tick
        self.fix_velocity = FixVelocity()
        self.velocity = InputSeries()
        self.imu = InputSeries()
        self._pending: list[tuple[tuple, Pending]] = []  # sorted by (stamp, seq)
        self._pending_velocity = 0  # velocity samples among them
        self._last_fix: tuple | None = None  # (stamp, (lat, lon, alt)) of the last fix accepted
        self._last_recorded_velocity = -math.inf  # stamp [s] of the newest velocity sample pushed
        self._velocity_check = VelocityCheck()
        self._seq = 0
        self._silence_velocities: list[Pending] = []  # velocities from fixes added for silences

    def __len__(self) -> int:
        """Number of samples held (measurements waiting, and the inputs kept for interpolation);
        a velocity sample is both a pending measurement and an input, and counts once."""
        return len(self._pending) - self._pending_velocity + len(self.velocity) + len(self.imu)

    # -------------------------------------------------------------------------- input
    def add(self, sample: Sample, now: float | None) -> str | None:
        """Admit one sample: None if buffered, else the reason it is refused (not counted here).
        ``now`` [s] is the clock for the future-stamp check (None: :attr:`last_now`)."""
        reason = self._check(sample, now)
        if reason is None and isinstance(sample, FixSample):
            position = (sample.lat_deg, sample.lon_deg, "nan" if math.isnan(sample.alt_m) else sample.alt_m)
            last = self._last_fix
            if last is not None and position == last[1] and self._moved(last[0], sample.stamp):
                reason = "fix_repeated"  # a receiver forward-filling a stale position: no new measurement
            else:
                self._last_fix = (sample.stamp, position)
        if reason is not None:
            return reason
        if isinstance(sample, VelocitySample):
            check = self._velocity_check
            if not check.trusts(sample):
                return "velocity_disagrees_with_fixes"
            if check.refused:  # this one sample, the input trusted: the fixes' velocity in its place
                self._stand_in(check.derived)
                return "velocity_disagrees_with_fixes"
            self._last_recorded_velocity = max(self._last_recorded_velocity, sample.stamp)
            self._withdraw_silence_velocity(sample.stamp)
        elif isinstance(sample, AltitudeSample):
            self.fix_velocity.add_height(sample.stamp, sample.alt_m)
            self._velocity_check.add_height(sample.stamp, sample.alt_m)
        elif isinstance(sample, FixSample):
            self._velocity_check.add_fix(sample)
            derived = self.fix_velocity.update(sample)
            silent = sample.stamp - self._last_recorded_velocity > FIX_VELOCITY_AFTER_S
            check = self._velocity_check
            if not check.trusted and check.derived is not None and check.derived.stamp == sample.stamp:
                derived = check.derived  # the input judged wrong: the check's longer derivation
            if derived is not None and (silent or not check.trusted):
                # before the fix: the fix's step has a velocity at its stamp; for a silence only
                # while trusted, withdrawn if a sample ends the silence
                self._add_derived(derived, withdrawable=check.trusted, distrusted=not check.trusted)
        self._insert(sample)
        return None

    def _stand_in(self, derived: VelocitySample | None) -> None:
        """Buffer the velocity derived from the fixes (stamped at a fix) in place of a refused
        sample, unless one is already pending at that stamp or its step has run."""
        if derived is None or derived.stamp <= self.horizon:
            return
        if any(abs(p.stamp - derived.stamp) <= MERGE_EPS_S for p in self._silence_velocities):
            return  # one for a silence, or a stand-in already (velocity samples every 0.1 s)
        self._add_derived(derived, withdrawable=True, distrusted=True)

    def _add_derived(self, derived: VelocitySample, withdrawable: bool, distrusted: bool) -> None:
        """Buffer a velocity derived from the fixes, counted (``velocity_from_fixes``; of them
        ``velocity_from_fixes_distrusted``: in place of an input judged wrong); ``withdrawable``:
        kept with the silence velocities, which a velocity sample ending the silence withdraws."""
        pending = self._insert(derived)
        if withdrawable and pending is not None:
            self._silence_velocities.append(pending)
        self.stats["velocity_from_fixes"] += 1
        if distrusted:
            self.stats["velocity_from_fixes_distrusted"] += 1

    def _moved(self, t_a: float, t_b: float) -> bool:
        """Whether the newest velocity at ``t_b`` carries the vehicle more than REPEAT_DISTANCE_M
        in t_a -> t_b (False without a velocity): a repeated position is then stale."""
        v = self.velocity.newest_value(t_b)
        return v is not None and float(np.linalg.norm(v)) * (t_b - t_a) > REPEAT_DISTANCE_M

    def _insert(self, sample: Sample) -> Pending | None:
        """Buffer one accepted sample; its pending measurement (None for an IMU sample)."""
        kind = sample.kind
        if kind == "imu":
            self.imu.insert(sample.stamp, np.asarray(sample.a_ned, dtype=float).copy())
            return None
        if kind == "velocity":
            self.velocity.insert(sample.stamp, np.asarray(sample.v_ned, dtype=float).copy(), sample.lag_s)
            self._pending_velocity += 1
        self._seq += 1
        pending = Pending(sample.stamp, kind, sample)
        bisect.insort(self._pending, ((sample.stamp, self._seq), pending), key=lambda it: it[0])
        return pending

    def _withdraw_silence_velocity(self, stamp: float) -> None:
        """Withdraw the velocities from fixes added for a silence that a velocity sample stamped
        ``stamp`` [s] ends (module docstring); :meth:`prune` keeps only those whose steps have
        not run yet."""
        ended = {id(d) for d in self._silence_velocities
                 if stamp - MERGE_EPS_S <= d.stamp <= stamp + FIX_VELOCITY_AFTER_S}
        if not ended:
            return
        self._silence_velocities = [d for d in self._silence_velocities if id(d) not in ended]
        for i in reversed([i for i, (_, item) in enumerate(self._pending) if id(item) in ended]):
            derived = self._pending.pop(i)[1]
            self._pending_velocity -= 1
            self.velocity.discard(derived.stamp, derived.sample.v_ned)
            self.stats["velocity_from_fixes"] -= 1

    def _check(self, sample, now: float | None) -> str | None:
        if not isinstance(sample, SAMPLE_TYPES):
            raise TypeError(f"not an input sample: {type(sample).__name__}")
        stamp = sample.stamp
        if not isinstance(stamp, (int, float)) or not math.isfinite(stamp):
            return "bad_stamp"
        ref = now if now is not None else self.last_now
        if ref is not None and stamp > ref + self.params.future_tolerance_s:
            return "future_stamp"
        if stamp <= self.horizon:
            return "late"
        if len(self) >= self.params.buffer_limit:
            return "buffer_full"
        return sample_problem(sample, use_altitude=self.params.altitude_source != "none",
                              use_imu=self.params.use_imu)

    # ------------------------------------------------------------------------- output
    def head_group(self, horizon: float) -> list[Pending]:
        """The pending measurements of the earliest stamp at or before ``horizon`` [s] (peeked)."""
        if not self._pending or self._pending[0][1].stamp > horizon:
            return []
        t0 = self._pending[0][1].stamp
        group = []
        for _, item in self._pending:
            if item.stamp > t0 + MERGE_EPS_S:
                break
            group.append(item)
        return group

    def remove(self, group: list[Pending]) -> None:
        """Remove ``group`` (a :meth:`head_group`) from the pending measurements."""
        del self._pending[:len(group)]
        self._pending_velocity -= sum(1 for item in group if item.kind == "velocity")

    def step_inputs(self, t_a: float, t_b: float) -> StepInputs | None:
        """The inputs of the step t_a -> t_b [s] (module docstring), or None when the velocity is stale."""
        timeout = self.params.input_timeout_s
        latest = self.velocity.latest_at(t_b)
        if latest is None or t_b - latest > timeout:
            return None
        v_a, v_slope = self.velocity.evaluate(t_a, t_b, timeout)
        accel = self.imu_at(t_a, t_b)
        held_s = span_s = 0.0
        if t_a > latest:  # holding: carry the last sample on with the IMU where it covers the hold
            carry = self.imu_carry(latest, t_a, t_b)
            if carry is None:
                held_s = t_a - latest
            else:
                v_a = v_a + carry
        elif t_a < latest and (before := self.velocity.latest_at(t_a)) is not None:
            span_s = self.velocity.stamps[bisect.bisect_right(self.velocity.stamps, t_a)] - before
        return StepInputs(np.concatenate([v_a, v_slope if accel is None else accel]), held_s, span_s,
                          self.velocity.lag_at(t_a, t_b))

    def imu_carry(self, t_v: float, t_a: float, t_b: float) -> np.ndarray | None:
        """Velocity change (3,) [m/s] from the velocity sample at ``t_v`` to ``t_a`` [s]: the IMU
        acceleration integrated over it (samples stamped <= ``t_b``), or None where the IMU does
        not cover it (off, none at or before t_v, or a hole longer than ``IMU_FRESH_S``: a
        velocity is then held, not carried on by one acceleration across the hole)."""
        if self.imu_at(t_a, t_b) is None:
            return None
        return self.imu.integral(t_v, t_a, t_b, IMU_FRESH_S)

    def imu_at(self, t: float, t_b: float) -> np.ndarray | None:
        """IMU acceleration (3,) [m/s^2] at t from the samples stamped <= t_b, None without one
        from the last ``IMU_FRESH_S`` before t_b."""
        latest = self.imu.latest_at(t_b)
        if not self.params.use_imu or latest is None or t_b - latest > IMU_FRESH_S:
            return None
        return self.imu.evaluate(t, t_b, IMU_FRESH_S)[0]

    def prune(self, t: float) -> None:
        """Drop the input samples no step starting at or after ``t`` [s] needs (nothing if t is
        not finite), and forget the velocities from fixes added for silences that the horizon
        has passed (stepped over: no longer to withdraw)."""
        self._silence_velocities = [d for d in self._silence_velocities if d.stamp > self.horizon]
        if math.isfinite(t):
            held_since = self.velocity.latest_at(t)  # a held velocity is carried on with the IMU since then
            self.velocity.prune_before(t)
            self.imu.prune_before(t if held_since is None else min(t, held_since))
