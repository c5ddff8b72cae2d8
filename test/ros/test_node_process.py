"""The ``estimator`` console script as a separate process (real DDS between processes): it
starts with a parameter file, estimates from what this process publishes, stops on SIGINT with
exit code 0; bad parameters give a one-line error and exit code 2."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from ros_msgs import Peer, Spinner, pose_row, wait_for  # noqa: E402

from shepf_ros.core.geodesy import Datum, ned_to_geodetic  # noqa: E402
from shepf_ros.estimation.samples import AltitudeSample, FixSample, ImuSample, VelocitySample  # noqa: E402

DATUM = Datum(29.3, 90.9, 3567.5)
V = np.array([20.0, 100.0, -2.0])  # ground velocity, local NED [m/s]: track 78.7 deg, climbing


def _executable() -> str:
    exe = Path(sys.executable).with_name("estimator")
    if exe.exists():
        return str(exe)
    found = shutil.which("estimator")
    if found is None:
        pytest.skip("the estimator console script is not installed (pip install -e .)")
    return found


def _start(tmp_path, *ros_args):
    params = tmp_path / "params.yaml"
    params.write_text("estimator:\n  ros__parameters:\n    particles: 50\n    latency_s: 0.3\n"
                      "    model_file: base_turn\n"
                      "    diagnostics_period_s: 0.5\n    seed: 3\n")
    cmd = [_executable(), "--ros-args", "--params-file", str(params), *ros_args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=os.environ.copy())


def _truth(t_rel: float) -> np.ndarray:
    return V * t_rel + np.array([500.0, -300.0, -2500.0])


def test_console_script_estimates_and_exits_cleanly_on_sigint(tmp_path):
    proc = _start(tmp_path)
    context = rclpy.Context()
    rclpy.init(context=context)
    spinner = Spinner(context)
    try:
        peer = Peer(context)
        spinner.add(peer.node)
        peer.wait_for_estimator(timeout=30.0)
        t0 = peer.node.get_clock().now().nanoseconds * 1e-9
        wall0 = time.monotonic()
        k = 0
        while time.monotonic() - wall0 < 6.0:  # real time, wall-clock stamps
            rel = 0.1 * k
            wait_for(lambda r=rel: time.monotonic() - wall0 >= r, 5.0, "the next period")
            t = t0 + rel
            n, e, d = _truth(rel)
            samples = [VelocitySample(t, V), ImuSample(t, np.zeros(3))]
            if k % 2 == 0:
                samples.append(AltitudeSample(t, DATUM.h_m - d))
            if k % 10 == 0:
                lat, lon, h = ned_to_geodetic(n, e, d, DATUM)
                samples.append(FixSample(t, float(lat), float(lon), float(h)))
            for s in samples:
                peer.publish(*peer.message(s))
            k += 1
        wait_for(lambda: len(peer.poses) > 20 and len(peer.probs) > 20, 15.0, "pose and mode_probabilities")
        with peer.lock:
            pose, probs = peer.poses[-1], peer.probs[-1]
        row = pose_row(pose)
        assert pose.header.frame_id == "map_ned"
        np.testing.assert_allclose(row[1:4], _truth(row[0] - t0), atol=15.0)
        psi = 2.0 * np.arctan2(row[4], row[5])
        # within the filter's spread; an ENU/NED swap (11.3 deg) or a sign error (-78.7) is far off
        assert abs(np.degrees(np.angle(np.exp(1j * (psi - np.arctan2(V[1], V[0])))))) < 20.0
        assert probs.layout.dim[0].label.split(",") == ["HH_CH", "TN_CH", "HH_DT", "TN_DT"]
        assert abs(sum(probs.data) - 1.0) < 1e-9 and all(np.isfinite(probs.data))
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=20.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        spinner.stop()
        rclpy.try_shutdown(context=context)
    assert proc.returncode == 0, err
    assert "Traceback" not in err


@pytest.mark.parametrize("args, name", [(["-p", "particles:=1"], "particles"),
                                        (["-p", "method:=kalman"], "method"),
                                        (["-p", "datum:=[91.0, 0.0, 0.0]"], "datum")])
def test_bad_parameter_one_line_error_exit_2(tmp_path, args, name):
    proc = _start(tmp_path, *args)
    out, err = proc.communicate(timeout=30.0)
    assert proc.returncode == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and name in lines[0] and lines[0].startswith("estimator: error:"), err


def test_help():
    result = subprocess.run([_executable(), "--help"], capture_output=True, text=True, timeout=30.0)
    assert result.returncode == 0 and "--ros-args" in result.stdout and "mavros" in result.stdout.lower()
