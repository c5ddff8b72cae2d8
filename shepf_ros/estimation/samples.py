"""Time-stamped input samples, the common currency of the node, the replay and the MAVLink bridge.

All stamps are the message header stamps in seconds (float, ROS time or sim time), never the
arrival time. All vectors are in the *local* NED axes at the aircraft (x north, y east, z down);
conversion from ROS's ENU convention (REP 103) happens in ``io/convert.py``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

# sensor_msgs/NavSatStatus and NavSatFix constants (REP 145), repeated here so that the core
# and the replay need no ROS message package.
STATUS_NO_FIX = -1
STATUS_FIX = 0
COVARIANCE_TYPE_UNKNOWN = 0
COVARIANCE_TYPE_APPROXIMATED = 1
COVARIANCE_TYPE_DIAGONAL_KNOWN = 2
COVARIANCE_TYPE_KNOWN = 3


@dataclass(frozen=True)
class FixSample:
    """GNSS fix. ``covariance_enu`` (3, 3) [m^2] in ENU as in NavSatFix, or None when unknown.

    ``covariance_type`` is NavSatFix's ``position_covariance_type``; None means "KNOWN when a
    covariance is given, else UNKNOWN".
    """

    kind: ClassVar[str] = "fix"
    stamp: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    status: int = STATUS_FIX
    covariance_enu: np.ndarray | None = None
    covariance_type: int | None = None


@dataclass(frozen=True)
class AltitudeSample:
    """Altitude [m] (MSL, same reference as the datum height), variance [m^2] or None."""

    kind: ClassVar[str] = "altitude"
    stamp: float
    alt_m: float
    var_m2: float | None = None


@dataclass(frozen=True)
class VelocitySample:
    """Ground velocity (3,) [m/s] in local NED axes; ``lag_s`` [s]: how long before its stamp
    the velocity it reports was the vehicle's (0: measured at its stamp; a slope through the
    recent fixes, ``fix_velocity.FixVelocity``: their mean stamp's velocity, stamped at the
    newest fix)."""

    kind: ClassVar[str] = "velocity"
    stamp: float
    v_ned: np.ndarray
    lag_s: float = 0.0


@dataclass(frozen=True)
class ImuSample:
    """Kinematic acceleration (3,) [m/s^2] in local NED axes, gravity already removed."""

    kind: ClassVar[str] = "imu"
    stamp: float
    a_ned: np.ndarray


Sample = FixSample | AltitudeSample | VelocitySample | ImuSample
SAMPLE_TYPES = (FixSample, AltitudeSample, VelocitySample, ImuSample)
KINDS = tuple(c.kind for c in SAMPLE_TYPES)  # every sample kind (the pipeline's counters)


def sample_problem(sample: Sample, use_altitude: bool = True, use_imu: bool = True) -> str | None:
    """Why the content of ``sample`` cannot be used (the counter name of the rejection), or None.

    A fix needs REP 145 validity (``status >= STATUS_FIX``, finite latitude and longitude,
    |lat| <= 90, |lon| <= 180 deg; a NaN altitude means none, infinity is refused); an
    altitude a finite value and a non-negative variance; velocity and acceleration three
    finite components. ``use_altitude`` / ``use_imu`` false refuse those kinds."""
    if isinstance(sample, FixSample):
        return _fix_reason(sample)
    if isinstance(sample, AltitudeSample):
        if not use_altitude:
            return "altitude_disabled"
        if not math.isfinite(sample.alt_m) or (sample.var_m2 is not None and not sample.var_m2 >= 0):
            return "altitude_not_finite"
        return None
    if isinstance(sample, VelocitySample):
        return None if _finite3(sample.v_ned) else "velocity_not_finite"
    if isinstance(sample, ImuSample):
        if not use_imu:
            return "imu_disabled"
        return None if _finite3(sample.a_ned) else "imu_not_finite"
    raise TypeError(f"not an input sample: {type(sample).__name__}")


def _finite3(v) -> bool:
    a = np.asarray(v, dtype=float)
    return a.shape == (3,) and bool(np.all(np.isfinite(a)))


def _fix_reason(fix: FixSample) -> str | None:
    """None if the fix is usable, else the rejection reason (REP 145 validity)."""
    if fix.status < STATUS_FIX:
        return "fix_no_fix"
    if not (math.isfinite(fix.lat_deg) and math.isfinite(fix.lon_deg)) or math.isinf(fix.alt_m):
        return "fix_not_finite"  # a NaN altitude is allowed: REP 145's "no altitude"
    if abs(fix.lat_deg) > 90.0 or abs(fix.lon_deg) > 180.0:
        return "fix_out_of_range"
    return None
