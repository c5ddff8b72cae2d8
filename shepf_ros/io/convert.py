"""ROS messages -> input samples (the node's and the replay's readers), without rclpy.

Message arguments are duck-typed: rclpy messages and rosbags-deserialised messages have the
same field names, so both work. A message that cannot become a sample raises
:class:`ConversionError`, whose ``reason`` is the counter name the node and the replay report.

Frames (REP 103): ``"enu"`` means ENU world axes and a FLU body (x forward, y left, z up);
``"ned"`` means NED world axes and an FRD body. Samples are always in local NED axes
(:mod:`shepf_ros.core.frames`). The other direction, samples and estimates -> messages, is
:mod:`shepf_ros.io.messages`.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.frames import ENU_NED, GRAVITY, quaternion_to_matrix
from ..estimation.samples import (
    COVARIANCE_TYPE_UNKNOWN,
    AltitudeSample,
    FixSample,
    ImuSample,
    VelocitySample,
)
from .atmosphere import isa_altitude, isa_slope

FRAMES = ("enu", "ned")


class ConversionError(ValueError):
    """A message that cannot become a sample; ``reason`` is the counter name for diagnostics."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


# ---------------------------------------------------------------------------------- stamps
def stamp_to_sec(stamp) -> float:
    """``builtin_interfaces/Time`` (``sec``, ``nanosec``) -> seconds (float)."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def check_frame(frame: str) -> None:
    """Raise ``ValueError`` unless ``frame`` names one of :data:`FRAMES`."""
    if frame not in FRAMES:
        raise ValueError(f"frame must be 'enu' or 'ned', got {frame!r}")


def _vec(v) -> np.ndarray:
    return np.array([float(v.x), float(v.y), float(v.z)])


# ------------------------------------------------------------------- messages -> samples
def navsatfix_to_sample(msg) -> FixSample:
    """``sensor_msgs/NavSatFix`` -> :class:`FixSample` (validity is judged by the pipeline).

    The covariance (ENU, m^2, row-major) is kept unless ``position_covariance_type`` is UNKNOWN.
    """
    cov_type = int(msg.position_covariance_type)
    cov = None
    if cov_type != COVARIANCE_TYPE_UNKNOWN:
        cov = np.asarray(msg.position_covariance, dtype=float).reshape(3, 3)
    return FixSample(
        stamp=stamp_to_sec(msg.header.stamp),
        lat_deg=float(msg.latitude),
        lon_deg=float(msg.longitude),
        alt_m=float(msg.altitude),
        status=int(msg.status.status),
        covariance_enu=cov,
        covariance_type=cov_type,
    )


def point_altitude_to_sample(msg) -> AltitudeSample:
    """``geometry_msgs/PointStamped`` with ``point.z`` = altitude MSL [m] -> :class:`AltitudeSample`."""
    return AltitudeSample(stamp=stamp_to_sec(msg.header.stamp), alt_m=float(msg.point.z), var_m2=None)


def fluid_pressure_to_sample(msg, qnh_pa: float) -> AltitudeSample:
    """``sensor_msgs/FluidPressure`` (static pressure [Pa], variance [Pa^2], 0 = unknown) ->
    :class:`AltitudeSample` by the ISA with ``qnh_pa`` [Pa]; the variance is propagated to m^2
    with the local slope dh/dp."""
    p = float(msg.fluid_pressure)
    if not (math.isfinite(p) and p > 0.0):
        raise ConversionError("pressure_invalid", f"static pressure must be positive [Pa], got {p!r}")
    h = float(isa_altitude(p, qnh_pa))
    var_p = float(msg.variance)
    var_h = None
    if math.isfinite(var_p) and var_p > 0.0:
        dh_dp = isa_slope(p, qnh_pa)  # [m/Pa]
        var_h = var_p * dh_dp * dh_dp
    return AltitudeSample(stamp=stamp_to_sec(msg.header.stamp), alt_m=h, var_m2=var_h)


def imu_to_sample(msg, frame: str = "enu", gravity: float = GRAVITY) -> ImuSample:
    """``sensor_msgs/Imu`` -> kinematic acceleration in local NED axes, gravity removed.

    ``a_world = R(q) f_body + g_world`` with the specific force ``f_body`` (linear_acceleration)
    and ``g_world`` = (0, 0, -g) in ENU or (0, 0, +g) in NED; then ENU -> NED if needed.
    A message without orientation (``orientation_covariance[0] == -1``) raises
    :class:`ConversionError`.
    """
    check_frame(frame)
    if float(msg.orientation_covariance[0]) == -1.0:
        raise ConversionError("imu_no_orientation", "Imu message carries no orientation")
    q = msg.orientation
    try:
        rot = quaternion_to_matrix(q.x, q.y, q.z, q.w)
    except ValueError as exc:
        raise ConversionError("imu_bad_orientation", str(exc)) from None
    a_world = rot @ _vec(msg.linear_acceleration)
    if frame == "enu":
        a_world[2] -= gravity
        a_ned = ENU_NED @ a_world
    else:
        a_world[2] += gravity
        a_ned = a_world
    return ImuSample(stamp=stamp_to_sec(msg.header.stamp), a_ned=a_ned)


def twist_to_sample(msg, frame: str = "enu") -> VelocitySample:
    """``geometry_msgs/TwistStamped`` ground velocity [m/s] in local ENU (MAVROS) or NED axes
    -> :class:`VelocitySample` in local NED axes."""
    check_frame(frame)
    v = _vec(msg.twist.linear)
    return VelocitySample(stamp=stamp_to_sec(msg.header.stamp), v_ned=ENU_NED @ v if frame == "enu" else v)
