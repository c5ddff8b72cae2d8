"""The ``adsb_tracker`` console script as a process: a loopback Beast receiver feeds two
synthetic aircraft; per-aircraft poses in map_ned follow their truth, /adsb/tracks carries
their callsigns, /diagnostics the counts; the receiver closing is survived; SIGINT exits 0.
A bad source is one line and exit 2."""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseWithCovarianceStamped  # noqa: E402
from ros_msgs import Spinner, wait_for  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from shepf_ros.core.geodesy import Datum  # noqa: E402
from shepf_ros.io.adsb.beast import encode  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from adsb_synthetic import straight_flight  # noqa: E402

RECEIVER = Datum(48.7, 2.3, 100.0)
V = (150.0, 50.0, 0.0)


def _executable() -> str:
    exe = Path(sys.executable).with_name("adsb_tracker")
    if exe.exists():
        return str(exe)
    found = shutil.which("adsb_tracker")
    if found is None:
        pytest.skip("the adsb_tracker console script is not installed (pip install -e .)")
    return found


class BeastServer:
    """Loopback receiver: sends the frames in real time (counter = stamp x 12 MHz), closing the
    connection once after ``close_after`` frames (the node must reconnect)."""

    def __init__(self, rows, close_after: int):
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.rows, self.close_after = rows, close_after
        self.stop = threading.Event()
        self.closed = threading.Event()  # the first connection was closed
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        rows, t0 = self.rows, self.rows[0].stamp
        k, wall0 = 0, None
        while k < len(rows) and not self.stop.is_set():
            conn, _ = self.server.accept()
            wall0 = time.monotonic() if wall0 is None else wall0
            with conn:
                while k < len(rows) and not self.stop.is_set():
                    row = rows[k]
                    wait = wall0 + (row.stamp - t0) - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)
                    try:
                        conn.sendall(encode(bytes.fromhex(row.hex), int((row.stamp - t0 + 100.0) * 12e6)))
                    except OSError:
                        break
                    k += 1
                    if k == self.close_after:
                        self.closed.set()
                        break
                if k == len(rows):
                    self.stop.wait()  # the last connection stays open
        self.server.close()


def test_node_tracks_aircraft_from_a_beast_receiver_and_exits_cleanly(tmp_path):
    rows = straight_flight(0x4840D6, RECEIVER, 1000.0, 14.0, v_ned=V, callsign="AFR1")
    rows += straight_flight(0xA0B1C2, RECEIVER, 1000.2, 14.0, start_ned=(5e3, 5e3, -6000.0), callsign="BAW2")
    rows.sort(key=lambda r: r.stamp)
    server = BeastServer(rows, close_after=len(rows) // 3)
    params = tmp_path / "params.yaml"
    params.write_text("adsb_tracker:\n  ros__parameters:\n    particles: 20\n    tracks_period_s: 0.5\n"
                      f"    source: 127.0.0.1:{server.port}\n    receiver: [48.7, 2.3, 100.0]\n"
                      "    reconnect_max_s: 0.5\n")
    proc = subprocess.Popen([_executable(), "--ros-args", "--params-file", str(params)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=os.environ.copy())
    context = rclpy.Context()
    rclpy.init(context=context)
    spinner = Spinner(context)
    got = {"pose": [], "tracks": [], "diag": []}
    try:
        node = rclpy.create_node("adsb_peer", context=context)
        node.create_subscription(PoseWithCovarianceStamped, "/adsb/icao_4840d6/pose",
                                 lambda m: got["pose"].append(m), 10)
        node.create_subscription(MarkerArray, "/adsb/tracks", lambda m: got["tracks"].append(m), 10)
        node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: got["diag"].append(m), 10)
        spinner.add(node)
        wait_for(lambda: len(got["pose"]) > 10, 60.0, "poses of 4840d6")
        wait_for(lambda: any({mk.text for mk in m.markers} == {"AFR1", "BAW2"} for m in list(got["tracks"])),
                 30.0, "both callsigns on /adsb/tracks")
        first, last = _row(got["pose"][0]), _row(got["pose"][-1])
        assert got["pose"][-1].header.frame_id == "map_ned"
        # in the frame at the receiver, on the true line through its start point ...
        direction = np.array(V[:2]) / np.hypot(*V[:2])
        assert abs(direction[0] * last[2] - direction[1] * last[1]) < 100.0  # cross-track [m]
        # ... at the true speed, with the receiver's (counter) spacing of the stamps
        along = (last[1:3] - first[1:3]) @ direction
        assert along == pytest.approx(np.hypot(*V[:2]) * (last[0] - first[0]), abs=60.0)
        wait_for(lambda: _value(got["diag"], "positions") not in (None, "0"), 10.0, "diagnostics")
        wait_for(server.closed.is_set, 30.0, "the receiver closing the connection")
        seen = len(got["pose"])
        wait_for(lambda: len(got["pose"]) > seen + 5, 30.0, "poses after the reconnection")
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=20.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        server.stop.set()
        spinner.stop()
        rclpy.try_shutdown(context=context)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert err.count("closed the connection") == 1  # said once, and reconnected (poses kept coming)


def _row(pose) -> np.ndarray:
    """(t [s], n, e [m]) of a pose message."""
    p = pose.pose.pose.position
    return np.array([pose.header.stamp.sec + pose.header.stamp.nanosec * 1e-9, p.x, p.y])


def _value(diags, key):
    for array in reversed(list(diags)):
        for status in array.status:
            for kv in status.values:
                if kv.key == key:
                    return kv.value
    return None


def test_bad_source_one_line_exit_2(tmp_path):
    proc = subprocess.run([_executable(), "--ros-args", "-p", f"source:={tmp_path}/missing.jsonl"],
                          capture_output=True, text=True, timeout=60)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2 and len(lines) == 1 and "no such file" in lines[0], proc.stderr
