"""shepf-sim: the recorded rosbag2 / .tlog hold the simulated flight, in ROS conventions."""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from shepf_ros.estimation.samples import AltitudeSample, FixSample, VelocitySample
from shepf_ros.io.bag import BagReader, stamp_to_ns
from shepf_ros.io.mavlink.mapper import AttitudeImuSample, MavlinkMapper
from shepf_ros.io.mavlink.tlog import read_tlog
from shepf_ros.sim import record
from shepf_ros.sim.simulator import SimConfig, simulate_flight

START = 1_600_000_000.0
G = 9.80665


@pytest.fixture(scope="module")
def flight():
    return simulate_flight(SimConfig().scaled(0.2), seed=3)


@pytest.fixture(scope="module")
def bag_dir(tmp_path_factory, flight):
    out = tmp_path_factory.mktemp("rec") / "bag"
    record.write_rosbag(flight, out, storage="mcap", start_time=START, truth_rate_hz=5.0)
    return out


def _messages(bag_dir, topic):
    with BagReader(bag_dir) as r:
        return list(r.messages([topic]))


def test_topics_types_counts_and_stamps(bag_dir, flight):
    with BagReader(bag_dir) as r:
        types = {t: i.msgtype for t, i in r.topics.items()}
        counts = {t: i.count for t, i in r.topics.items()}
        all_msgs = list(r.messages())
    assert types == {"/fix": "sensor_msgs/msg/NavSatFix", "/altitude": "geometry_msgs/msg/PointStamped",
                     "/velocity": "geometry_msgs/msg/TwistStamped", "/imu": "sensor_msgs/msg/Imu",
                     "/truth/pose": "geometry_msgs/msg/PoseStamped", "/truth/mode": "std_msgs/msg/String"}
    assert counts["/fix"] == len(flight.fixes) and counts["/imu"] == len(flight.imu)
    assert counts["/altitude"] == len(flight.altitudes) and counts["/velocity"] == len(flight.velocities)
    assert counts["/truth/pose"] == counts["/truth/mode"] == len(flight.t[::2])  # 5 Hz of a 10 Hz truth
    log = [m.log_time_ns for m in all_msgs]
    assert log == sorted(log)
    for m in all_msgs:
        if hasattr(m.msg, "header"):
            assert stamp_to_ns(m.msg.header.stamp) == m.log_time_ns


def test_fix_altitude_velocity_follow_ros_conventions(bag_dir, flight):
    fixes = _messages(bag_dir, "/fix")
    for m, s in zip(fixes, flight.fixes, strict=True):
        assert (m.msg.latitude, m.msg.longitude, m.msg.altitude) == (s.lat_deg, s.lon_deg, s.alt_m)
        assert m.msg.status.status == 0 and m.msg.position_covariance_type == 2  # DIAGONAL_KNOWN
        np.testing.assert_array_equal(m.msg.position_covariance.reshape(3, 3), s.covariance_enu)
        assert stamp_to_ns(m.msg.header.stamp) * 1e-9 == pytest.approx(START + s.stamp, abs=1e-6)
    alts = _messages(bag_dir, "/altitude")
    assert [m.msg.point.z for m in alts] == [s.alt_m for s in flight.altitudes]
    vels = _messages(bag_dir, "/velocity")
    for m, s in zip(vels, flight.velocities, strict=True):  # REP 103: x east, y north, z up
        lin = m.msg.twist.linear
        assert (lin.x, lin.y, lin.z) == (s.v_ned[1], s.v_ned[0], -s.v_ned[2])


def test_imu_is_attitude_plus_specific_force(bag_dir, flight):
    imus = _messages(bag_dir, "/imu")
    for m, s in list(zip(imus, flight.imu, strict=True))[::25]:
        q = m.msg.orientation
        k = int(np.argmin(np.abs(flight.t - s.stamp)))
        yaw = flight.attitude_rpy[k, 2]
        # ENU yaw of the FLU body is 90 deg - NED yaw (heading from north, clockwise).
        yaw_enu = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2))
        assert math.remainder(yaw_enu - (math.pi / 2 - yaw), 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        # Specific force in FLU: rotated into ENU and with gravity removed it is the sample's
        # acceleration (NED -> ENU).
        w, x, y, z = q.w, q.x, q.y, q.z
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        f = m.msg.linear_acceleration
        a_enu = r @ np.array([f.x, f.y, f.z]) - np.array([0.0, 0.0, G])
        np.testing.assert_allclose(a_enu, [s.a_ned[1], s.a_ned[0], -s.a_ned[2]], atol=1e-9)


def test_truth_pose_and_mode(bag_dir, flight):
    poses = _messages(bag_dir, "/truth/pose")
    modes = _messages(bag_dir, "/truth/mode")
    for m, k in zip(poses, range(0, flight.t.size, 2), strict=True):
        p = m.msg.pose.position
        assert m.msg.header.frame_id == "map_ned"
        assert (p.x, p.y, p.z) == tuple(flight.x_true[k, :3])
        q = m.msg.pose.orientation
        psi = 2 * math.atan2(q.z, q.w)
        assert math.remainder(psi - flight.x_true[k, 3], 2 * math.pi) == pytest.approx(0, abs=1e-9)
    seq = [m.msg.data for m in modes]
    collapsed = [seq[0]] + [b for a, b in zip(seq, seq[1:], strict=False) if a != b]
    assert collapsed == ["HH_DT", "TN_DT", "HH_DT", "HH_CH"]


def test_tlog_round_trip_through_the_mavlink_mapping(tmp_path, flight):
    path = tmp_path / "flight.tlog"
    n = record.write_tlog(flight, path, start_time=START, duration_s=40.0)
    mapper = MavlinkMapper(velocity_source="ekf")  # the simulated velocity is GLOBAL_POSITION_INT's
    out = [s for _, samples in read_tlog(path, mapper) for s in samples]
    assert n > 0 and mapper.counts["bad data"] == 0
    fixes = [s for s in out if isinstance(s, FixSample)]
    ref = [s for s in flight.fixes if s.stamp <= 40.0]
    assert len(fixes) == len(ref)
    for got, want in zip(fixes, ref, strict=True):
        assert got.stamp == pytest.approx(START + want.stamp, abs=2e-6)
        assert got.lat_deg == pytest.approx(want.lat_deg, abs=0.6e-7)  # degE7 rounding
        assert got.alt_m == pytest.approx(want.alt_m, abs=0.6e-3)  # mm rounding
        np.testing.assert_allclose(got.covariance_enu, want.covariance_enu, rtol=1e-3)
    vel = [s for s in out if isinstance(s, VelocitySample)]
    ref_v = [s for s in flight.velocities if s.stamp <= 40.0]
    np.testing.assert_allclose([s.v_ned for s in vel], [s.v_ned for s in ref_v], atol=0.006)  # cm/s
    imu = [s.to_imu_sample() for s in out if isinstance(s, AttitudeImuSample)]
    ref_i = [s for s in flight.imu if s.stamp <= 40.0]
    np.testing.assert_allclose([s.a_ned for s in imu], [s.a_ned for s in ref_i], atol=2e-3)  # float32
    alts = [s for s in out if isinstance(s, AltitudeSample)]
    ref_a = [s for s in flight.altitudes if s.stamp <= 40.0]
    np.testing.assert_allclose([s.alt_m for s in alts], [s.alt_m for s in ref_a], atol=1e-3)
    np.testing.assert_allclose([s.stamp for s in alts], [START + s.stamp for s in ref_a], atol=2e-6)


def test_cli_writes_bag_and_provenance(tmp_path, capsys):
    out = tmp_path / "sim"
    assert record.main(["--out", str(out), "--scale", "0.2", "--duration", "20", "--seed", "4"]) == 0
    info = yaml.safe_load((out / "simulation.yaml").read_text())
    assert info["seed"] == 4 and info["datum"]["h_m"] == 3567.5
    with BagReader(out) as r:
        assert r.duration_s <= 20.0 + 1e-9 and r.topics["/fix"].count == 21
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize("argv, match", [
    (["--scale", "2"], "--scale must be in"),
    (["--duration", "-1"], "--duration must be positive"),
    (["--truth-rate", "0"], "--truth-rate must be positive"),
])
def test_cli_rejects_bad_arguments_with_one_line(tmp_path, capsys, argv, match):
    assert record.main(["--out", str(tmp_path / "x"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err and "Traceback" not in err


def test_cli_refuses_existing_output(tmp_path, capsys):
    assert record.main(["--out", str(tmp_path)]) == 2
    assert "already exists" in capsys.readouterr().err


def test_cli_writes_tlog(tmp_path, capsys):
    out = tmp_path / "f.tlog"
    assert record.main(["--out", str(out), "--format", "tlog", "--scale", "0.2", "--duration", "10"]) == 0
    assert "MAVLink packets" in capsys.readouterr().out
    mapper = MavlinkMapper()
    kinds = {type(s).__name__ for _, samples in read_tlog(out, mapper) for s in samples}
    assert kinds == {"FixSample", "VelocitySample", "AttitudeImuSample", "AltitudeSample"}
    assert mapper.counts["bad data"] == 0
