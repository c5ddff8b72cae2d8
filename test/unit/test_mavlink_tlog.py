"""A .tlog as an ArduCopter writes it (VFR_HUD.alt relative to home, the host clock skewed by
+-2.5 s against the autopilot's) through the replay's TlogSource: one time base, MSL altitude,
the chosen velocity; the bridge's settings from a parameter file."""
from __future__ import annotations

import numpy as np
import pytest
from mavlink_synthetic import (
    BOOT0_S,
    CLIMB_S,
    EKF_ERROR_NED,
    HOME_MSL_M,
    SPEED_MPS,
    relative_altitude,
    write_copter_tlog,
)

from shepf_ros.estimation.params import BridgeParams, EstimatorParams
from shepf_ros.estimation.samples import AltitudeSample, FixSample, ImuSample, VelocitySample
from shepf_ros.io.bag import stamp_to_ns
from shepf_ros.io.replay.sources import TlogSource

TOLERANCE_S = 0.005  # "within a few ms of its boot-time stamp"


@pytest.fixture(scope="module")
def copter(tmp_path_factory):
    return write_copter_tlog(tmp_path_factory.mktemp("tlog") / "copter.tlog")


@pytest.fixture(scope="module")
def plane(tmp_path_factory):
    """The same flight with VFR_HUD.alt MSL (ArduPlane, newer ArduCopter)."""
    return write_copter_tlog(tmp_path_factory.mktemp("tlog") / "plane.tlog", hud_relative=False)


def _events(log, **bridge):
    source = TlogSource(log.path, EstimatorParams(), BridgeParams(**bridge))
    events = [ev for ev in source.events() if ev.sample is not None]
    return source, events


def _offsets(events, boot_by_role):
    """stamp - boot time [s] of every sample, in order, per role (the boot time it was sent at)."""
    out = {}
    for role, boots in boot_by_role.items():
        stamps = [ev.sample.stamp for ev in events if ev.role == role]
        assert len(stamps) == len(boots), role
        out[role] = np.array(stamps) - np.array(boots)
    return out


def test_skewed_copter_log_maps_to_one_time_base_and_msl(copter):
    """Defaults: every sample (fix, velocity, imu, altitude, and the pressure when used) lies
    on one time base, within a few ms of its boot time plus one offset, although the log's host
    stamps wander by +-2.5 s; the altitude is GLOBAL_POSITION_INT's MSL, never VFR_HUD's
    home-relative altitude."""
    source, events = _events(copter)
    boots = {"fix": copter.boot_of("GPS_RAW_INT"), "imu": copter.boot_of("SCALED_IMU"),
             "altitude": copter.boot_of("GLOBAL_POSITION_INT")}
    gps = boots["fix"]
    boots["velocity"] = [b for b in gps if b - gps[0] >= 0.4 * 2.0 - 1e-9]  # climb window filled
    offsets = np.concatenate(list(_offsets(events, boots).values()))
    assert offsets.max() - offsets.min() < TOLERANCE_S
    host = np.array([r[0] for r in copter.records]) - np.array([r[1] for r in copter.records])
    assert host.max() - host.min() > 4.9  # the log's own stamps: +-2.5 s apart

    alts = [ev.sample for ev in events if ev.role == "altitude"]
    want = HOME_MSL_M + np.array([relative_altitude(b - BOOT0_S) for b in boots["altitude"]])
    np.testing.assert_allclose([a.alt_m for a in alts], want, atol=1e-3)
    assert min(a.alt_m for a in alts) >= HOME_MSL_M - 1e-3  # nothing home-relative
    assert source.rejected == {"mavlink_GPS_climb_rate_not_ready": len(gps) - len(boots["velocity"])}


def test_home_relative_vfr_hud_is_refused_even_when_asked_for(copter):
    """altitude_message vfr_hud_msl on a log whose VFR_HUD.alt is relative to home: every VFR_HUD
    refused and said so; no altitude sample at all rather than a wrong one."""
    source, events = _events(copter, altitude_message="vfr_hud_msl")
    huds = len(copter.boot_of("VFR_HUD"))
    assert not [ev for ev in events if ev.role == "altitude"]
    assert source.rejected["mavlink_VFR_HUD_alt_home-relative"] == huds
    assert any("above home" in note and "not MSL" in note for note in source.notes)


def test_unstamped_vfr_hud_is_put_on_the_boot_time_base(plane):
    """An MSL VFR_HUD (no stamp) gets its host time corrected by the lag of the stamped messages:
    within a few ms of the instant it was sent, on the fixes' base, through the whole skew."""
    _, events = _events(plane, altitude_message="vfr_hud_msl")
    got = _offsets(events, {"fix": plane.boot_of("GPS_RAW_INT"), "altitude": plane.boot_of("VFR_HUD")})
    base = got["fix"][0]
    assert np.ptp(got["fix"]) < 1e-5
    np.testing.assert_allclose(got["altitude"], base, rtol=0.0, atol=TOLERANCE_S)  # stamps ~1.7e9 s
    alts = [ev.sample.alt_m for ev in events if ev.role == "altitude"]
    assert min(alts) == pytest.approx(HOME_MSL_M, abs=1e-3)


@pytest.mark.parametrize("source_name", ["gps", "ekf"])
def test_velocity_source_picks_the_message(copter, source_name):
    """gps: GPS_RAW_INT's speed and course at the fixes, the GPS altitudes' slope down; ekf:
    GLOBAL_POSITION_INT's vx, vy, vz (with the EKF's error) at its stamps."""
    _, events = _events(copter, velocity_source=source_name)
    vel = [ev.sample for ev in events if ev.role == "velocity"]
    fixes = {ev.sample.stamp for ev in events if ev.role == "fix"}
    climbing = [v for v in vel if v.stamp - vel[0].stamp < CLIMB_S - 5.0]
    level = [v for v in vel if v.stamp - vel[0].stamp > CLIMB_S + 5.0]
    if source_name == "gps":
        assert len(vel) == len(fixes) - 4 and {v.stamp for v in vel} <= fixes  # 5 fixes: 0.8 s
        np.testing.assert_allclose([v.v_ned for v in climbing], [[SPEED_MPS, 0.0, -1.0]] * len(climbing),
                                   atol=2e-3)
        np.testing.assert_allclose([v.v_ned for v in level], [[SPEED_MPS, 0.0, 0.0]] * len(level), atol=2e-3)
    else:
        assert len(vel) == len(copter.boot_of("GLOBAL_POSITION_INT"))
        want = np.array([SPEED_MPS, 0.0, -1.0]) + EKF_ERROR_NED
        np.testing.assert_allclose([v.v_ned for v in climbing], [want] * len(climbing), atol=1e-9)


def test_replay_samples_are_the_estimator_nodes_conversions_of_the_bridge_messages(copter):
    """Each event's sample is what the estimator node makes of the message the bridge publishes
    (the copy written to the output bag): same stamp to the nanosecond, same values."""
    _, events = _events(copter)
    kinds = {"fix": FixSample, "velocity": VelocitySample, "imu": ImuSample, "altitude": AltitudeSample}
    for ev in events[:2000]:
        assert isinstance(ev.sample, kinds[ev.role])
        topic, msgtype, msg = ev.copy
        assert topic == "/" + ev.role and ev.log_ns == stamp_to_ns(msg.header.stamp)
        assert abs(ev.sample.stamp * 1e9 - ev.log_ns) < 1e3  # float64 at 1.7e9 s: 0.24 us
    imu = next(ev for ev in events if ev.role == "imu")
    m = imu.copy[2]
    # specific force and body rates in FLU (the bridge's Imu), not the kinematic acceleration
    f, w = m.linear_acceleration, m.angular_velocity
    assert (f.x, f.y, f.z) == (0.0, 0.0, pytest.approx(9.80665))
    assert (w.x, w.y, w.z) == pytest.approx((0.02, 0.01, -0.005))  # FRD (20, -10, 5) mrad/s
    np.testing.assert_allclose(imu.sample.a_ned, [0.0, 0.0, 0.0], atol=1e-6)


def test_bridge_settings_from_the_parameter_file(tmp_path, copter):
    f = tmp_path / "params.yaml"
    f.write_text("/**:\n  ros__parameters:\n    method: sr_ukf\n    uere_m: 3.0\n"
                 "mavlink_bridge:\n  ros__parameters:\n    velocity_source: ekf\n    use_sim_time: true\n")
    p = BridgeParams.from_yaml(f)
    assert (p.velocity_source, p.uere_m, p.altitude_message) == ("ekf", 3.0, "auto")
    assert BridgeParams.from_yaml(EstimatorParams.default_yaml_path()) == BridgeParams()
    f.write_text("mavlink_bridge:\n  ros__parameters:\n    velocity_sourse: ekf\n")
    with pytest.raises(ValueError, match="unknown parameter 'velocity_sourse'"):
        BridgeParams.from_yaml(f)
    f.write_text("mavlink_bridge:\n  ros__parameters:\n    altitude_message: vfr_hud\n")
    with pytest.raises(ValueError, match="altitude_message"):
        BridgeParams.from_yaml(f)
