"""The estimator node (real rclpy and DDS, simulated /clock): one ``pose`` per estimate stamp
when a fix, an altitude, a velocity and an IMU sample share a stamp; a WARN with the reason on
``/rosout`` for every filter restart (stale velocity, lost track), the counts in
``/diagnostics``, and a requested ``~/reset`` logged at INFO, not as a WARN."""
from __future__ import annotations

import threading

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from rcl_interfaces.msg import Log  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from ros_msgs import Peer, Spinner, diag_values, play, wait_for  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from shepf_ros.core.geodesy import Datum, ned_to_geodetic  # noqa: E402
from shepf_ros.estimation.samples import AltitudeSample, FixSample, ImuSample, VelocitySample  # noqa: E402
from shepf_ros.io import convert  # noqa: E402
from shepf_ros.ros.estimator_node import EstimatorNode  # noqa: E402

T0 = 1000.0
DATUM = Datum(29.3, 90.9, 3567.5)
V = np.array([100.0, 0.0, 0.0])


@pytest.fixture
def ros():
    context = rclpy.Context()
    rclpy.init(context=context)
    spinner = Spinner(context)
    try:
        yield context, spinner
    finally:
        spinner.stop()
        rclpy.try_shutdown(context=context)


def _flight(peer, t0, t1, velocity=True, fix_offset_m=0.0):
    """(arrival, topic, msg) of a straight level flight north: velocity, IMU and altitude at
    10 Hz, a fix at 1 Hz, all of one instant with the same stamp."""
    out = []
    for k in range(int(round((t1 - t0) * 10))):
        t = round(t0 + 0.1 * k, 6)
        n, e, d = V * (t - T0) + np.array([0.0, 0.0, -2000.0])
        samples = [AltitudeSample(t, DATUM.h_m - d)]
        if velocity:
            samples += [VelocitySample(t, V), ImuSample(t, np.zeros(3))]
        if k % 10 == 0:
            lat, lon, h = ned_to_geodetic(n + fix_offset_m, e, d, DATUM)
            cov = np.diag([9.0, 9.0, 25.0])
            samples.append(FixSample(t, float(lat), float(lon), float(h), covariance_enu=cov))
        out += [(t + 0.05, *peer.message(s)) for s in samples]
    return out


def _start(context, spinner, **params):
    overrides = [Parameter(k, value=v) for k, v in {"use_sim_time": True, "method": "sr_ukf",
                                                     "model_file": "base_turn",
                                                     "latency_s": 0.3, "diagnostics_period_s": 0.1,
                                                     **params}.items()]
    node = EstimatorNode(context=context, parameter_overrides=overrides)
    peer = Peer(context)
    logs, lock = [], threading.Lock()

    def on_log(msg):
        if msg.name == "estimator":
            with lock:
                logs.append((msg.level, msg.msg))

    peer.node.create_subscription(Log, "/rosout", on_log,
                                  QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    spinner.add(node)
    spinner.add(peer.node)
    peer.wait_for_estimator(topics=("fix", "velocity", "imu", "altitude"))
    wait_for(lambda: node.count_subscribers("/rosout") > 0, 10.0, "the /rosout subscription")
    return node, peer, logs, lock


def test_one_pose_per_estimate_stamp(ros):
    context, spinner = ros
    node, peer, _, _ = _start(context, spinner)
    messages = _flight(peer, T0, T0 + 6.0)
    play(peer, messages, speed=10.0, t_end=T0 + 7.0, received=lambda: sum(node.received.values()))
    # the horizon moves at the start of a tick, its estimates come at its end (another thread)
    wait_for(lambda: node.pipeline.last_estimate is not None and node.pipeline.last_estimate.t > T0 + 5.85,
             20.0, "the node to process the flight")
    wait_for(lambda: len(peer.odoms) >= node._published, 10.0, "every odometry message")
    with peer.lock:
        stamps = [convert.stamp_to_sec(p.header.stamp) for p in peer.poses]
        odom_stamps = [convert.stamp_to_sec(o.header.stamp) for o in peer.odoms]
    assert node.pipeline.stats["late"] == 0 and len(stamps) > 50
    assert len(set(stamps)) == len(stamps), "two poses share a stamp"
    assert stamps == sorted(stamps) and odom_stamps == stamps and len(stamps) == node._published
    fix_stamps = np.round(np.arange(T0 + 1.0, T0 + 6.0, 1.0), 6)
    assert all(any(abs(s - t) < 1e-6 for s in stamps) for t in fix_stamps)  # one pose at each fix


def test_every_restart_is_a_warn_with_its_reason(ros):
    context, spinner = ros
    node, peer, logs, lock = _start(context, spinner, input_timeout_s=1.0, track_loss_fixes=3)
    messages = _flight(peer, T0, T0 + 4.0)
    messages += _flight(peer, T0 + 4.0, T0 + 6.0, velocity=False)  # velocity silent 2 s: stale
    messages += _flight(peer, T0 + 6.0, T0 + 10.0)
    messages += _flight(peer, T0 + 10.0, T0 + 14.0, fix_offset_m=5000.0)  # fixes 5 km off: gated
    play(peer, messages, speed=10.0, t_end=T0 + 15.0, received=lambda: sum(node.received.values()))
    wait_for(lambda: node.pipeline.horizon > T0 + 14.0, 20.0, "the node to process the flight")
    assert dict(node.pipeline.restarts) == {"input_timeout": 1, "track_lost": 1}, node.pipeline.stats

    def warnings():
        with lock:
            return [text for level, text in logs if level == Log.WARN and "filter restarted" in text]

    wait_for(lambda: len(warnings()) >= 2, 10.0, "two restart WARNs on /rosout")
    found = warnings()
    assert len(found) == 2, found
    assert "filter restarted: input_timeout" in found[0] and "track_lost at t=" in found[1], found
    n_diag = len(peer.diags)
    wait_for(lambda: len(peer.diags) > n_diag, 10.0, "/diagnostics")
    values = diag_values(peer.diags[-1])
    assert values["restarts"] == "2"
    assert (values["restarts_input_timeout"], values["restarts_track_lost"]) == ("1", "1")
    assert values["last_restart"].startswith("track_lost at t=")

    wait_for(lambda: node.pipeline.initialized, 10.0, "the filter to start again")
    reset = peer.node.create_client(Trigger, "/estimator/reset")
    assert reset.wait_for_service(timeout_sec=10.0)
    future = reset.call_async(Trigger.Request())
    wait_for(future.done, 10.0, "the reset response")
    assert node.pipeline.restarts["reset"] == 1
    wait_for(lambda: any("filter restarts at the next valid fix" in t for _, t in list(logs)), 10.0,
             "the reset's INFO")
    n_diag = len(peer.diags)
    wait_for(lambda: len(peer.diags) > n_diag + 1, 10.0, "/diagnostics after the reset")
    assert len(warnings()) == 2  # the requested restart is no WARN
    assert diag_values(peer.diags[-1])["restarts_reset"] == "1"
