"""Mapped MAVLink samples <-> the bridge's ROS messages (rclpy or rosbags types; no rclpy import).

The ``mavlink_bridge`` node publishes :func:`to_message`'s messages; the ``.tlog`` replay writes
the same messages to its output bag and turns them back into samples with the estimator node's
converters (the input roles', :data:`~shepf_ros.io.roles.ROLES`, with
:func:`in_bridge_axes`), so a replayed ``.tlog`` gives the estimator the samples that the
bridge and the estimator node give it live from the same MAVLink messages.

Conventions (REP 103 / 145): ``fix`` NavSatFix; ``velocity`` TwistStamped in ENU axes;
``imu`` Imu with the FLU body's orientation in ENU, specific force and body rates in FLU (all
covariances zero: unknown, values present); ``altitude`` PointStamped, z = altitude MSL [m];
``pressure`` FluidPressure [Pa]. Frame ids from the :class:`~shepf_ros.estimation.params.BridgeParams`.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from shepf_ros.core.frames import frd_to_flu, matrix_to_quaternion, ned_frd_to_enu_flu
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.samples import AltitudeSample, FixSample, VelocitySample
from shepf_ros.io import messages
from shepf_ros.io.mavlink.mapper import AttitudeImuSample, PressureSample

FRAME = "enu"  # the axes of velocity and imu


def to_message(sample, types: messages.MessageTypes, p) -> tuple[str, object] | None:
    """``(role, message)`` of one mapped sample (None for a kind the bridge does not publish);
    ``p`` is a :class:`~shepf_ros.estimation.params.BridgeParams` (its frame ids)."""
    if isinstance(sample, FixSample):
        return "fix", messages.fix_to_msg(sample, types, frame_id=p.fix_frame_id)
    if isinstance(sample, VelocitySample):
        return "velocity", messages.velocity_to_msg(sample, types, frame=FRAME, frame_id=p.velocity_frame_id)
    if isinstance(sample, AltitudeSample):
        return "altitude", messages.altitude_to_msg(sample, types, frame_id=p.altitude_frame_id)
    if isinstance(sample, AttitudeImuSample):
        return "imu", imu_message(sample, types, p.imu_frame_id)
    if isinstance(sample, PressureSample):
        return "pressure", types.FluidPressure(header=_header(types, sample.stamp, p.altitude_frame_id),
                                               fluid_pressure=float(sample.pressure_pa),
                                               variance=float(sample.var_pa2 or 0.0))
    return None


def imu_message(s: AttitudeImuSample, types: messages.MessageTypes, frame_id: str):
    """REP 103 Imu: FLU body orientation in ENU, specific force and body rates in FLU."""
    x, y, z, w = matrix_to_quaternion(ned_frd_to_enu_flu(s.r_ned_frd))
    f, omega = frd_to_flu(s.f_frd), frd_to_flu(s.omega_frd)
    unknown = np.zeros(9)  # covariance unknown (all zero, REP 145 style), values present
    return types.Imu(
        header=_header(types, s.stamp, frame_id),
        orientation=types.Quaternion(x=float(x), y=float(y), z=float(z), w=float(w)),
        orientation_covariance=unknown.copy(),
        angular_velocity=types.Vector3(x=float(omega[0]), y=float(omega[1]), z=float(omega[2])),
        angular_velocity_covariance=unknown.copy(),
        linear_acceleration=types.Vector3(x=float(f[0]), y=float(f[1]), z=float(f[2])),
        linear_acceleration_covariance=unknown.copy())


def in_bridge_axes(params: EstimatorParams) -> EstimatorParams:
    """The estimator's parameters as the node reading the bridge needs them: velocity and imu
    in the bridge's axes (``FRAME``)."""
    return replace(params, velocity_frame=FRAME, imu_frame=FRAME)

def _header(types: messages.MessageTypes, stamp: float, frame_id: str):
    sec, nanosec = messages.sec_to_sec_nanosec(stamp)
    return types.Header(stamp=types.Time(sec=sec, nanosec=nanosec), frame_id=frame_id)
