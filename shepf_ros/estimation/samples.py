"""Time-stamped input samples, the common currency of the node, the replay and the MAVLink bridge.

All stamps are the message header stamps in seconds (float, ROS time or sim time), never the
arrival time. All vectors are in the *local* NED axes at the aircraft (x north, y east, z down);
conversion from ROS's ENU convention (REP 103) happens in ``io/convert.py``.
"""
from __future__ import annotations

from dataclasses import dataclass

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

    stamp: float
    alt_m: float
    var_m2: float | None = None


@dataclass(frozen=True)
class VelocitySample:
    """Ground velocity (3,) [m/s] in local NED axes."""

    stamp: float
    v_ned: np.ndarray


@dataclass(frozen=True)
class ImuSample:
    """Kinematic acceleration (3,) [m/s^2] in local NED axes, gravity already removed."""

    stamp: float
    a_ned: np.ndarray


Sample = FixSample | AltitudeSample | VelocitySample | ImuSample
