"""A 10x /clock playback under CPU load: the ``estimator`` console script (use_sim_time) fed by
a separate player process (test/ros/clock_player.py: /clock at 10x and the sensor topics, with
recorded arrival delays up to 0.3 s) while one CPU-hog process per core runs. latency_s (0.5 s)
holds in wall-clock time too (ros/wall_horizon.py), so no sample is dropped as late and the
filter never restarts; /diagnostics says so."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from ros_msgs import diag_values, wait_for  # noqa: E402

HERE = Path(__file__).resolve().parent
HOG = "import time\nend = time.monotonic() + 300\nwhile time.monotonic() < end:\n    pass\n"


def _executable(name: str) -> str:
    exe = Path(sys.executable).with_name(name)
    if not exe.exists():
        pytest.skip(f"the {name} console script is not installed (pip install -e .)")
    return str(exe)


def _stop(proc, sig=signal.SIGINT, timeout=20.0):
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.mark.alone  # its CPU hog is the load it tests; an xdist neighbour would add more
def test_ten_times_clock_under_cpu_load_no_late_samples_no_restarts(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("estimator:\n  ros__parameters:\n    use_sim_time: true\n    qos_depth: 1000\n"
                      "    model_file: base_turn\n"
                      "    diagnostics_period_s: 0.25\n")
    node = subprocess.Popen([_executable("estimator"), "--ros-args", "--params-file", str(params)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    hog = subprocess.Popen([sys.executable, "-c", HOG])  # one core busy all along
    context = rclpy.Context()
    rclpy.init(context=context)
    listener = rclpy.create_node("fast_playback_listener", context=context)
    diags, lock = [], threading.Lock()

    def on_diag(msg):
        for status in msg.status:
            if status.name.endswith("estimator"):
                with lock:
                    diags.append(diag_values(msg))

    listener.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(listener)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    player = None
    try:
        wait_for(lambda: listener.count_publishers("/diagnostics") > 0, 30.0, "the estimator")
        player = subprocess.Popen([sys.executable, str(HERE / "clock_player.py"), "--speed", "10"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        out, err = player.communicate(timeout=240.0)
        assert player.returncode == 0, err
        sent = json.loads(out.strip().splitlines()[-1])["sent"]

        def caught_up():
            with lock:
                last = diags[-1] if diags else {}
            return sum(int(last.get(f"received_{k}", 0)) for k in sent) == sum(sent.values()) and \
                last.get("buffered_samples") is not None and float(last["horizon_lag_s"]) <= 0.6
        wait_for(caught_up, 60.0, "the estimator to take every message in and catch up")
        n = len(diags)
        wait_for(lambda: len(diags) > n, 10.0, "a last /diagnostics")
        with lock:
            last = diags[-1]
    finally:
        _stop(hog, signal.SIGKILL)
        if player is not None and player.poll() is None:
            player.kill()
            player.wait()
        _stop(node)
        executor.shutdown(timeout_sec=2.0)
        spinner.join(timeout=5.0)
        rclpy.try_shutdown(context=context)
    print({k: v for k, v in last.items() if k.startswith(("count_", "restarts", "accepted_", "received_",
                                                          "tick_"))})
    assert last.get("count_late", "0") == "0", last
    assert last["restarts"] == "0" and last["count_initializations"] == "1", last
    for kind, n in sent.items():
        assert int(last[f"accepted_{kind}"]) == n, (kind, n, last)
    assert last["initialized"] == "true"
