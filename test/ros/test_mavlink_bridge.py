"""MAVLink bridge with a real pymavlink peer over UDP on 127.0.0.1 and the estimator node, all
with real rclpy / DDS; link loss and recovery in /diagnostics; the same flight as a .tlog
through shepf-replay."""
from __future__ import annotations

import csv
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

from shepf_ros.core.model_file import load_model  # noqa: E402
from shepf_ros.estimation.params import EstimatorParams  # noqa: E402
from shepf_ros.estimation.pipeline import EstimationPipeline  # noqa: E402
from shepf_ros.io.replay import cli  # noqa: E402
from shepf_ros.ros.estimator_node import EstimatorNode  # noqa: E402
from shepf_ros.ros.mavlink_bridge_node import MavlinkBridgeNode  # noqa: E402
from shepf_ros.sim import record  # noqa: E402
from shepf_ros.sim.simulator import SimConfig, simulate_flight  # noqa: E402

DURATION_S = 20.0  # seconds of the flight sent in real time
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
    model = load_model()
    port = _free_udp_port()
    bridge = MavlinkBridgeNode(context=context, parameter_overrides=[
        Parameter("url", value=f"udpin:127.0.0.1:{port}"),
        Parameter("heartbeat_timeout_s", value=HEARTBEAT_TIMEOUT_S),
        Parameter("diagnostics_period_s", value=0.25),
        Parameter("send_heartbeat", value=False)])
    estimator = EstimatorNode(context=context, parameter_overrides=[Parameter("method", value="sr_ukf"),
                                                                    Parameter("model_file", value="base_turn")])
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

    # Live estimate vs truth; the autopilot's t = 0 is at boot time 120 s.
    assert len(got) > 150
    t_sim = got[:, 0] - (bridge.clock_map.offset + record.DEFAULT_BOOT_TIME)
    truth = flight.truth_at(t_sim, projection=model.projection)
    live = np.sqrt(np.mean((got[:, 1:4] - truth[:, :3]) ** 2, axis=0))

    # Offline bound: the same 20 s of samples straight into the pipeline (no MAVLink, no DDS).
    params = EstimatorParams.from_yaml(EstimatorParams.default_yaml_path())
    params.method = "sr_ukf"
    offline = EstimationPipeline(params).run([s for s in flight.samples() if s.stamp <= DURATION_S])
    ref_t = np.array([e.t for e in offline])
    ref_err = np.array([e.x[:3] for e in offline]) - flight.truth_at(ref_t, model.projection)[:, :3]
    ref = np.sqrt(np.mean(ref_err**2, axis=0))
    # Quantisation (degE7, cm/s, float32) and a few ms of link jitter may cost a little: allow
    # 50 % plus 1 m over the offline run, per axis.
    assert np.all(live <= 1.5 * ref + 1.0), (live, ref)

    # The same flight as a pymavlink-packed .tlog through shepf-replay: same bound.
    tlog = tmp_path / "flight.tlog"
    record.write_tlog(flight, tlog, duration_s=DURATION_S)
    out = tmp_path / "replay"
    argv = [str(tlog), "--out", str(out), "--method", "sr_ukf", "--no-progress", "--no-plot"]
    assert cli.main(argv) == 0
    rows = list(csv.DictReader(open(out / "estimates.csv")))
    rt = np.array([float(r["t_s"]) for r in rows]) - record.DEFAULT_START_TIME
    rx = np.array([[float(r["n_m"]), float(r["e_m"]), float(r["d_m"])] for r in rows])
    from_tlog = np.sqrt(np.mean((rx - flight.truth_at(rt, model.projection)[:, :3]) ** 2, axis=0))
    assert np.all(from_tlog <= 1.5 * ref + 1.0), (from_tlog, ref)
    print(f"RMSE n/e/d [m]: offline {np.round(ref, 2)}, live UDP {np.round(live, 2)}, "
          f".tlog {np.round(from_tlog, 2)}")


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
        Parameter("url", value=f"udpin:127.0.0.1:{_free_udp_port()}"), Parameter("uere_m", value=2.0)])
    sent = []
    for key, pub in bridge.pub.items():
        pub.publish = lambda msg, key=key: sent.append((key, msg))
    try:
        h = 1000.0  # host time [s]
        bridge.handle_message(_wire(mav2.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3)), h)
        bridge.handle_message(_wire(mav2.MAVLink_gps_raw_int_message(
            2_000_000, 3, 293000000, 909000000, 7200500, 150, 200, 65535, 65535, 12, 0, 0, 0, 0, 0, 0)), h)
        bridge.handle_message(_wire(mav2.MAVLink_global_position_int_message(
            2000, 0, 0, 0, 0, 1000, -500, 250, 0)), h)
        # Heading east, level; the gyros read a roll rate 0.1 rad/s (right) and pitch rate 0.2 (up).
        attitude = mav2.MAVLink_attitude_message(2000, 0.0, 0.0, math.pi / 2, 0.1, 0.2, 0.0)
        bridge.handle_message(_wire(attitude), h)
        bridge.handle_message(_wire(mav2.MAVLink_scaled_imu_message(
            2000, 50, 0, -1000, 100, 200, 0, 0, 0, 0, 0)), h)
        bridge.handle_message(_wire(mav2.MAVLink_vfr_hud_message(60.0, 60.0, 90, 50, 7190.5, -3.0)), h + 0.05)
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
    assert got["altitude"].point.z == pytest.approx(7190.5)
    assert got["altitude"].header.stamp.nanosec == pytest.approx(50_000_000, abs=1000)  # VFR_HUD: host time
    assert got["pressure"].fluid_pressure == pytest.approx(42050.0, abs=0.01)
