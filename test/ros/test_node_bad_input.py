"""The estimator node under bad input (real rclpy and DDS, simulated /clock): NaN / inf /
out-of-range latitude, NO_FIX and default-constructed fixes, stamps going backwards and far
ahead, an Imu without orientation, a burst of 1,000 fixes, a fix topic going silent, zero
velocity, all inputs silent. The node keeps running, publishes no NaN and counts everything."""
from __future__ import annotations

import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from ros_msgs import Peer, Spinner, diag_values, play, wait_for  # noqa: E402
from sensor_msgs.msg import NavSatFix  # noqa: E402

from shepf_ros.core.geodesy import Datum, ned_to_geodetic  # noqa: E402
from shepf_ros.estimation.samples import (  # noqa: E402
    STATUS_NO_FIX,
    AltitudeSample,
    FixSample,
    ImuSample,
    VelocitySample,
)
from shepf_ros.io import convert, messages  # noqa: E402
from shepf_ros.ros.estimator_node import EstimatorNode  # noqa: E402

T0 = 1000.0
DATUM = Datum(29.3, 90.9, 3567.5)


def _fix(t, n, e, d, **kw):
    lat, lon, h = ned_to_geodetic(n, e, d, DATUM)
    return FixSample(t, float(lat), float(lon), float(h), **kw)


def _good(peer, t0, t1, v=(80.0, 20.0, 0.0), fixes=True, velocity=True):
    """(arrival, topic, msg) of a straight flight segment [t0, t1): velocity/IMU 10 Hz, fix 1 Hz,
    altitude 5 Hz; position = v (t - T0) from (0, 0, -2000)."""
    v = np.asarray(v, float)
    out = []
    for k in range(int(round((t1 - t0) * 10))):
        t = t0 + 0.1 * k
        n, e, d = v * (t - T0) + np.array([0.0, 0.0, -2000.0])
        samples = []
        if velocity:
            samples += [VelocitySample(t, v), ImuSample(t + 0.01, np.zeros(3))]
            if k % 2 == 0:
                samples.append(AltitudeSample(t + 0.02, DATUM.h_m - d))
        if fixes and k % 10 == 0:
            samples.append(_fix(t, n, e, d, covariance_enu=np.diag([9.0, 9.0, 25.0])))
        out += [(s.stamp + 0.05, *peer.message(s)) for s in samples]
    return out


def test_bad_input_is_counted_and_never_published():
    context = rclpy.Context()
    rclpy.init(context=context)
    spinner = Spinner(context)
    try:
        overrides = [Parameter("use_sim_time", value=True), Parameter("particles", value=50),
                     Parameter("model_file", value="base_turn"),
                     Parameter("input_timeout_s", value=1.0), Parameter("latency_s", value=0.3),
                     Parameter("diagnostics_period_s", value=0.1)]
        node = EstimatorNode(context=context, parameter_overrides=overrides)
        peer = Peer(context)
        spinner.add(node)
        spinner.add(peer.node)
        peer.wait_for_estimator()

        m = _good(peer, T0, T0 + 5.0)
        t = T0 + 3.0
        types = messages.MessageTypes.ros()
        unknown_status = NavSatFix()  # Jazzy's default: STATUS_UNKNOWN (-2)
        unknown_status.header = messages.fix_to_msg(FixSample(t + 0.36, 0.0, 0.0, 0.0), types).header
        fix_msgs = [
            messages.fix_to_msg(FixSample(t + 0.31, math.nan, 90.9, 7000.0), types),
            messages.fix_to_msg(FixSample(t + 0.32, math.inf, 90.9, 7000.0), types),
            messages.fix_to_msg(FixSample(t + 0.33, 29.3, -math.inf, 7000.0), types),
            messages.fix_to_msg(FixSample(t + 0.34, 999.0, 90.9, 7000.0), types),
            messages.fix_to_msg(FixSample(t + 0.35, 29.3, 90.9, 7000.0, status=STATUS_NO_FIX), types),
            unknown_status,
            messages.fix_to_msg(FixSample(t - 10.0, 29.3, 90.9, 7000.0), types),  # stamp going backwards
            messages.fix_to_msg(FixSample(t + 100.0, 29.3, 90.9, 7000.0), types),  # far in the future
        ]
        m += [(t + 0.4, "fix", msg) for msg in fix_msgs]
        no_orientation = messages.imu_to_msg(ImuSample(t + 0.37, np.zeros(3)), (0, 0, 0), types)
        no_orientation.orientation_covariance[0] = -1.0
        m.append((t + 0.4, "imu", no_orientation))
        nan_velocity = VelocitySample(t + 0.38, np.array([math.nan, 0.0, 0.0]))
        m.append((t + 0.4, "velocity", messages.velocity_to_msg(nan_velocity, types)))
        # a burst of 1,000 fixes at once, each where the aircraft is at its stamp (not a
        # repeated position: under load DDS drops some, and the survivors must still be fixes
        # closer than 1 / max_measurement_rate_hz, not stale repeats)
        burst_stamps = T0 + 4.9 + 1e-4 * np.arange(1000)
        burst = [_fix(s, 80.0 * (s - T0), 20.0 * (s - T0), -2000.0) for s in burst_stamps]
        m += [(T0 + 5.0, "fix", messages.fix_to_msg(s, types)) for s in burst]
        m += _good(peer, T0 + 5.0, T0 + 6.0)
        m += _good(peer, T0 + 6.0, T0 + 9.0, fixes=False)  # the fix topic goes silent for 3 s
        m += _good(peer, T0 + 9.0, T0 + 11.0, v=(0.0, 0.0, 0.0))  # zero velocity
        # T0 + 11 .. 14: every input silent (only the clock runs)
        m += _good(peer, T0 + 14.0, T0 + 18.0)
        m.sort(key=lambda item: item[0])

        play(peer, m, speed=4.0, t_end=T0 + 19.0)
        wait_for(lambda: node.pipeline.horizon > T0 + 18.5, 20.0, "the node to catch up")
        n_diag = len(peer.diags)
        wait_for(lambda: len(peer.diags) > n_diag + 1, 10.0, "a last diagnostics message")

        with peer.lock:
            poses = list(peer.poses)
            probs = list(peer.probs)
            odoms = list(peer.odoms)
            last_diag = peer.diags[-1]
        stamps = np.array([convert.stamp_to_sec(p.header.stamp) for p in poses])
        assert len(poses) > 100 and stamps.max() > T0 + 17.0  # still running after everything
        rows = np.array([[p.pose.pose.position.x, p.pose.pose.position.y, p.pose.pose.position.z,
                          p.pose.pose.orientation.z, p.pose.pose.orientation.w, *p.pose.covariance]
                         for p in poses])
        assert np.all(np.isfinite(rows))
        assert np.all(np.isfinite([x for msg in probs for x in msg.data]))
        assert np.all(np.isfinite([o.twist.twist.linear.x for o in odoms]))
        values = diag_values(last_diag)
        expected_at_least = {"fix_not_finite": 3, "fix_out_of_range": 1, "fix_no_fix": 2, "late": 1,
                             "future_stamp": 1, "imu_no_orientation": 1, "velocity_not_finite": 1,
                             "input_timeout": 1, "initializations": 2}
        for reason, count in expected_at_least.items():
            assert int(values.get(f"count_{reason}", 0)) >= count, (reason, values)
        # best effort: the burst fixes that arrived (the others all did: they are 0.1 s apart or
        # more) span 0.1 s, so at 25 Hz at most 3 of them are fused; the rest are rate-limited,
        # or late when a loaded machine takes them after the horizon passed (the stamp going
        # backwards is the one other late sample)
        burst_received = node.received["fix"] - (sum(topic == "fix" for _, topic, _ in m) - len(burst))
        limited, late = (int(values.get(f"count_{k}", 0)) for k in ("fix_rate_limited", "late"))
        assert burst_received >= 1
        assert limited + late - 1 >= burst_received - 3, (burst_received, limited, late)
        with peer.lock:
            warnings = [d.status[0].message for d in peer.diags if d.status[0].level == DiagnosticStatus.WARN]
        assert any(w.startswith("no fix for") for w in warnings), warnings
        assert node.pipeline.stats["fix_not_finite"] == 3 and node.pipeline.stats["fix_no_fix"] == 2
    finally:
        spinner.stop()
        rclpy.try_shutdown(context=context)
