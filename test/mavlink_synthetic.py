"""A synthetic ArduCopter telemetry log for the MAVLink tests (test/unit and test/ros import it:
test/ is on sys.path through its conftest.py).

The copter climbs from its home (HOME_MSL_M above MSL) at CLIMB_MPS for CLIMB_S, then flies
level, heading north at SPEED_MPS throughout. Streams (MAVLink 2, system 1 component 1, stamps
since boot = BOOT0_S + t): 10 Hz GLOBAL_POSITION_INT (alt MSL, relative_alt above home; its
velocity is an EKF's with a deliberate error EKF_ERROR_NED), ATTITUDE (level, north) and
SCALED_IMU (1 g up, body rates GYRO_FRD_MRAD_S); 5 Hz GPS_RAW_INT (alt MSL, vel / cog exact),
SCALED_PRESSURE and, 13 ms later, VFR_HUD (no stamp; alt above home like older ArduCopter
versions, or MSL); 1 Hz HEARTBEAT. The log (host) time of a message is T0 + t + skew(t) + a 0-2 ms
delay per 10 Hz burst, skew going 0 -> +2.5 s -> -2.5 s (the host clock against the
autopilot's, as in the issue's logs); records in host-time order.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mav2

T0 = 1_700_000_000.0  # log time of t = 0 [s, UNIX]
BOOT0_S = 300.0  # autopilot uptime at t = 0 [s]
HOME_MSL_M = 455.0
CLIMB_MPS, CLIMB_S, SPEED_MPS = 1.0, 60.0, 5.0
LAT0, LON0 = 47.4, 8.5
EKF_ERROR_NED = (0.3, 0.2, -0.1)  # [m/s] the EKF velocity's error: tells it from the GPS's
HUD_DELAY_S = 0.013
GYRO_FRD_MRAD_S = (20, -10, 5)  # SCALED_IMU body rates [mrad/s]: the Imu carries rates


def skew(t: float, peak_s: float = 2.5, ramp_s: float = 100.0) -> float:
    """Host clock minus autopilot clock [s]: 0 -> +peak (ramp_s) -> -peak (2 ramp_s) -> ..."""
    phase = (t / ramp_s + 1.0) % 4.0  # triangle wave of period 4 ramps, 0 at t = 0, rising
    return peak_s * (phase - 1.0 if phase < 2.0 else 3.0 - phase)


def relative_altitude(t: float) -> float:
    return CLIMB_MPS * min(max(t, 0.0), CLIMB_S)


@dataclass
class Log:
    path: Path
    records: list = field(default_factory=list)  # (host_s, boot_s or None, message name, pymavlink message)

    def boot_of(self, kind: str) -> list[float]:
        """Autopilot times [s since boot] at which the messages of ``kind`` were sent."""
        return [b for _, b, k, _ in self.records if k == kind]


def write_copter_tlog(path: Path, duration_s: float = 300.0, hud_relative: bool = True,
                      skew_peak_s: float = 2.5, seed: int = 0) -> Log:
    """Write the log described in the module docstring; returns its records (host time order).
    VFR_HUD's boot time (the instant it was sent) is kept in the records, though not sent."""
    rng = np.random.default_rng(seed)
    sender = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    out: list = []
    for k in range(int(round(duration_s * 10)) + 1):
        t = 0.1 * k
        boot_ms = int(round((BOOT0_S + t) * 1e3))
        rel = relative_altitude(t)
        msl = HOME_MSL_M + rel
        climb = CLIMB_MPS if t < CLIMB_S else 0.0
        north = SPEED_MPS * t
        lat, lon = LAT0 + north / 111_320.0, LON0
        v = np.array([SPEED_MPS, 0.0, -climb]) + EKF_ERROR_NED
        msgs = [(t, mav2.MAVLink_global_position_int_message(
                    boot_ms, round(lat * 1e7), round(lon * 1e7), round(msl * 1e3), round(rel * 1e3),
                    *(int(round(x * 100)) for x in v), 0)),
                (t, mav2.MAVLink_attitude_message(boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
                (t, mav2.MAVLink_scaled_imu_message(boot_ms, 0, 0, -1000, *GYRO_FRD_MRAD_S, 0, 0, 0, 0))]
        if k % 2 == 0:
            msgs.append((t, mav2.MAVLink_gps_raw_int_message(
                int(round((BOOT0_S + t) * 1e6)), 3, round(lat * 1e7), round(lon * 1e7), round(msl * 1e3),
                90, 140, round(SPEED_MPS * 100), 0, 14, round((msl + 47.0) * 1e3), 900, 1400, 200, 0, 0)))
            press = 1013.25 * (1.0 - 2.25577e-5 * msl) ** 5.25588
            msgs.append((t, mav2.MAVLink_scaled_pressure_message(boot_ms, press, 0.0, 2000, 0)))
            msgs.append((t + HUD_DELAY_S, mav2.MAVLink_vfr_hud_message(
                SPEED_MPS, SPEED_MPS, 0, 40, rel if hud_relative else msl, climb)))
        if k % 10 == 0:
            msgs.append((t, mav2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)))  # quadrotor, ArduPilot
        delay = rng.uniform(0.0, 0.002)  # the link's, per burst; a burst arrives in order
        for i, (t_sent, msg) in enumerate(msgs):
            host = T0 + t_sent + skew(t_sent, skew_peak_s) + delay + 1e-5 * i
            out.append((host, BOOT0_S + t_sent, msg.get_type(), msg))
    out.sort(key=lambda r: r[0])
    with open(path, "wb") as f:
        for host, _, _, msg in out:
            f.write(struct.pack(">Q", int(round(host * 1e6))))
            f.write(msg.pack(sender))
    return Log(path, out)


def wire(msg, sysid: int = 1, compid: int = 1):
    """``msg`` packed and parsed as a MAVLink 2 packet (what a receiver gets)."""
    (parsed,) = mav2.MAVLink(None).parse_buffer(msg.pack(mav2.MAVLink(None, srcSystem=sysid,
                                                                      srcComponent=compid)))
    return parsed

