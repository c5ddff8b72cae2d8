"""MAVLink bridge with a real pymavlink peer over UDP on 127.0.0.1 and the estimator node, all
with real rclpy / DDS; link loss and recovery in /diagnostics; the same flight as a .tlog
through shepf-replay."""
from __future__ import annotations

import csv
import json
import socket
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import PoseWithCovarianceStamped  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav2  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from shepf_ros.core import geodesy  # noqa: E402
from shepf_ros.estimation.model_and_datum import load_configured_model  # noqa: E402
from shepf_ros.estimation.params import EstimatorParams  # noqa: E402
from shepf_ros.estimation.pipeline import EstimationPipeline  # noqa: E402
from shepf_ros.io.replay import cli  # noqa: E402
from shepf_ros.io.replay.outputs import to_model_ned  # noqa: E402
from shepf_ros.io.roles import ROLES  # noqa: E402
from shepf_ros.ros.estimator_node import EstimatorNode  # noqa: E402
from shepf_ros.ros.mavlink_bridge_node import MavlinkBridgeNode  # noqa: E402
from shepf_ros.sim import record  # noqa: E402
from shepf_ros.sim.simulator import SimConfig, simulate_flight  # noqa: E402

DURATION_S = 10.0  # seconds of the flight sent in real time
HEARTBEAT_TIMEOUT_S = 1.5


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.02)


class Autopilot(threading.Thread):
    """A pymavlink UDP peer on 127.0.0.1: sends the flight's MAVLink 2 stream at its real rates
    (1 Hz heartbeat, fix, 5 Hz VFR_HUD, 10 Hz velocity / attitude / IMU), then goes silent for
    ``silence_s`` and sends heartbeats again (link loss and recovery)."""

    def __init__(self, port: int, flight, silence_s: float):
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1)
        self.packer = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.flight, self.silence_s = flight, silence_s
        self.sent = 0
        self.flight_done = threading.Event()
        self.stop = threading.Event()

    def _send(self, msg) -> None:
        self.conn.write(msg.pack(self.packer))
        self.sent += 1

    def run(self) -> None:
        start = time.monotonic()
        for t, msg in record.flight_to_mavlink(self.flight, duration_s=DURATION_S):
            delay = start + t - time.monotonic()
            if delay > 0 and self.stop.wait(delay):
                return
            self._send(msg)
        self.flight_done.set()
        if self.stop.wait(self.silence_s):
            return
        heartbeat = mav2.MAVLink_heartbeat_message(mav2.MAV_TYPE_FIXED_WING,
                                                   mav2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                                                   mav2.MAV_STATE_ACTIVE, 3)
        while not self.stop.wait(0.5):
            self._send(heartbeat)


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


def test_udp_autopilot_to_estimator_tracks_truth_and_reports_link(context, tmp_path):
    flight = simulate_flight(SimConfig(), seed=11)
    port = _free_udp_port()
    bridge = MavlinkBridgeNode(context=context, parameter_overrides=[
        Parameter("url", value=f"udpin:127.0.0.1:{port}"),
        Parameter("heartbeat_timeout_s", value=HEARTBEAT_TIMEOUT_S),
        Parameter("diagnostics_period_s", value=0.25),
        Parameter("send_heartbeat", value=False)])
    estimator = EstimatorNode(context=context, parameter_overrides=[
        Parameter("method", value="sr_ukf"), Parameter("model_file", value="base_turn")])
    listener = rclpy.create_node("bridge_test_listener", context=context)
    poses, diags, lock = [], [], threading.Lock()

    def on_pose(msg):
        p = msg.pose.pose.position
        with lock:
            poses.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, p.x, p.y, p.z))

    def on_diag(msg):
        for status in msg.status:
            if status.name.endswith("MAVLink link"):
                with lock:
                    diags.append((time.monotonic(), status.level, {kv.key: kv.value for kv in status.values}))

    listener.create_subscription(PoseWithCovarianceStamped, "pose", on_pose, 50)
    listener.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    executor = SingleThreadedExecutor(context=context)
    for node in (bridge, estimator, listener):
        executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    autopilot = Autopilot(port, flight, silence_s=HEARTBEAT_TIMEOUT_S + 1.5)
    try:
        _wait_for(lambda: estimator.count_publishers("fix") >= 1 and listener.count_publishers("pose") >= 1
                  and listener.count_publishers("/diagnostics") >= 2, 10.0, "discovery")
        autopilot.start()
        _wait_for(autopilot.flight_done.is_set, DURATION_S + 10.0, "the flight to be sent")
        t_done = time.monotonic()
        _wait_for(lambda: any(d[2]["link"] == "lost" for d in diags if d[0] > t_done), 6.0, "link lost")
        _wait_for(lambda: any(d[2]["link"] == "ok" and d[2]["link_recoveries"] == "1" for d in diags),
                  8.0, "link recovered")
    finally:
        autopilot.stop.set()
        autopilot.join(timeout=5.0)
        executor.shutdown(timeout_sec=2.0)
        spinner.join(timeout=5.0)
        datum = estimator.pipeline.datum  # the estimator's frame: NED at its first fix
        for node in (bridge, estimator, listener):
            node.destroy_node()

    with lock:
        diag_levels = {d[2]["link"]: d[1] for d in diags}
        last_diag = diags[-1][2]
        got = np.array(poses)
    assert diag_levels["lost"] == DiagnosticStatus.ERROR and diag_levels["ok"] == DiagnosticStatus.OK
    assert int(last_diag["published_fix"]) == sum(1 for s in flight.fixes if s.stamp <= DURATION_S)
    assert "count_bad data" not in last_diag
    assert int(last_diag["clock_resyncs"]) == 0

    # Live estimate vs truth, in the estimator's frame; the autopilot's t = 0 is at boot time 120 s.
    projection = load_configured_model(EstimatorParams()).projection
    assert len(got) > 7.5 * DURATION_S  # 3 in 4 of the 10 Hz poses at least
    t_sim = got[:, 0] - (bridge.clock_map.offset + record.DEFAULT_BOOT_TIME)
    live = _rmse(flight, t_sim, got[:, 1:4], datum, projection)

    # Offline bound: the same flight as a pymavlink-packed .tlog through shepf-replay, the same
    # mapping and settings (the bridge's defaults) without a link or DDS.
    tlog = tmp_path / "flight.tlog"
    record.write_tlog(flight, tlog, duration_s=DURATION_S)
    out = tmp_path / "replay"
    argv = [str(tlog), "--out", str(out), "--method", "sr_ukf", "--no-progress", "--no-plot"]
    assert cli.main(argv) == 0
    rows = list(csv.DictReader(open(out / "estimates.csv")))
    rt = np.array([float(r["t_s"]) for r in rows]) - record.DEFAULT_START_TIME
    rx = np.array([[float(r["n_m"]), float(r["e_m"]), float(r["d_m"])] for r in rows])
    summary = json.loads((out / "summary.json").read_text())
    ref = _rmse(flight, rt, rx, geodesy.Datum(*summary["datum"]), projection)
    # A few ms of link jitter may cost a little: allow 50 % plus 1 m over the replay, per axis.
    assert np.all(live <= 1.5 * ref + 1.0), (live, ref)
    assert np.all(ref[:2] < 5.0), ref  # and the replay tracks (1 Hz fixes, 3 m noise)

    # The estimator's best: the simulator's samples straight into the pipeline (the ideal
    # velocity sensor, no MAVLink): for the record.
    params = EstimatorParams.from_yaml(EstimatorParams.default_yaml_path())
    params.method = "sr_ukf"
    pipeline = EstimationPipeline(params)
    offline = pipeline.run([s for s in flight.samples() if s.stamp <= DURATION_S])
    best = _rmse(flight, np.array([e.t for e in offline]), np.array([e.x[:3] for e in offline]),
                 pipeline.datum, projection)
    print(f"RMSE n/e/d [m]: simulator samples {np.round(best, 2)}, live UDP {np.round(live, 2)}, "
          f".tlog {np.round(ref, 2)}")


def _rmse(flight, t_sim, x, datum, projection) -> np.ndarray:
    """RMS (3,) [m] of the estimates ``x`` (T, 3) at ``t_sim`` (T,) from the truth, in the frame
    of ``datum`` (the run's own: the first fix it used)."""
    lat, lon, h = (np.interp(t_sim, flight.t, flight.geodetic_true[:, i]) for i in range(3))
    truth = np.column_stack(to_model_ned(lat, lon, h, datum, projection))
    return np.sqrt(np.mean((x - truth) ** 2, axis=0))


def test_bridge_rejects_bad_parameters(context):
    for name, value, match in (("fix_altitude", "geoid", "fix_altitude"), ("uere_m", -1.0, "uere_m"),
                               ("system_id", 300, "system_id")):
        with pytest.raises(ValueError, match=match):
            MavlinkBridgeNode(context=context, parameter_overrides=[
                Parameter("url", value=f"udpin:127.0.0.1:{_free_udp_port()}"), Parameter(name, value=value)])


def test_bridge_console_script_starts_and_exits_cleanly_on_sigint():
    """``mavlink_bridge`` as a process: logs that it listens, SIGINT ends it with status 0."""
    import signal
    import subprocess
    import sys
    from pathlib import Path

    exe = Path(sys.executable).with_name("mavlink_bridge")
    proc = subprocess.Popen([str(exe), "--ros-args", "-p", f"url:=udpin:127.0.0.1:{_free_udp_port()}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines = []
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            if "listening on udpin:127.0.0.1" in line or not line:
                break
        assert any("listening on" in ln for ln in lines), lines
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10.0) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _wire(msg, sysid=1):
    """Pack and parse ``msg`` as a MAVLink 2 packet (what the bridge receives)."""
    buf = msg.pack(mav2.MAVLink(None, srcSystem=sysid, srcComponent=1))
    (out,) = mav2.MAVLink(None).parse_buffer(buf)
    return out


def test_bridge_ros_messages_field_by_field(context):
    """Each MAVLink field lands in the right ROS field, unit and axis (REP 103 ENU / FLU)."""
    import math

    bridge = MavlinkBridgeNode(context=context, parameter_overrides=[
        Parameter("url", value=f"udpin:127.0.0.1:{_free_udp_port()}"), Parameter("uere_m", value=2.0),
        Parameter("velocity_source", value="ekf")])
    sent = []
    for key, pub in bridge.pub.items():
        pub.publish = lambda msg, key=key: sent.append((key, msg))
    try:
        h = 1000.0  # host time [s]
        bridge.handle_message(_wire(mav2.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3)), h)
        bridge.handle_message(_wire(mav2.MAVLink_gps_raw_int_message(
            2_000_000, 3, 293000000, 909000000, 7200500, 150, 200, 65535, 65535, 12, 0, 0, 0, 0, 0, 0)), h)
        bridge.handle_message(_wire(mav2.MAVLink_global_position_int_message(
            2000, 0, 0, 7190500, 2400500, 1000, -500, 250, 0)), h)
        # Heading east, level; the gyros read a roll rate 0.1 rad/s (right) and pitch rate 0.2 (up).
        attitude = mav2.MAVLink_attitude_message(2000, 0.0, 0.0, math.pi / 2, 0.1, 0.2, 0.0)
        bridge.handle_message(_wire(attitude), h)
        bridge.handle_message(_wire(mav2.MAVLink_scaled_imu_message(
            2000, 50, 0, -1000, 100, 200, 0, 0, 0, 0, 0)), h)
        bridge.handle_message(_wire(mav2.MAVLink_vfr_hud_message(60.0, 60.0, 90, 50, 2400.5, -3.0)), h + 0.05)
        bridge.handle_message(_wire(mav2.MAVLink_scaled_pressure_message(2000, 420.5, 0.0, 1500, 0)), h)
    finally:
        bridge.destroy_node()
    got = {key: msg for key, msg in sent}
    assert set(got) == {"fix", "velocity", "imu", "altitude", "pressure"}
    fix = got["fix"]
    assert (fix.latitude, fix.longitude, fix.altitude) == pytest.approx((29.3, 90.9, 7200.5), abs=1e-9)
    assert fix.status.status == 0 and fix.position_covariance_type == 1  # APPROXIMATED from DOPs
    np.testing.assert_allclose(np.reshape(fix.position_covariance, (3, 3)), np.diag([9.0, 9.0, 16.0]))
    assert fix.header.stamp.sec == 1000 and fix.header.stamp.nanosec == 0  # first stamp = host time
    lin = got["velocity"].twist.linear  # NED (10, -5, 2.5) m/s -> ENU (-5, 10, -2.5)
    assert (lin.x, lin.y, lin.z) == pytest.approx((-5.0, 10.0, -2.5))
    imu = got["imu"]
    q = imu.orientation  # FLU body facing east in ENU: the identity rotation
    assert abs(abs(q.w) - 1.0) < 1e-6 and max(abs(q.x), abs(q.y), abs(q.z)) < 1e-6
    a = imu.linear_acceleration  # 50 mG forward, 1 g reaction up
    assert (a.x, a.y, a.z) == pytest.approx((0.05 * 9.80665, 0.0, 9.80665), abs=1e-9)
    w = imu.angular_velocity  # FRD (0.1, 0.2, 0) rad/s -> FLU (0.1, -0.2, 0)
    assert (w.x, w.y, w.z) == pytest.approx((0.1, -0.2, 0.0), abs=1e-9)
    assert [m.point.z for k, m in sent if k == "altitude"] == [pytest.approx(7190.5)]  # MSL, not VFR_HUD's
    assert got["altitude"].header.stamp == fix.header.stamp  # GLOBAL_POSITION_INT's boot time
    assert got["pressure"].fluid_pressure == pytest.approx(42050.0, abs=0.01)


def _flat(msg, like=None):
    """Every field of an rclpy message, or of a rosbags one by the field names of the rclpy
    message ``like``, recursively, as plain values (arrays as tuples of floats)."""
    spec = like if like is not None else msg
    if hasattr(spec, "get_fields_and_field_types"):
        return tuple((name, _flat(getattr(msg, name), getattr(spec, name)))
                     for name in spec.get_fields_and_field_types())
    if isinstance(msg, (str, int, float)):
        return msg
    return tuple(float(v) for v in np.asarray(msg).ravel())


@pytest.mark.parametrize("settings", [{}, {"velocity_source": "ekf", "altitude_message": "vfr_hud_msl"}])
def test_bridge_and_tlog_replay_give_the_same_messages_and_samples(context, tmp_path, settings):
    """The skewed ArduCopter-style log, message by message into the bridge (at its log times) and
    through shepf-replay's TlogSource with the same settings: the same messages, field by field,
    and so the same estimator samples."""
    from mavlink_synthetic import write_copter_tlog

    from shepf_ros.estimation.params import BridgeParams
    from shepf_ros.io.mavlink import topics
    from shepf_ros.io.replay.sources import TlogSource

    log = write_copter_tlog(tmp_path / "copter.tlog", duration_s=40.0, hud_relative=False)
    bridge = MavlinkBridgeNode(context=context, parameter_overrides=[
        Parameter("url", value=f"udpin:127.0.0.1:{_free_udp_port()}"),
        Parameter("send_heartbeat", value=False), *(Parameter(k, value=v) for k, v in settings.items())])
    sent = []
    for key, pub in bridge.pub.items():
        pub.publish = lambda msg, key=key: sent.append((key, msg))
    conn = mavutil.mavlink_connection(str(log.path))
    try:
        while (msg := conn.recv_match()) is not None:
            bridge.handle_message(msg, msg._timestamp)
    finally:
        conn.close()
        bridge.destroy_node()
    source = TlogSource(log.path, EstimatorParams(), BridgeParams(**settings))
    events = list(source.events())
    assert [k for k, _ in sent] == [ev.role for ev in events]
    assert {k for k, _ in sent} == {"fix", "velocity", "imu", "altitude", "pressure"}
    for (key, live), ev in zip(sent, events, strict=True):
        assert _flat(live) == _flat(ev.copy[2], like=live), key
        if ev.sample is not None:  # the estimator node's sample of the live message
            want = ROLES[key].to_sample(live, topics.in_bridge_axes(EstimatorParams()))
            assert _flat_sample(want) == _flat_sample(ev.sample), key


def _flat_sample(s):
    import dataclasses

    return tuple((f.name, None if getattr(s, f.name) is None else _flat(getattr(s, f.name)))
                 for f in dataclasses.fields(s))
