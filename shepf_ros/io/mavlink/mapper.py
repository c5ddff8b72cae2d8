"""MAVLink messages -> time-stamped samples (pure mapping: no I/O, no pymavlink import).

Field units (MAVLink common.xml, as pymavlink declares them):

* ``GPS_RAW_INT``: lat/lon [degE7], alt [mm] MSL, alt_ellipsoid [mm], eph/epv = HDOP/VDOP x 100
  (65535 unknown), h_acc/v_acc [mm] 1-sigma (MAVLink 2 extensions, 0 = unknown), vel [cm/s]
  ground speed, cog [cdeg] course over ground (65535 unknown; no vertical velocity),
  fix_type (0/1 no fix, 2 2D, 3 3D, 4 DGPS, 5/6 RTK float/fixed).
* ``GLOBAL_POSITION_INT`` (the autopilot's estimate): alt [mm] MSL, relative_alt [mm] above
  home, vx/vy/vz [cm/s] in local NED axes.
* ``ATTITUDE``: roll/pitch/yaw [rad], FRD body w.r.t. NED (z-y-x Euler angles);
  ``ATTITUDE_QUATERNION`` q1..q4 = (w, x, y, z), the same rotation.
* ``SCALED_IMU``: acc [mG], gyro [mrad/s], body FRD; ``HIGHRES_IMU``: acc [m/s^2], gyro [rad/s].
* ``ALTITUDE``: altitude_amsl [m] (NaN: none); ``VFR_HUD``: alt [m], MSL by common.xml, but
  the altitude above home from older ArduCopter versions and from a Copter with ``DEV_OPTIONS``
  bit 1 "VFR_HUD relative altitude" set (no timestamp); ``SCALED_PRESSURE``: press_abs [hPa];
  ``SYSTEM_TIME``: time_unix_usec [us] at time_boot_ms [ms].

Altitude (the ``altitude`` samples, MSL), by ``altitude_message``: ``auto`` takes
ALTITUDE.altitude_amsl once the link has sent a finite one, else GLOBAL_POSITION_INT.alt; both
are the autopilot's fused altitude (baro and GNSS through its EKF), not an independent
barometer (that is SCALED_PRESSURE, the ``pressure`` samples). ``vfr_hud_msl`` is the fallback
for a link with neither, for autopilots whose VFR_HUD.alt is known to be MSL; a VFR_HUD.alt
that matches GLOBAL_POSITION_INT's altitude above home rather than its MSL altitude is refused.
A home-relative altitude is never mapped as MSL.

Velocity, by ``velocity_source``: ``gps`` (GPS_RAW_INT vel / cog, the receiver's own, with the
vertical speed from the least-squares slope of the 3-D fixes' altitudes over
``gps_climb_window_s``: GPS_RAW_INT has no vertical velocity) or ``ekf`` (GLOBAL_POSITION_INT
vx, vy, vz).

Stamps, one time base (:class:`~shepf_ros.io.mavlink.clock.BootClock`): time since boot
(``time_boot_ms``, ``time_usec`` below 1e15 us) through the boot offset; ``time_usec`` above
1e15 us is UNIX epoch time (MAVLink's rule "infer the base from the magnitude"), moved onto the
boot base by the epoch offset (exact from SYSTEM_TIME); a message without a stamp (VFR_HUD)
gets its host time corrected by the lag of the boot-stamped messages. Only one component of
the vehicle is used (the first that sends a mapped message: each component has its own boot
clock).
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from shepf_ros.core.frames import GRAVITY, quaternion_to_matrix, rpy_to_matrix
from shepf_ros.estimation.params import ALTITUDE_MESSAGES, FIX_ALTITUDES, VELOCITY_SOURCES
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


GPS_VELOCITY_MIN_FIXES = 3  # velocity_source gps: fixes of the climb window, spanning 40 % of it
STAMP_EPS_S = 1e-3  # the climb window's edges: a fix 2 s back of a 2 s window is in it
HOME_ALTITUDE_MIN_M = 10.0  # a home this far from MSL tells a home-relative VFR_HUD.alt from MSL
REFERENCE_MAX_AGE_S = 2.0  # GLOBAL_POSITION_INT this recent is VFR_HUD.alt's reference


class MavlinkMapper:
    """Turns pymavlink messages into time-stamped samples (the module docstring has the rules).

    ``map(msg, host_s)`` returns a list (usually 0 or 1 items) of :class:`FixSample`,
    :class:`VelocitySample`, :class:`AltitudeSample`, :class:`AttitudeImuSample`,
    :class:`PressureSample`. Only messages from ``system_id`` are used (0: the first system
    that sends a vehicle HEARTBEAT or sensor data), and of it one component. ``counts`` counts
    mapped messages by type (and link troubles: ``"bad data"``, ...), ``refused`` the messages
    not mapped by reason (``"other system"``, ``"no fix"``, ``"no attitude"``,
    ``"VFR_HUD alt home-relative"``, ...); ``why`` says the last refusal of a reason in words,
    ``last_error`` the last of all.

    Parameters (as :class:`~shepf_ros.estimation.params.BridgeParams`, :meth:`from_params`):
    ``uere_m`` [m], the user range error that turns HDOP/VDOP into a 1-sigma position error
    when h_acc/v_acc are absent; ``fix_altitude`` ``"msl"`` (GPS_RAW_INT.alt, consistent with
    barometric altitude and an MSL datum) or ``"ellipsoid"``; ``velocity_source`` ``"gps"`` or
    ``"ekf"`` and ``gps_climb_window_s`` [s]; ``altitude_message`` (``ALTITUDE_MESSAGES``);
    ``altitude_var_m2`` the variance given to altitude samples (None = unknown);
    ``attitude_timeout_s`` the largest age of the attitude combined with an accelerometer message.
    """

    def __init__(self, *, system_id: int = 0, uere_m: float = 1.0, fix_altitude: str = "msl",
                 velocity_source: str = "gps", gps_climb_window_s: float = 2.0,
                 altitude_message: str = "auto", altitude_var_m2: float | None = None,
                 attitude_timeout_s: float = 0.5, clock: BootClock | None = None):
        for name, value, allowed in (("fix_altitude", fix_altitude, FIX_ALTITUDES),
                                     ("velocity_source", velocity_source, VELOCITY_SOURCES),
                                     ("altitude_message", altitude_message, ALTITUDE_MESSAGES)):
            if value not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(allowed)}, got {value!r}")
        for name, value in (("uere_m", uere_m), ("gps_climb_window_s", gps_climb_window_s)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if altitude_var_m2 is not None and not (math.isfinite(altitude_var_m2) and altitude_var_m2 > 0):
            raise ValueError(f"altitude_var_m2 must be positive or None, got {altitude_var_m2!r}")
        self.system_id = int(system_id)
        self.component_id: int | None = None
        self.uere_m = float(uere_m)
        self.fix_altitude = fix_altitude
        self.velocity_source = velocity_source
        self.gps_climb_window_s = float(gps_climb_window_s)
        self.altitude_message = altitude_message
        self.altitude_var_m2 = altitude_var_m2
        self.attitude_timeout_s = float(attitude_timeout_s)
        self.clock = clock or BootClock()
        self.counts: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()
        self.why: dict[str, str] = {}  # reason -> the last refusal of that reason in words
        self.last_error = ""
        self._attitude: tuple[float, np.ndarray] | None = None  # (stamp, R (3, 3)) of the last attitude
        self._climb: list[tuple[float, float]] = []  # (stamp, GPS altitude [m]) of the climb window
        self._altitude_seen = False  # a finite ALTITUDE.altitude_amsl has arrived (auto prefers it)
        self._home: tuple[float, float, float] | None = None  # GLOBAL_POSITION_INT (stamp, alt, rel) [s, m]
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
            "SYSTEM_TIME": self._system_time,
        }

    @classmethod
    def from_params(cls, p) -> MavlinkMapper:
        """The mapper of a :class:`~shepf_ros.estimation.params.BridgeParams` (bridge and replay)."""
        var = p.altitude_sigma_m ** 2 if p.altitude_sigma_m > 0 else None
        return cls(system_id=p.system_id, uere_m=p.uere_m, fix_altitude=p.fix_altitude,
                   velocity_source=p.velocity_source, gps_climb_window_s=p.gps_climb_window_s,
                   altitude_message=p.altitude_message, altitude_var_m2=var,
                   clock=BootClock(p.reboot_threshold_s, p.max_skew_s))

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
            self.refused["other system"] += 1
            return []
        component = int(msg.get_srcComponent())
        if self.component_id is None:
            self.component_id = component
        elif component != self.component_id:
            self.refused["other component"] += 1
            return []
        try:
            out = handler(msg, float(host_s))
        except (ValueError, ZeroDivisionError) as exc:
            self._refuse(f"invalid {kind}", f"{kind}: {exc}")
            return []
        if out:
            self.counts[kind] += 1
        return out

    def _refuse(self, reason: str, why: str = "") -> list:
        self.refused[reason] += 1
        if why:
            self.last_error = self.why[reason] = why
        return []

    # --- time ----------------------------------------------------------------------------
    def _stamp_ms(self, msg, host_s: float) -> float:
        return self.clock.to_ros(msg.time_boot_ms * 1e-3, host_s, wraps_at=BOOT_MS_WRAP_S)

    def _stamp_us(self, time_usec: int, host_s: float) -> float:
        if time_usec > EPOCH_USEC_THRESHOLD:
            return self.clock.epoch_to_ros(time_usec * 1e-6, host_s)
        return self.clock.to_ros(time_usec * 1e-6, host_s)

    def _system_time(self, msg, host_s: float) -> list:
        if msg.time_unix_usec > EPOCH_USEC_THRESHOLD:  # 0 until the autopilot knows the date
            self.clock.sync_epoch(msg.time_unix_usec * 1e-6, msg.time_boot_ms * 1e-3, host_s)
            self.counts["time sync"] += 1
        return []

    # --- handlers ------------------------------------------------------------------------
    def _gps_raw_int(self, msg, host_s: float) -> list:
        stamp = self._stamp_us(msg.time_usec, host_s)
        status = _FIX_STATUS.get(int(msg.fix_type), STATUS_FIX)
        if status == STATUS_NO_FIX:
            return self._refuse("no fix")
        out: list = [self._fix(msg, stamp, status)]
        if self.velocity_source == "gps":
            out += self._gps_velocity(msg, stamp)
        return out

    def _gps_velocity(self, msg, stamp: float) -> list:
        """Ground speed and course, and the climb rate of the window's GPS altitudes."""
        window = self.gps_climb_window_s
        self._climb = [c for c in self._climb if stamp - window - STAMP_EPS_S <= c[0] < stamp]
        if int(msg.fix_type) >= 3:  # a 2D fix has no altitude
            self._climb.append((stamp, msg.alt * 1e-3))
        if msg.vel == UINT16_UNKNOWN or msg.cog == UINT16_UNKNOWN:
            return self._refuse("GPS_RAW_INT vel/cog unknown")
        span = self._climb[-1][0] - self._climb[0][0] if self._climb else 0.0
        if len(self._climb) < GPS_VELOCITY_MIN_FIXES or span < 0.4 * window - STAMP_EPS_S:
            return self._refuse("GPS climb rate not ready")
        t, h = np.array(self._climb).T
        tc = t - t.mean()
        climb = float(tc @ (h - h.mean()) / (tc @ tc))  # [m/s], up
        speed, cog = msg.vel * 0.01, math.radians(msg.cog * 0.01)
        return [VelocitySample(stamp, np.array([speed * math.cos(cog), speed * math.sin(cog), -climb]))]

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
        stamp = self._stamp_ms(msg, host_s)
        alt, rel = msg.alt * 1e-3, msg.relative_alt * 1e-3
        self._home = (stamp, alt, rel)
        out: list = []
        if self.velocity_source == "ekf":
            out.append(VelocitySample(stamp, np.array([msg.vx, msg.vy, msg.vz], dtype=float) * 0.01))
        if self._altitude_from("global_position"):
            out += self._altitude_sample(stamp, alt)
        return out

    def _altitude_from(self, kind: str) -> bool:
        """Whether ``kind`` (altitude, global_position, vfr_hud_msl) feeds the altitude samples."""
        if self.altitude_message == "auto":
            return kind == "altitude" or (kind == "global_position" and not self._altitude_seen)
        return kind == self.altitude_message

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
            return self._refuse("no attitude")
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
        if not self._altitude_from("vfr_hud_msl"):
            return []
        stamp = self.clock.host_to_ros(host_s)  # VFR_HUD has no stamp
        hud = float(msg.alt)
        if self._home is not None and abs(stamp - self._home[0]) <= REFERENCE_MAX_AGE_S:
            _, alt, rel = self._home
            if abs(alt - rel) > HOME_ALTITUDE_MIN_M and abs(hud - rel) < abs(hud - alt):
                return self._refuse("VFR_HUD alt home-relative",
                                    f"VFR_HUD.alt {hud:.1f} m is the altitude above home "
                                    f"(GLOBAL_POSITION_INT: {rel:.1f} m above home, {alt:.1f} m MSL), "
                                    f"not MSL: refused (altitude_message auto uses GLOBAL_POSITION_INT.alt)")
        return self._altitude_sample(stamp, hud)

    def _altitude(self, msg, host_s: float) -> list:
        stamp = self._stamp_us(msg.time_usec, host_s)
        amsl = float(msg.altitude_amsl)
        if not math.isfinite(amsl):
            return self._refuse("ALTITUDE without altitude_amsl")
        self._altitude_seen = True
        return self._altitude_sample(stamp, amsl) if self._altitude_from("altitude") else []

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
