"""MAVLink -> estimator input samples: pure mapping, time mapping, link monitoring, ``.tlog`` reading.

No rclpy here: the ``mavlink_bridge`` node wraps :class:`MavlinkMapper` for live links, and
``shepf-replay`` uses :func:`read_tlog` for telemetry logs, so both use the same code.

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

Time mapping (:class:`BootClock`): MAVLink stamps are the autopilot's time since boot
(``time_boot_ms``, ``time_usec``). The first stamped message fixes the offset
``ros = boot + (host - boot)_first``, where ``host`` is the receiving host's clock (live link)
or the ``.tlog`` record time (offline). The offset is kept (so the autopilot's clock, not the
link's jitter, spaces the samples) and re-estimated when boot time goes backwards by more than
``reboot_threshold_s`` (a reboot), or when mapped and host time drift apart by more than
``max_skew_s``. A ``time_boot_ms`` wrap (uint32, every 49.7 days) is recognised as a backward
step from the last 60 s before 2^32 ms and unwrapped instead of treated as a reboot.
``time_usec`` values above 1e15 us are UNIX epoch time (MAVLink's rule "infer the base from the
magnitude") and used as they are. Messages without a stamp (``VFR_HUD``) get the host time.
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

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

UINT16_UNKNOWN = 65535
STATUS_SBAS_FIX = 1  # sensor_msgs/NavSatStatus
STATUS_GBAS_FIX = 2
BOOT_MS_WRAP_S = 2**32 / 1000.0  # time_boot_ms wraps after this many seconds
EPOCH_USEC_THRESHOLD = 1e15  # time_usec above this is UNIX epoch time, below it time since boot
TWO_D_FIX_VERTICAL_VAR_M2 = 1.0e6  # a 2D fix carries no altitude: sigma 1 km

# fix_type (MAVLink GPS_FIX_TYPE) -> NavSatStatus.status
_FIX_STATUS = {0: STATUS_NO_FIX, 1: STATUS_NO_FIX, 2: STATUS_FIX, 3: STATUS_FIX, 4: STATUS_SBAS_FIX,
               5: STATUS_GBAS_FIX, 6: STATUS_GBAS_FIX, 7: STATUS_FIX, 8: STATUS_FIX}

# ---------------------------------------------------------------------------------------------
# Samples the bridge produces beyond estimation.samples
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# Time
# ---------------------------------------------------------------------------------------------
class BootClock:
    """Autopilot time since boot [s] -> ROS time [s] (see the module docstring).

    ``resyncs`` counts offset re-estimations after the first (reboots and skew resets),
    ``wraps`` the unwrapped ``time_boot_ms`` roll-overs.
    """

    def __init__(self, reboot_threshold_s: float = 1.0, max_skew_s: float = 10.0):
        if not reboot_threshold_s > 0 or not max_skew_s > 0:
            raise ValueError("reboot_threshold_s and max_skew_s must be positive")
        self.reboot_threshold_s = float(reboot_threshold_s)
        self.max_skew_s = float(max_skew_s)
        self.offset: float | None = None
        self._last_boot = -math.inf  # largest unwrapped boot time seen since the last sync [s]
        self._wrap_s = 0.0
        self.resyncs = 0
        self.wraps = 0

    def to_ros(self, boot_s: float, host_s: float, wraps_at: float | None = None) -> float:
        """ROS time [s] of a message stamped ``boot_s`` [s since boot], received at ``host_s``.

        ``wraps_at`` is the stamp's roll-over period [s] (``BOOT_MS_WRAP_S`` for time_boot_ms).
        """
        if not (math.isfinite(boot_s) and math.isfinite(host_s)):
            raise ValueError(f"non-finite time: boot {boot_s!r}, host {host_s!r}")
        t = boot_s + self._wrap_s
        if self.offset is not None and t < self._last_boot - self.reboot_threshold_s:
            wrapped = wraps_at is not None and self._last_boot - self._wrap_s > wraps_at - 60.0
            if wrapped and boot_s < 60.0:
                self._wrap_s += wraps_at
                self.wraps += 1
                t = boot_s + self._wrap_s
            else:
                self._sync(t, host_s)
        if self.offset is None:
            self._sync(t, host_s, first=True)
        elif abs(t + self.offset - host_s) > self.max_skew_s:
            self._sync(t, host_s)
        self._last_boot = max(self._last_boot, t)
        return t + self.offset

    def _sync(self, t: float, host_s: float, first: bool = False) -> None:
        self.offset = host_s - t
        self._last_boot = t
        if not first:
            self.resyncs += 1


class LinkMonitor:
    """Heartbeat bookkeeping: the link is up while heartbeats arrive within ``timeout_s``.

    ``state(now)`` is ``"waiting"`` (never heard), ``"ok"`` or ``"lost"``; ``losses`` and
    ``recoveries`` count transitions (evaluated on each ``state`` / ``heartbeat`` call).
    """

    def __init__(self, timeout_s: float = 3.0):
        if not timeout_s > 0:
            raise ValueError("timeout_s must be positive")
        self.timeout_s = float(timeout_s)
        self.last_heartbeat: float | None = None
        self.losses = 0
        self.recoveries = 0
        self._lost = False

    def heartbeat(self, now: float) -> None:
        """Record a heartbeat received at ``now`` [s, host clock]."""
        self.state(now)
        if self._lost:
            self._lost = False
            self.recoveries += 1
        self.last_heartbeat = float(now)

    def state(self, now: float) -> str:
        """Link state at ``now`` [s]; counts a loss the first time the timeout is exceeded."""
        if self.last_heartbeat is None:
            return "waiting"
        if not self._lost and now - self.last_heartbeat > self.timeout_s:
            self._lost = True
            self.losses += 1
        return "lost" if self._lost else "ok"


# ---------------------------------------------------------------------------------------------
# Mapping
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# .tlog
# ---------------------------------------------------------------------------------------------
class TlogError(Exception):
    """A telemetry log that cannot be read; one-line message."""


def read_tlog(path: str | Path, mapper: MavlinkMapper | None = None) -> Iterator[tuple[float, list]]:
    """Yield ``(log_time_s, samples)`` for every MAVLink message of the ``.tlog`` at ``path``.

    A ``.tlog`` is a sequence of (8-byte big-endian UNIX time [us], MAVLink packet); the log
    time is the receiving ground station's clock and drives :class:`BootClock`. Corrupt bytes
    are skipped by pymavlink and counted in ``mapper.counts["bad data"]``. Raises
    :class:`TlogError` when the file is missing or holds no MAVLink message at all.
    """
    from pymavlink import mavutil  # imported here: the mapping itself needs no pymavlink

    path = Path(path)
    if not path.is_file():
        raise TlogError(f"no such file: {path}")
    mapper = mapper or MavlinkMapper()
    try:
        conn = mavutil.mavlink_connection(str(path), robust_parsing=True)
    except OSError as exc:
        raise TlogError(f"cannot read {path}: {exc}") from exc
    seen = 0
    try:
        while True:
            position = conn.f.tell()
            try:
                msg = conn.recv_match(blocking=False)
            except Exception as exc:  # pymavlink raises plain Exceptions on garbage it cannot skip
                mapper.counts["bad data"] += 1
                mapper.last_error = str(exc)
                if conn.f.tell() == position:  # no progress: give up on the rest of the file
                    break
                continue
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                mapper.counts["bad data"] += 1
                continue
            seen += 1
            yield float(msg._timestamp), mapper.map(msg, msg._timestamp)
    finally:
        conn.close()
    if seen == 0:
        raise TlogError(f"{path} holds no MAVLink messages (not a .tlog, or corrupt)")
