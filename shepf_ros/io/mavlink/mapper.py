"""MAVLink messages -> time-stamped samples (pure mapping: no I/O, no pymavlink import).

Field units (MAVLink common.xml, as pymavlink declares them):

* ``GPS_RAW_INT``: lat/lon [degE7], alt [mm] MSL, alt_ellipsoid [mm], eph/epv = HDOP/VDOP x 100
  (65535 unknown), h_acc/v_acc [mm] 1-sigma (MAVLink 2 extensions, 0 = unknown), vel [cm/s],
  cog [cdeg] (65535 unknown), fix_type (0/1 no fix, 2 2D, 3 3D, 4 DGPS, 5/6 RTK float/fixed).
* ``GLOBAL_POSITION_INT``: vx/vy/vz [cm/s] in local NED axes.
* ``ATTITUDE``: roll/pitch/yaw [rad], FRD body w.r.t. NED (z-y-x Euler angles);
  ``ATTITUDE_QUATERNION`` q1..q4 = (w, x, y, z), the same rotation.
* ``SCALED_IMU``: acc [mG], gyro [mrad/s], body FRD; ``HIGHRES_IMU``: acc [m/s^2], gyro [rad/s].
* ``VFR_HUD``: alt [m] MSL (no timestamp); ``ALTITUDE``: altitude_amsl [m];
  ``SCALED_PRESSURE``: press_abs [hPa].

Stamps: time since boot goes through :class:`~shepf_ros.io.mavlink.clock.BootClock`;
``time_usec`` values above 1e15 us are UNIX epoch time (MAVLink's rule "infer the base from the
magnitude") and used as they are. Messages without a stamp (``VFR_HUD``) get the host time.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from shepf_ros.core.frames import GRAVITY, quaternion_to_matrix, rpy_to_matrix
from shepf_ros.estimation.samples import (
    COVARIANCE_TYPE_APPROXIMATED,
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    COVARIANCE_TYPE_UNKNOWN,
    STATUS_FIX,
    STATUS_NO_FIX,
    AltitudeSample,
    FixSample,
    ImuSample,
    VelocitySample,
)
from shepf_ros.io.mavlink.clock import BOOT_MS_WRAP_S, BootClock

UINT16_UNKNOWN = 65535
STATUS_SBAS_FIX = 1  # sensor_msgs/NavSatStatus
STATUS_GBAS_FIX = 2
EPOCH_USEC_THRESHOLD = 1e15  # time_usec above this is UNIX epoch time, below it time since boot
TWO_D_FIX_VERTICAL_VAR_M2 = 1.0e6  # a 2D fix carries no altitude: sigma 1 km

# fix_type (MAVLink GPS_FIX_TYPE) -> NavSatStatus.status
_FIX_STATUS = {0: STATUS_NO_FIX, 1: STATUS_NO_FIX, 2: STATUS_FIX, 3: STATUS_FIX, 4: STATUS_SBAS_FIX,
               5: STATUS_GBAS_FIX, 6: STATUS_GBAS_FIX, 7: STATUS_FIX, 8: STATUS_FIX}


# Samples the bridge produces beyond estimation.samples
@dataclass(frozen=True)
class AttitudeImuSample:
    """Attitude plus body rates and specific force, as an IMU driver reports them.

    ``r_ned_frd`` (3, 3) rotation body FRD -> NED; ``f_frd`` (3,) specific force [m/s^2] (reads
    (0, 0, -g) at rest, level); ``omega_frd`` (3,) body rates [rad/s].
    """

    stamp: float
    r_ned_frd: np.ndarray
    f_frd: np.ndarray
    omega_frd: np.ndarray

    def to_imu_sample(self) -> ImuSample:
        """Kinematic acceleration in local NED, gravity removed: ``a = R f + (0, 0, g)``."""
        a_ned = self.r_ned_frd @ self.f_frd + np.array([0.0, 0.0, GRAVITY])
        return ImuSample(self.stamp, a_ned)


@dataclass(frozen=True)
class PressureSample:
    """Static pressure [Pa] (sensor_msgs/FluidPressure), variance [Pa^2] or None (unknown)."""

    stamp: float
    pressure_pa: float
    var_pa2: float | None = None


ALTITUDE_SOURCES = ("vfr_hud", "altitude", "none")
VELOCITY_SOURCES = ("global_position", "gps_raw")
FIX_ALTITUDES = ("msl", "ellipsoid")


class MavlinkMapper:
    """Turns pymavlink messages into time-stamped samples.

    ``map(msg, host_s)`` returns a list (usually 0 or 1 items) of :class:`FixSample`,
    :class:`VelocitySample`, :class:`AltitudeSample`, :class:`AttitudeImuSample`,
    :class:`PressureSample`. Only messages from ``system_id`` are used (0: the first system
    that sends a vehicle HEARTBEAT or sensor data). ``counts`` counts mapped messages by type
    and ignored ones by reason (``"other system"``, ``"no fix"``, ``"no attitude"``, ...).

    Parameters: ``uere_m`` [m], the user range error that turns HDOP/VDOP into a 1-sigma
    position error when h_acc/v_acc are absent; ``fix_altitude`` ``"msl"`` (GPS_RAW_INT.alt,
    consistent with barometric altitude and an MSL datum) or ``"ellipsoid"``;
    ``velocity_source`` ``"global_position"`` (3-D NED velocity) or ``"gps_raw"``
    (vel / cog: horizontal only, v_d = 0); ``altitude_source`` ``"vfr_hud"``, ``"altitude"``
    (ALTITUDE.altitude_amsl) or ``"none"``; ``altitude_var_m2`` the variance given to altitude
    samples (None = unknown); ``attitude_timeout_s`` the largest age of the attitude combined
    with an accelerometer message.
    """

    def __init__(self, *, system_id: int = 0, uere_m: float = 1.0, fix_altitude: str = "msl",
                 velocity_source: str = "global_position", altitude_source: str = "vfr_hud",
                 altitude_var_m2: float | None = None, attitude_timeout_s: float = 0.5,
                 clock: BootClock | None = None):
        for name, value, allowed in (("fix_altitude", fix_altitude, FIX_ALTITUDES),
                                     ("velocity_source", velocity_source, VELOCITY_SOURCES),
                                     ("altitude_source", altitude_source, ALTITUDE_SOURCES)):
            if value not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(allowed)}, got {value!r}")
        if not (math.isfinite(uere_m) and uere_m > 0):
            raise ValueError(f"uere_m must be a positive number of metres, got {uere_m!r}")
        if altitude_var_m2 is not None and not (math.isfinite(altitude_var_m2) and altitude_var_m2 > 0):
            raise ValueError(f"altitude_var_m2 must be positive or None, got {altitude_var_m2!r}")
        self.system_id = int(system_id)
        self.uere_m = float(uere_m)
        self.fix_altitude = fix_altitude
        self.velocity_source = velocity_source
        self.altitude_source = altitude_source
        self.altitude_var_m2 = altitude_var_m2
        self.attitude_timeout_s = float(attitude_timeout_s)
        self.clock = clock or BootClock()
        self.counts: Counter[str] = Counter()
        self.last_error = ""
        self._attitude: tuple[float, np.ndarray] | None = None  # (stamp, R (3, 3)) of the last attitude
        self._handlers = {
            "GPS_RAW_INT": self._gps_raw_int,
            "GLOBAL_POSITION_INT": self._global_position_int,
            "ATTITUDE": self._attitude_euler,
            "ATTITUDE_QUATERNION": self._attitude_quaternion,
            "SCALED_IMU": self._scaled_imu,
            "HIGHRES_IMU": self._highres_imu,
            "VFR_HUD": self._vfr_hud,
            "ALTITUDE": self._altitude,
            "SCALED_PRESSURE": self._scaled_pressure,
        }

    def accepts(self, msg) -> bool:
        """True when ``msg`` comes from the tracked system (locks onto the first one seen)."""
        src = int(msg.get_srcSystem())
        if self.system_id == 0:
            kind = msg.get_type()
            if kind == "HEARTBEAT" and int(msg.type) == 6:  # MAV_TYPE_GCS: a ground station
                return False
            if kind == "HEARTBEAT" or kind in self._handlers:
                self.system_id = src
        return src == self.system_id

    def map(self, msg, host_s: float) -> list:
        """Samples from one pymavlink message received at ``host_s`` [s, host clock or log time]."""
        kind = msg.get_type()
        handler = self._handlers.get(kind)
        if handler is None:
            if kind == "HEARTBEAT":
                self.accepts(msg)
            return []
        if not self.accepts(msg):
            self.counts["other system"] += 1
            return []
        try:
            out = handler(msg, float(host_s))
        except (ValueError, ZeroDivisionError) as exc:
            self.counts[f"invalid {kind}"] += 1
            self.last_error = f"{kind}: {exc}"
            return []
        if out:
            self.counts[kind] += 1
        return out

    # --- time ----------------------------------------------------------------------------
    def _stamp_ms(self, msg, host_s: float) -> float:
        return self.clock.to_ros(msg.time_boot_ms * 1e-3, host_s, wraps_at=BOOT_MS_WRAP_S)

    def _stamp_us(self, time_usec: int, host_s: float) -> float:
        if time_usec > EPOCH_USEC_THRESHOLD:
            return time_usec * 1e-6
        return self.clock.to_ros(time_usec * 1e-6, host_s)

    # --- handlers ------------------------------------------------------------------------
    def _gps_raw_int(self, msg, host_s: float) -> list:
        stamp = self._stamp_us(msg.time_usec, host_s)
        out: list = []
        status = _FIX_STATUS.get(int(msg.fix_type), STATUS_FIX)
        if status == STATUS_NO_FIX:
            self.counts["no fix"] += 1
        else:
            out.append(self._fix(msg, stamp, status))
        if self.velocity_source == "gps_raw" and msg.vel != UINT16_UNKNOWN and msg.cog != UINT16_UNKNOWN:
            speed, cog = msg.vel * 0.01, math.radians(msg.cog * 0.01)
            out.append(VelocitySample(stamp, np.array([speed * math.cos(cog), speed * math.sin(cog), 0.0])))
        return out

    def _fix(self, msg, stamp: float, status: int) -> FixSample:
        lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
        if not (abs(lat) <= 90.0 and abs(lon) <= 180.0):
            raise ValueError(f"latitude/longitude out of range: {lat}, {lon}")
        use_ellipsoid = self.fix_altitude == "ellipsoid" and getattr(msg, "alt_ellipsoid", 0) != 0
        alt = (msg.alt_ellipsoid if use_ellipsoid else msg.alt) * 1e-3
        h_acc, v_acc = getattr(msg, "h_acc", 0), getattr(msg, "v_acc", 0)
        if h_acc > 0 and v_acc > 0:
            var_h, var_v, cov_type = (h_acc * 1e-3) ** 2, (v_acc * 1e-3) ** 2, COVARIANCE_TYPE_DIAGONAL_KNOWN
        elif msg.eph != UINT16_UNKNOWN and msg.epv != UINT16_UNKNOWN:
            var_h = (msg.eph * 0.01 * self.uere_m) ** 2
            var_v = (msg.epv * 0.01 * self.uere_m) ** 2
            cov_type = COVARIANCE_TYPE_APPROXIMATED
        else:
            var_h = var_v = 0.0
            cov_type = COVARIANCE_TYPE_UNKNOWN
        if int(msg.fix_type) == 2:  # 2D fix: the altitude is not measured
            var_v = TWO_D_FIX_VERTICAL_VAR_M2
        if cov_type == COVARIANCE_TYPE_UNKNOWN and var_v == 0.0:
            return FixSample(stamp, lat, lon, alt, status=status, covariance_enu=None,
                             covariance_type=COVARIANCE_TYPE_UNKNOWN)
        if cov_type == COVARIANCE_TYPE_UNKNOWN:  # 2D fix without any accuracy: a guess at best
            cov_type = COVARIANCE_TYPE_APPROXIMATED
        return FixSample(stamp, lat, lon, alt, status=status, covariance_enu=np.diag([var_h, var_h, var_v]),
                         covariance_type=cov_type)

    def _global_position_int(self, msg, host_s: float) -> list:
        if self.velocity_source != "global_position":
            return []
        stamp = self._stamp_ms(msg, host_s)
        return [VelocitySample(stamp, np.array([msg.vx, msg.vy, msg.vz], dtype=float) * 0.01)]

    def _attitude_euler(self, msg, host_s: float) -> list:
        r = rpy_to_matrix(msg.roll, msg.pitch, msg.yaw)
        return self._set_attitude(msg, host_s, r)

    def _attitude_quaternion(self, msg, host_s: float) -> list:
        q = np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float)
        if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-6:
            raise ValueError("attitude quaternion is not a rotation")
        return self._set_attitude(msg, host_s, quaternion_to_matrix(q[1], q[2], q[3], q[0]))

    def _set_attitude(self, msg, host_s: float, r: np.ndarray) -> list:
        if not np.all(np.isfinite(r)):
            raise ValueError("non-finite attitude")
        self._attitude = (self._stamp_ms(msg, host_s), r)
        self.counts["attitude"] += 1
        return []

    def _imu(self, stamp: float, f_frd: np.ndarray, omega_frd: np.ndarray) -> list:
        if not np.all(np.isfinite(f_frd)):
            raise ValueError("non-finite acceleration")
        if self._attitude is None or abs(stamp - self._attitude[0]) > self.attitude_timeout_s:
            self.counts["no attitude"] += 1
            return []
        return [AttitudeImuSample(stamp, self._attitude[1], f_frd, omega_frd)]

    def _scaled_imu(self, msg, host_s: float) -> list:
        stamp = self._stamp_ms(msg, host_s)
        f = np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float) * (GRAVITY * 1e-3)
        w = np.array([msg.xgyro, msg.ygyro, msg.zgyro], dtype=float) * 1e-3
        return self._imu(stamp, f, w)

    def _highres_imu(self, msg, host_s: float) -> list:
        stamp = self._stamp_us(msg.time_usec, host_s)
        f = np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float)
        w = np.array([msg.xgyro, msg.ygyro, msg.zgyro], dtype=float)
        return self._imu(stamp, f, w)

    def _altitude_sample(self, stamp: float, alt_m: float) -> list:
        if not math.isfinite(alt_m):
            raise ValueError("non-finite altitude")
        return [AltitudeSample(stamp, float(alt_m), self.altitude_var_m2)]

    def _vfr_hud(self, msg, host_s: float) -> list:
        if self.altitude_source != "vfr_hud":
            return []
        return self._altitude_sample(host_s, msg.alt)

    def _altitude(self, msg, host_s: float) -> list:
        if self.altitude_source != "altitude":
            return []
        return self._altitude_sample(self._stamp_us(msg.time_usec, host_s), msg.altitude_amsl)

    def _scaled_pressure(self, msg, host_s: float) -> list:
        if not (math.isfinite(msg.press_abs) and msg.press_abs > 0):
            raise ValueError(f"pressure must be positive, got {msg.press_abs!r} hPa")
        return [PressureSample(self._stamp_ms(msg, host_s), msg.press_abs * 100.0)]


def estimator_samples(mapped: list) -> list:
    """The subset of mapped samples the estimator consumes, as :mod:`shepf_ros.estimation.samples` types."""
    out = []
    for s in mapped:
        if isinstance(s, AttitudeImuSample):
            out.append(s.to_imu_sample())
        elif isinstance(s, FixSample | VelocitySample | AltitudeSample | ImuSample):
            out.append(s)
    return out
