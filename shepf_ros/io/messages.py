"""Input samples and estimates -> ROS messages (rclpy or rosbags), without importing rclpy.

Builders take a :class:`MessageTypes` namespace so that the same code builds rclpy messages
(:meth:`MessageTypes.ros`) and rosbags typestore messages (:meth:`MessageTypes.rosbags`);
every field is passed explicitly because rosbags message classes have no defaults. The node
publishes :func:`estimate_to_msgs` and the replay writes it to its bag; the MAVLink bridge,
the tlog replay and ``shepf-sim`` build the input messages here. Frames as in
:mod:`shepf_ros.io.convert`; quaternions are ROS's (x, y, z, w), body -> world.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.frames import (
    ENU_NED,
    FLU_FRD,
    GRAVITY,
    matrix_to_quaternion,
    ned_frd_to_enu_flu,
    rpy_to_matrix,
    yaw_quaternion,
)
from ..estimation.samples import (
    COVARIANCE_TYPE_KNOWN,
    COVARIANCE_TYPE_UNKNOWN,
    AltitudeSample,
    FixSample,
    ImuSample,
    VelocitySample,
)
from .atmosphere import isa_pressure
from .convert import check_frame

# Variance [rad^2] marking the unknown roll and pitch of the published pose.
UNKNOWN_ANGLE_VARIANCE = 1.0e6


# ---------------------------------------------------------------------------------- stamps
def sec_to_sec_nanosec(t: float) -> tuple[int, int]:
    """Seconds -> (sec, nanosec) with 0 <= nanosec < 1e9; raises ``ValueError`` if not finite."""
    if not math.isfinite(t):
        raise ValueError(f"stamp must be finite, got {t!r}")
    sec = math.floor(t)
    nanosec = int(round((t - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return int(sec), nanosec


# -------------------------------------------------------------------- output layouts
def pose_covariance(P: np.ndarray) -> np.ndarray:
    """Fused covariance (n, n) whose first four states are (n, e, d, psi) -> the (36,) row-major
    6x6 covariance of a ``geometry_msgs/PoseWithCovariance`` in a NED frame (x, y, z = n, e, d;
    rotation about z = psi); roll and pitch are unknown: variance :data:`UNKNOWN_ANGLE_VARIANCE`,
    no correlation."""
    P = np.asarray(P, dtype=float)[:4, :4]
    idx = [0, 1, 2, 5]  # pose rows of n, e, d, psi
    cov = np.zeros((6, 6))
    cov[np.ix_(idx, idx)] = 0.5 * (P + P.T)
    cov[3, 3] = cov[4, 4] = UNKNOWN_ANGLE_VARIANCE
    return cov.reshape(36)


def track_frame_velocity(v_ned: np.ndarray, psi: float) -> np.ndarray:
    """Velocity (3,) in NED axes -> (3,) in the track-aligned frame (x along ``psi`` [rad],
    y to the right, z down): the odometry twist in its child frame."""
    c, s = math.cos(psi), math.sin(psi)
    v = np.asarray(v_ned, dtype=float)
    return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]])


def twist_covariance(sigma_mps: float) -> np.ndarray:
    """(36,) row-major twist covariance: linear ``sigma_mps^2`` [m^2/s^2], angular unknown."""
    cov = np.diag([sigma_mps**2] * 3 + [UNKNOWN_ANGLE_VARIANCE] * 3)
    return cov.reshape(36)


# --------------------------------------------------------------- samples -> messages
@dataclass(frozen=True)
class MessageTypes:
    """Message classes used by the builders, by short name."""

    Time: type
    Header: type
    NavSatStatus: type
    NavSatFix: type
    Point: type
    PointStamped: type
    FluidPressure: type
    Quaternion: type
    Vector3: type
    Imu: type
    Twist: type
    TwistStamped: type
    Pose: type
    PoseWithCovariance: type
    PoseWithCovarianceStamped: type
    TwistWithCovariance: type
    Odometry: type
    MultiArrayDimension: type
    MultiArrayLayout: type
    Float64MultiArray: type
    String: type

    NAMES = (  # ROS type names, in field order
        "builtin_interfaces/msg/Time", "std_msgs/msg/Header", "sensor_msgs/msg/NavSatStatus",
        "sensor_msgs/msg/NavSatFix", "geometry_msgs/msg/Point", "geometry_msgs/msg/PointStamped",
        "sensor_msgs/msg/FluidPressure", "geometry_msgs/msg/Quaternion", "geometry_msgs/msg/Vector3",
        "sensor_msgs/msg/Imu", "geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped",
        "geometry_msgs/msg/Pose", "geometry_msgs/msg/PoseWithCovariance",
        "geometry_msgs/msg/PoseWithCovarianceStamped", "geometry_msgs/msg/TwistWithCovariance",
        "nav_msgs/msg/Odometry", "std_msgs/msg/MultiArrayDimension", "std_msgs/msg/MultiArrayLayout",
        "std_msgs/msg/Float64MultiArray", "std_msgs/msg/String",
    )

    @staticmethod
    def ros() -> MessageTypes:
        """The ROS 2 Python message classes (needs the ROS message packages, not rclpy)."""
        import importlib

        classes = []
        for name in MessageTypes.NAMES:
            package, _, cls = name.split("/")
            classes.append(getattr(importlib.import_module(f"{package}.msg"), cls))
        return MessageTypes(*classes)

    @staticmethod
    def rosbags(typestore) -> MessageTypes:
        """The classes of a ``rosbags`` typestore (e.g. ``get_typestore(Stores.ROS2_JAZZY)``)."""
        return MessageTypes(*(typestore.types[name] for name in MessageTypes.NAMES))


def _header(types: MessageTypes, stamp: float, frame_id: str):
    sec, nanosec = sec_to_sec_nanosec(stamp)
    return types.Header(stamp=types.Time(sec=sec, nanosec=nanosec), frame_id=frame_id)


def _vector3(types: MessageTypes, v) -> object:
    return types.Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def fix_to_msg(sample: FixSample, types: MessageTypes, frame_id: str = "gps"):
    """:class:`FixSample` -> ``sensor_msgs/NavSatFix`` (service GPS; covariance type KNOWN
    when the sample has a covariance, unless the sample names a type)."""
    cov_type = sample.covariance_type
    if cov_type is None:
        cov_type = COVARIANCE_TYPE_UNKNOWN if sample.covariance_enu is None else COVARIANCE_TYPE_KNOWN
    cov = np.zeros(9)
    if sample.covariance_enu is not None:
        cov = np.asarray(sample.covariance_enu, float).reshape(9)
    return types.NavSatFix(
        header=_header(types, sample.stamp, frame_id),
        status=types.NavSatStatus(status=int(sample.status), service=1),
        latitude=float(sample.lat_deg), longitude=float(sample.lon_deg), altitude=float(sample.alt_m),
        position_covariance=cov.astype(np.float64), position_covariance_type=int(cov_type),
    )


def altitude_to_msg(sample: AltitudeSample, types: MessageTypes, frame_id: str = "map_ned"):
    """:class:`AltitudeSample` -> ``geometry_msgs/PointStamped`` (z = altitude MSL [m])."""
    return types.PointStamped(header=_header(types, sample.stamp, frame_id),
                              point=types.Point(x=0.0, y=0.0, z=float(sample.alt_m)))


def altitude_to_pressure_msg(sample: AltitudeSample, types: MessageTypes, qnh_pa: float,
                             frame_id: str = "baro"):
    """:class:`AltitudeSample` -> ``sensor_msgs/FluidPressure`` by the inverse ISA (variance 0 = unknown)."""
    return types.FluidPressure(header=_header(types, sample.stamp, frame_id),
                               fluid_pressure=float(isa_pressure(sample.alt_m, qnh_pa)), variance=0.0)


def velocity_to_msg(sample: VelocitySample, types: MessageTypes, frame: str = "enu", frame_id: str = "map"):
    """:class:`VelocitySample` -> ``geometry_msgs/TwistStamped`` in ENU (default) or NED axes."""
    check_frame(frame)
    v = np.asarray(sample.v_ned, float)
    v = ENU_NED @ v if frame == "enu" else v
    twist = types.Twist(linear=_vector3(types, v), angular=_vector3(types, (0, 0, 0)))
    return types.TwistStamped(header=_header(types, sample.stamp, frame_id), twist=twist)


def imu_to_msg(sample: ImuSample, rpy_ned, types: MessageTypes, frame: str = "enu",
               gravity: float = GRAVITY, frame_id: str = "imu_link"):
    """:class:`ImuSample` and the attitude ``rpy_ned`` (roll, pitch, yaw [rad] of the FRD body
    w.r.t. local NED) -> ``sensor_msgs/Imu``: orientation and specific force
    ``f_body = R^T (a - g)``; angular velocity unknown (covariance[0] = -1)."""
    check_frame(frame)
    r_nb = rpy_to_matrix(*[float(a) for a in rpy_ned])  # FRD body -> NED
    f_frd = r_nb.T @ (np.asarray(sample.a_ned, float) - np.array([0.0, 0.0, gravity]))
    if frame == "enu":
        rot, f_body = ned_frd_to_enu_flu(r_nb), FLU_FRD @ f_frd  # FLU body -> ENU
    else:
        rot, f_body = r_nb, f_frd
    x, y, z, w = matrix_to_quaternion(rot)
    unknown = np.zeros(9)
    unknown[0] = -1.0
    return types.Imu(
        header=_header(types, sample.stamp, frame_id),
        orientation=types.Quaternion(x=x, y=y, z=z, w=w), orientation_covariance=np.zeros(9),
        angular_velocity=_vector3(types, (0, 0, 0)), angular_velocity_covariance=unknown,
        linear_acceleration=_vector3(types, f_body), linear_acceleration_covariance=np.zeros(9),
    )


# ------------------------------------------------------------- estimate -> messages
def estimate_to_msgs(est, types: MessageTypes, frame_id: str, child_frame_id: str,
                     velocity_sigma_mps: float) -> dict[str, object]:
    """An ``Estimate`` -> the estimator's output messages, keyed by output topic role.

    ``pose`` PoseWithCovarianceStamped (position n, e, d [m] in ``frame_id``, orientation the
    azimuth psi as yaw about down, 6x6 covariance with unknown roll / pitch), ``mode_probabilities``
    Float64MultiArray (model-file order, the mode names comma-joined in the dimension label),
    ``mode`` String (MAP mode), ``odometry`` Odometry (pose plus ground velocity in the track
    frame of ``child_frame_id``). The node publishes these and the replay writes them to its bag.
    """
    header = _header(types, est.t, frame_id)
    pose = _pose(est, types)
    v = track_frame_velocity(est.v_ned, float(est.x[3]))
    twist = types.TwistWithCovariance(
        twist=types.Twist(linear=_vector3(types, v), angular=_vector3(types, (0, 0, 0))),
        covariance=twist_covariance(velocity_sigma_mps))
    return {
        "pose": types.PoseWithCovarianceStamped(header=header, pose=pose),
        "mode_probabilities": mode_probabilities_msg(est, types),
        "mode": types.String(data=est.map_mode_name),
        "odometry": types.Odometry(header=header, child_frame_id=child_frame_id, pose=pose, twist=twist),
    }


def pose_msg(est, types: MessageTypes, frame_id: str):
    """PoseWithCovarianceStamped of an estimate (or a smoothed estimate: ``t``, ``x``, ``P``)."""
    return types.PoseWithCovarianceStamped(header=_header(types, est.t, frame_id), pose=_pose(est, types))


def mode_probabilities_msg(est, types: MessageTypes):
    """Float64MultiArray of an estimate's mode probabilities (model-file order, names in the label)."""
    m = len(est.mode_names)
    dim = types.MultiArrayDimension(label=",".join(est.mode_names), size=m, stride=m)
    return types.Float64MultiArray(layout=types.MultiArrayLayout(dim=[dim], data_offset=0),
                                   data=np.asarray(est.mode_probabilities, dtype=np.float64))


def _pose(est, types: MessageTypes):
    qx, qy, qz, qw = yaw_quaternion(float(est.x[3]))
    return types.PoseWithCovariance(
        pose=types.Pose(position=types.Point(x=float(est.x[0]), y=float(est.x[1]), z=float(est.x[2])),
                        orientation=types.Quaternion(x=qx, y=qy, z=qz, w=qw)),
        covariance=pose_covariance(est.P))
