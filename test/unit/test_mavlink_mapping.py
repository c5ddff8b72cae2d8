"""shepf_ros.io.mavlink: per-field unit and frame conversions (mapper), time mapping (clock), link
monitor (link), .tlog reading (tlog)."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav2
from scipy.spatial.transform import Rotation

from shepf_ros.estimation.samples import (
    COVARIANCE_TYPE_APPROXIMATED,
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    COVARIANCE_TYPE_UNKNOWN,
    STATUS_FIX,
    AltitudeSample,
    FixSample,
    VelocitySample,
)
from shepf_ros.io.mavlink import clock, link, mapper, tlog

G = 9.80665


def _packed(msg, sysid=1):
    """Pack and re-parse ``msg`` so that the mapper sees a real wire message (MAVLink 2)."""
    sender = mav2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    buf = msg.pack(sender)
    parser = mav2.MAVLink(None)
    (out,) = parser.parse_buffer(buf)
    return out


def _gps(t_us=5_000_000, fix_type=3, lat=123456789, lon=-987654321, alt=7200123, eph=150, epv=250,
         vel=65535, cog=65535, alt_ellipsoid=0, h_acc=0, v_acc=0, sysid=1):
    return _packed(mav2.MAVLink_gps_raw_int_message(
        t_us, fix_type, lat, lon, alt, eph, epv, vel, cog, 10, alt_ellipsoid, h_acc, v_acc, 0, 0, 0), sysid)


def _scaled_imu(t_ms, xacc_mg, yacc_mg, zacc_mg, xgyro_mrad=0):
    msg = mav2.MAVLink_scaled_imu_message(t_ms, xacc_mg, yacc_mg, zacc_mg, xgyro_mrad, 0, 0, 0, 0, 0, 0)
    return _packed(msg)


def _attitude(t_ms, roll, pitch, yaw):
    return _packed(mav2.MAVLink_attitude_message(t_ms, roll, pitch, yaw, 0.01, -0.02, 0.03))


def test_gps_raw_int_units_and_dop_covariance():
    m = mapper.MavlinkMapper(uere_m=2.0)
    (fix,) = m.map(_gps(), host_s=100.0)
    assert isinstance(fix, FixSample)
    assert fix.lat_deg == pytest.approx(12.3456789, abs=1e-12)
    assert fix.lon_deg == pytest.approx(-98.7654321, abs=1e-12)
    assert fix.alt_m == pytest.approx(7200.123, abs=1e-9)
    assert fix.status == STATUS_FIX
    # HDOP 1.5, VDOP 2.5, UERE 2 m: sigma 3 m horizontal, 5 m vertical.
    np.testing.assert_allclose(fix.covariance_enu, np.diag([9.0, 9.0, 25.0]))
    assert fix.covariance_type == COVARIANCE_TYPE_APPROXIMATED
    assert fix.stamp == pytest.approx(100.0)


def test_gps_raw_int_accuracy_extension_and_ellipsoid_altitude():
    m = mapper.MavlinkMapper(fix_altitude="ellipsoid")
    (fix,) = m.map(_gps(h_acc=1500, v_acc=2500, alt_ellipsoid=7230000), host_s=0.0)
    np.testing.assert_allclose(fix.covariance_enu, np.diag([1.5**2, 1.5**2, 2.5**2]))
    assert fix.covariance_type == COVARIANCE_TYPE_DIAGONAL_KNOWN
    assert fix.alt_m == pytest.approx(7230.0)


@pytest.mark.parametrize("fix_type, status", [(0, None), (1, None), (2, 0), (3, 0), (4, 1), (5, 2), (6, 2)])
def test_fix_type_to_navsat_status(fix_type, status):
    m = mapper.MavlinkMapper()
    out = m.map(_gps(fix_type=fix_type), host_s=0.0)
    if status is None:
        assert out == [] and m.refused["no fix"] == 1
    else:
        assert out[0].status == status
        if fix_type == 2:  # 2D fix: the altitude row gets a huge variance
            assert out[0].covariance_enu[2, 2] == mapper.TWO_D_FIX_VERTICAL_VAR_M2


def test_unknown_dop_gives_unknown_covariance():
    (fix,) = mapper.MavlinkMapper().map(_gps(eph=65535, epv=65535), host_s=0.0)
    assert fix.covariance_enu is None and fix.covariance_type == COVARIANCE_TYPE_UNKNOWN


def test_velocity_sources():
    """ekf: GLOBAL_POSITION_INT vx/vy/vz; gps (the default): GPS_RAW_INT vel / cog and the slope of
    the GPS altitudes, once the window holds 3 fixes (GLOBAL_POSITION_INT gives no velocity)."""
    gpi = _packed(mav2.MAVLink_global_position_int_message(1000, 0, 0, 0, 0, -1500, 5025, 310, 0))
    (v,) = [s for s in mapper.MavlinkMapper(velocity_source="ekf").map(gpi, host_s=0.0)
            if isinstance(s, VelocitySample)]
    np.testing.assert_allclose(v.v_ned, [-15.0, 50.25, 3.1])
    m = mapper.MavlinkMapper()
    assert m.velocity_source == "gps"
    assert not any(isinstance(s, VelocitySample) for s in m.map(gpi, host_s=0.0))
    # 20 m/s on course 135 deg (south-east), climbing 2.5 m/s: fixes at 0, 0.5, 1.0 s.
    outs = [m.map(_gps(t_us=5_000_000 + k * 500_000, vel=2000, cog=13500, alt=7200000 + k * 1250),
                  host_s=0.5 * k) for k in range(3)]
    assert [len(o) for o in outs] == [1, 1, 2] and m.refused["GPS climb rate not ready"] == 2
    vel = outs[2][1]
    assert vel.stamp == outs[2][0].stamp  # at the fix
    np.testing.assert_allclose(vel.v_ned, [-20 / math.sqrt(2), 20 / math.sqrt(2), -2.5], atol=1e-9)
    # unknown course: no velocity; a 2D fix has no altitude for the climb window
    assert len(m.map(_gps(t_us=6_600_000, vel=2000, cog=65535), host_s=1.6)) == 1
    assert m.refused["GPS_RAW_INT vel/cog unknown"] == 1


def test_imu_from_attitude_and_accelerometers():
    """Level, heading east (yaw 90 deg): 100 mG forward is 0.98 m/s^2 east; 1 g up is gravity."""
    m = mapper.MavlinkMapper()
    assert m.map(_scaled_imu(1000, 100, 0, -1000), 0.0) == []
    assert m.refused["no attitude"] == 1
    m.map(_attitude(1000, 0.0, 0.0, math.pi / 2), host_s=0.0)
    (s,) = m.map(_scaled_imu(1010, 100, 0, -1000, 5), 0.0)
    np.testing.assert_allclose(s.f_frd, [0.1 * G, 0.0, -G])
    np.testing.assert_allclose(s.omega_frd, [0.005, 0.0, 0.0])
    np.testing.assert_allclose(s.to_imu_sample().a_ned, [0.0, 0.1 * G, 0.0], atol=1e-6)  # float32 yaw
    # HIGHRES_IMU in m/s^2, rolled 90 deg right: gravity then reads along body +y.
    m.map(_attitude(2000, math.pi / 2, 0.0, 0.0), host_s=1.0)
    hr = mav2.MAVLink_highres_imu_message(2_000_000, 0.0, -G, 0.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    (s2,) = m.map(_packed(hr), host_s=1.0)
    np.testing.assert_allclose(s2.to_imu_sample().a_ned, [0.0, 0.0, 0.0], atol=1e-5)  # float32 fields
    # Attitude older than the timeout is not combined.
    stale = mav2.MAVLink_highres_imu_message(3_000_000, 0.0, -G, 0.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert m.map(_packed(stale), host_s=2.0) == []


def test_quaternion_attitude_message_drives_imu():
    q = Rotation.from_euler("ZYX", [0.7, 0.1, -0.1]).as_quat()  # x, y, z, w
    m = mapper.MavlinkMapper()
    m.map(_packed(mav2.MAVLink_attitude_quaternion_message(500, q[3], q[0], q[1], q[2], 0, 0, 0,
                                                           [0, 0, 0, 0])), host_s=0.0)
    (s,) = m.map(_scaled_imu(500, 0, 0, -1000), 0.0)
    np.testing.assert_allclose(s.r_ned_frd, Rotation.from_quat(q).as_matrix(), atol=1e-6)


def _gpi(t_ms, alt_mm, rel_mm):
    return _packed(mav2.MAVLink_global_position_int_message(t_ms, 0, 0, alt_mm, rel_mm, 0, 0, 0, 0))


def _alt_msg(t_us, amsl):
    return _packed(mav2.MAVLink_altitude_message(t_us, 0, amsl, 0, 0, 0, 0))


def _hud(alt):
    return _packed(mav2.MAVLink_vfr_hud_message(70.0, 68.0, 107, 40, alt, -5.0))


def _altitudes(m, messages):
    return [(s.stamp, s.alt_m) for msg, host in messages for s in m.map(msg, host)
            if isinstance(s, AltitudeSample)]


def test_altitude_message_auto_prefers_altitude_then_global_position_never_vfr_hud():
    """auto (the default): GLOBAL_POSITION_INT.alt (MSL, not relative_alt) until a finite
    ALTITUDE.altitude_amsl arrives, then ALTITUDE only; VFR_HUD never."""
    m = mapper.MavlinkMapper(altitude_var_m2=4.0)
    assert m.altitude_message == "auto"
    got = _altitudes(m, [(_gpi(1000, 6_500_250, 1_200_000), 100.0), (_hud(1200.0), 100.05),
                         (_alt_msg(1_100_000, float("nan")), 100.1),
                         (_gpi(1200, 6_500_500, 1_200_250), 100.2), (_alt_msg(1_300_000, 6499.5), 100.3),
                         (_gpi(1400, 6_501_000, 1_200_750), 100.4)])
    assert got == [(100.0, 6500.25), (pytest.approx(100.2), 6500.5), (pytest.approx(100.3), 6499.5)]
    assert m.refused["ALTITUDE without altitude_amsl"] == 1
    (a,) = m.map(_alt_msg(1_500_000, 6499.0), 100.5)
    assert a.var_m2 == 4.0


@pytest.mark.parametrize("choice, expected", [("altitude", [6499.5]), ("global_position", [6500.25]),
                                              ("vfr_hud_msl", [6543.25]), ("none", [])])
def test_altitude_message_choices(choice, expected):
    m = mapper.MavlinkMapper(altitude_message=choice)
    got = _altitudes(m, [(_gpi(1000, 6_500_250, 0), 50.0), (_alt_msg(1_000_000, 6499.5), 50.0),
                         (_hud(6543.25), 50.0)])
    assert [alt for _, alt in got] == expected
    with pytest.raises(ValueError, match="altitude_message"):
        mapper.MavlinkMapper(altitude_message="vfr_hud")


def test_vfr_hud_home_relative_altitude_is_refused_and_its_stamp_is_on_the_boot_base():
    """vfr_hud_msl: a VFR_HUD.alt matching GLOBAL_POSITION_INT.relative_alt (older ArduCopter) is
    never mapped as MSL; an MSL one is stamped with its host time minus the link's lag."""
    m = mapper.MavlinkMapper(altitude_message="vfr_hud_msl")
    m.map(_gpi(10_000, 480_000, 25_000), host_s=1000.0)  # home at 455 m MSL, 25 m above it
    m.map(_gpi(10_200, 480_500, 25_500), host_s=1000.5)  # 0.3 s late: lag 0.15 s (median of 0, 0.3)
    assert m.map(_hud(25.4), host_s=1000.6) == []
    assert m.refused["VFR_HUD alt home-relative"] == 1 and "above home" in m.why["VFR_HUD alt home-relative"]
    (a,) = m.map(_hud(480.6), host_s=1000.6)
    assert a.alt_m == pytest.approx(480.6) and a.stamp == pytest.approx(1000.6 - 0.15)
    # home at sea level: relative and MSL agree, nothing to refuse
    m2 = mapper.MavlinkMapper(altitude_message="vfr_hud_msl")
    m2.map(_gpi(10_000, 30_000, 28_000), host_s=5.0)
    assert len(m2.map(_hud(28.0), host_s=5.0)) == 1


def test_pressure_is_always_mapped():
    m = mapper.MavlinkMapper(altitude_message="none")
    (p,) = m.map(_packed(mav2.MAVLink_scaled_pressure_message(1000, 1013.25, 0.0, 1500, 0)), host_s=1.0)
    assert p.pressure_pa == pytest.approx(101325.0, abs=0.01)


def test_system_lock_ignores_ground_stations_and_other_vehicles():
    m = mapper.MavlinkMapper()
    gcs = _packed(mav2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), sysid=255)
    m.map(gcs, host_s=0.0)
    assert m.system_id == 0
    m.map(_packed(mav2.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3), sysid=7), host_s=0.0)
    assert m.system_id == 7
    assert m.map(_gps(sysid=8), host_s=0.0) == [] and m.refused["other system"] == 1
    assert len(m.map(_gps(sysid=7), host_s=0.0)) == 1


def test_invalid_values_are_counted_not_raised():
    m = mapper.MavlinkMapper()
    assert m.map(_gps(lat=950000000), host_s=0.0) == []
    assert m.refused["invalid GPS_RAW_INT"] == 1
    bad_p = _packed(mav2.MAVLink_scaled_pressure_message(1000, -5.0, 0.0, 1500, 0))
    assert m.map(bad_p, host_s=0.0) == [] and m.refused["invalid SCALED_PRESSURE"] == 1
    with pytest.raises(ValueError, match="velocity_source"):
        mapper.MavlinkMapper(velocity_source="radar")


def test_boot_clock_offset_reboot_wrap_and_skew():
    c = clock.BootClock(reboot_threshold_s=1.0, max_skew_s=5.0)
    assert c.to_ros(10.0, 1000.0) == 1000.0
    assert c.to_ros(10.5, 1000.9) == pytest.approx(1000.5)  # autopilot clock spaces samples
    assert c.to_ros(10.2, 1000.95) == pytest.approx(1000.2)  # small backward step: out of order
    assert c.resyncs == 0
    assert c.to_ros(0.3, 1010.0) == pytest.approx(1010.0)  # reboot: boot time went back 10 s
    assert c.resyncs == 1
    assert c.to_ros(0.4, 1010.1) == pytest.approx(1010.1)
    assert c.to_ros(20.0, 1010.2) == pytest.approx(1010.2)  # 19.5 s jump forward: skew resync
    assert c.resyncs == 2
    w = clock.BootClock()
    near = clock.BOOT_MS_WRAP_S - 0.5
    t0 = w.to_ros(near, 5000.0)
    t1 = w.to_ros(0.25, 5000.75, wraps_at=clock.BOOT_MS_WRAP_S)  # uint32 ms wrapped
    assert t1 - t0 == pytest.approx(0.75, abs=1e-6) and w.wraps == 1 and w.resyncs == 0
    with pytest.raises(ValueError, match="non-finite"):
        w.to_ros(float("nan"), 1.0)


def test_boot_clock_puts_host_and_epoch_times_on_the_boot_base():
    """Unstamped: host time minus the median lag of the last boot-stamped messages (the host's
    skew as they measured it); the lags and the epoch offset start again at a re-sync."""
    c = clock.BootClock(max_skew_s=5.0, lag_window=3)
    assert c.host_to_ros(50.0) == 50.0  # nothing stamped yet: host time
    c.to_ros(10.0, 100.0)  # offset 90 s
    for boot, host in ((10.1, 100.4), (10.2, 100.8), (10.3, 101.2)):  # host runs ahead: lags .3 .6 .9
        c.to_ros(boot, host)
    assert c.lag == pytest.approx(0.6)
    assert c.host_to_ros(101.3) == pytest.approx(100.7)
    assert c.epoch_to_ros(1.7e9, 101.3) == pytest.approx(100.7)
    assert c.epoch_to_ros(1.7e9 + 0.5, 103.0) == pytest.approx(101.2)  # the epoch clock spaces them
    assert c.resyncs == 0
    assert c.epoch_to_ros(1.7e9 + 1.0, 999.0) == pytest.approx(998.4)  # 900 s off: re-anchored
    assert c.resyncs == 1
    c.to_ros(0.5, 1002.0)  # reboot: new offset, old lags and epoch offset gone
    assert c.resyncs == 2 and c.lag == 0.0 and c.epoch_offset is None


def test_epoch_time_usec_is_put_on_the_boot_time_base():
    """A UNIX epoch time_usec keeps its spacing and is moved onto the boot base: exactly by
    SYSTEM_TIME, else anchored at the first epoch-stamped message's host time."""
    epoch = 1_700_000_000.0
    m = mapper.MavlinkMapper()
    (f0,) = m.map(_gps(t_us=int((epoch + 0.123456) * 1e6)), host_s=5.0)
    (f1,) = m.map(_gps(t_us=int((epoch + 1.123456) * 1e6)), host_s=6.3)
    assert (f0.stamp, f1.stamp) == (pytest.approx(5.0), pytest.approx(6.0, abs=1e-6))
    m = mapper.MavlinkMapper(velocity_source="ekf")
    m.map(_gpi(10_000, 0, 0), host_s=1000.0)  # boot 10 s = ros 1000 s
    m.map(_packed(mav2.MAVLink_system_time_message(int((epoch + 0.5) * 1e6), 10_500)), host_s=1000.52)
    assert m.counts["time sync"] == 1
    (fix,) = m.map(_gps(t_us=int((epoch + 1.0) * 1e6)), host_s=1001.4)  # epoch + 1 s = boot 11 s
    assert fix.stamp == pytest.approx(1001.0, abs=1e-6)


def test_link_monitor_loss_and_recovery():
    lm = link.LinkMonitor(timeout_s=2.0)
    assert lm.state(0.0) == "waiting"
    lm.heartbeat(0.0)
    assert lm.state(1.9) == "ok"
    assert lm.state(2.5) == "lost" and lm.losses == 1
    assert lm.state(3.0) == "lost" and lm.losses == 1
    lm.heartbeat(4.0)
    assert lm.state(4.1) == "ok" and lm.recoveries == 1


def _tlog(path, records):
    sender = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    with open(path, "wb") as f:
        for t, msg in records:
            f.write(struct.pack(">Q", int(t * 1e6)))
            f.write(msg if isinstance(msg, bytes) else msg.pack(sender))


def test_read_tlog_maps_with_log_time_and_skips_garbage(tmp_path):
    t0 = 1_700_000_000.0
    sender = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    gps = [mav2.MAVLink_gps_raw_int_message(int((50 + k) * 1e6), 3, 0, 0, 1000, 100, 100, 65535, 65535,
                                            8, 0, 0, 0, 0, 0, 0).pack(sender) for k in range(4)]
    corrupt = bytearray(gps[1])
    corrupt[12] ^= 0xFF  # a flipped payload byte: the CRC fails
    path = tmp_path / "flight.tlog"
    _tlog(path, [(t0 + 0.01, gps[0]), (t0 + 1.01, bytes(corrupt)), (t0 + 2.01, gps[2]),
                 (t0 + 3.03, gps[3])])
    m = mapper.MavlinkMapper()
    out = [s for _, samples in tlog.read_tlog(path, m) for s in samples]
    stamps = [s.stamp for s in out]
    # The offset comes from the first message; the autopilot's 1 s spacing is kept (not the
    # log's 1.02 s): the last stamp is t0 + 3.01.
    np.testing.assert_allclose(stamps, [t0 + 0.01, t0 + 2.01, t0 + 3.01], atol=1e-6)
    assert m.counts["bad data"] >= 1
    assert out[0].covariance_enu[0, 0] == pytest.approx(1.0)  # HDOP 1.0 x UERE 1 m


def test_read_tlog_errors(tmp_path):
    with pytest.raises(tlog.TlogError, match="no such file"):
        list(tlog.read_tlog(tmp_path / "none.tlog"))
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"this is not telemetry" * 50)
    with pytest.raises(tlog.TlogError, match="holds no MAVLink messages"):
        list(tlog.read_tlog(junk))
