"""The estimator node in-process with real rclpy and DDS: a simulated base turn on four topics
(different rates, jitter, out-of-order arrivals) under a simulated /clock; the published
estimates equal the offline pipeline's for the same messages; services and parameters."""
from __future__ import annotations

from collections import Counter
from dataclasses import replace

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from rcl_interfaces.msg import ParameterType  # noqa: E402
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from ros_msgs import (  # noqa: E402
    Peer,
    Spinner,
    diag_values,
    flight_messages,
    play,
    pose_row,
    samples_from_messages,
    wait_for,
)
from std_srvs.srv import Trigger  # noqa: E402

from shepf_ros.core.geodesy import Datum, geodetic_to_ned  # noqa: E402
from shepf_ros.estimation.params import SETTINGS, EstimatorParams  # noqa: E402
from shepf_ros.estimation.pipeline import EstimationPipeline  # noqa: E402
from shepf_ros.estimation.samples import FixSample, VelocitySample  # noqa: E402
from shepf_ros.io.messages import sec_to_sec_nanosec  # noqa: E402
from shepf_ros.ros.estimator_node import EstimatorNode  # noqa: E402
from shepf_ros.ros.parameters import ROS_TYPES  # noqa: E402
from shepf_ros.sim.simulator import SimConfig, simulate_flight  # noqa: E402

T0 = 1000.0  # sim-time origin of the played flight [s] (ROS time 0 means "no clock yet")


@pytest.fixture
def ros():
    """A private rclpy Context with a background spinner; shut down after the test."""
    context = rclpy.Context()
    rclpy.init(context=context)
    spinner = Spinner(context)
    try:
        yield context, spinner
    finally:
        spinner.stop()
        rclpy.try_shutdown(context=context)


def start(context, spinner, **params):
    params = {"model_file": "base_turn", **params}  # the simulated base turn's procedure model
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    node = EstimatorNode(context=context, parameter_overrides=overrides)
    peer = Peer(context)
    spinner.add(node)
    spinner.add(peer.node)
    return node, peer


def _as_stamp(t: float) -> float:
    """t [s] as it reads back from a header stamp (sec, nanosec)."""
    sec, nanosec = sec_to_sec_nanosec(t)
    return sec + 1e-9 * nanosec


def _collapse(seq):
    return [s for i, s in enumerate(seq) if i == 0 or s != seq[i - 1]]


def test_simulated_flight_live_equals_offline_and_tracks_truth(ros):
    context, spinner = ros
    flight = simulate_flight(replace(SimConfig().scaled(0.3), stamp_jitter_s=0.03), seed=3)
    node, peer = start(context, spinner, use_sim_time=True, particles=50, seed=7, latency_s=3.0,
                       qos_depth=1000, diagnostics_period_s=0.5)
    peer.wait_for_estimator()
    messages = flight_messages(flight, T0, peer, seed=1)
    arrival = np.array([m[0] for m in messages])
    stamps = np.array([m[2].header.stamp.sec + 1e-9 * m[2].header.stamp.nanosec for m in messages])
    assert np.any(np.diff(stamps) < 0)  # some stamps do arrive out of order
    offline = EstimationPipeline(node.params).run(samples_from_messages(messages))
    play(peer, messages, speed=40.0, t_end=arrival[-1] + 4.0, received=lambda: sum(node.received.values()))
    # the pose, probabilities and mode of an estimate are three messages: wait for all three
    wait_for(lambda: min(len(peer.poses), len(peer.probs), len(peer.modes)) >= len(offline), 60.0,
             f"{len(offline)} poses, mode probabilities and modes")

    # every message reached the node (best effort could drop some) and none was late
    sent = Counter(topic for _, topic, _ in messages)
    assert dict(node.pipeline.accepted) == dict(sent), node.pipeline.stats
    assert node.pipeline.stats["late"] == 0

    with peer.lock:
        live = np.array([pose_row(m) for m in peer.poses[:len(offline)]])
        live_probs = np.array([m.data for m in peer.probs[:len(offline)]])
        live_modes = [m.data for m in peer.modes[:len(offline)]]
        label = peer.probs[0].layout.dim[0].label
    ref = np.array([[_as_stamp(e.t), *e.x[:3], np.sin(e.x[3] / 2), np.cos(e.x[3] / 2)] for e in offline])
    np.testing.assert_array_equal(live, ref)  # live == offline, bit for bit
    np.testing.assert_array_equal(live_probs, [e.mode_probabilities for e in offline])
    assert live_modes == [e.map_mode_name for e in offline]
    assert label.split(",") == list(flight.mode_names)
    assert peer.poses[0].header.frame_id == "map_ned"

    # against truth: the RMSE bound is the offline run's (equal here), and the mode sequence
    t = live[:, 0] - T0
    truth = np.column_stack([np.interp(t, flight.t, flight.x_true[:, i]) for i in range(3)])
    rmse = np.sqrt(np.mean((live[:, 1:4] - truth) ** 2, axis=0))
    ref_rmse = np.sqrt(np.mean((ref[:, 1:4] - truth) ** 2, axis=0))
    assert np.all(rmse <= ref_rmse + 1e-9) and np.all(rmse < 30.0), rmse
    k = np.clip(np.searchsorted(flight.t, t, side="right") - 1, 0, len(flight.t) - 1)
    true_modes = [flight.mode_names[i] for i in flight.mode_true[k]]
    assert _collapse(true_modes) == ["HH_DT", "TN_DT", "HH_DT", "HH_CH"]
    seen = _collapse(live_modes)
    assert seen[0] == "HH_DT" and seen[-1] == "HH_CH", seen
    # every true switch is detected: the MAP mode takes the new mode before the next switch
    switches = [i for i in range(1, len(true_modes)) if true_modes[i] != true_modes[i - 1]] + [len(t)]
    for first, end in zip(switches[:-1], switches[1:], strict=True):
        assert true_modes[first] in live_modes[first:end], (t[first], true_modes[first])

    n_diag = len(peer.diags)  # a status published after every message was taken in
    wait_for(lambda: len(peer.diags) > n_diag + 1, 10.0, "/diagnostics")
    values = diag_values(peer.diags[-1])
    assert values["initialized"] == "true" and int(values["accepted_fix"]) == sent["fix"]
    assert float(values["tick_duration_max_ms"]) > 0


def test_fixed_lag_smoothed_pose(ros):
    """smoothing_lag_s: every estimate comes again on smoothed_pose once the filter is that far
    past it (in time order, at the estimate's stamp, in map_ned), closer to the truth."""
    context, spinner = ros
    flight = simulate_flight(SimConfig().scaled(0.2), seed=5)
    lag = 3.0
    node, peer = start(context, spinner, use_sim_time=True, particles=30, seed=2, latency_s=3.0,
                       qos_depth=1000, smoothing_lag_s=lag)
    peer.wait_for_estimator()
    messages = flight_messages(flight, T0, peer, seed=2)
    arrival = np.array([m[0] for m in messages])
    play(peer, messages, speed=40.0, t_end=arrival[-1] + 4.0, received=lambda: sum(node.received.values()))
    wait_for(lambda: len(peer.poses) > 100 and len(peer.smoothed_poses) > 0
             and _as_stamp_of(peer.smoothed_poses[-1]) >= _as_stamp_of(peer.poses[-1]) - lag - 0.25,
             30.0, "the smoothed poses")
    with peer.lock:
        poses = np.array([pose_row(m) for m in peer.poses])
        smoothed = np.array([pose_row(m) for m in peer.smoothed_poses])
        probs = np.array([m.data for m in peer.smoothed_probs])
        frame = peer.smoothed_poses[0].header.frame_id
    assert frame == "map_ned"
    assert np.all(np.diff(smoothed[:, 0]) > 0)
    n = len(smoothed)
    np.testing.assert_array_equal(smoothed[:, 0], poses[:n, 0])  # the estimates' stamps, each once
    assert poses[-1, 0] - lag - 0.25 <= smoothed[-1, 0] <= poses[-1, 0] - lag + 1e-6
    assert probs.shape == (n, len(flight.mode_names)) and np.allclose(probs.sum(axis=1), 1.0)
    t = smoothed[:, 0] - T0
    truth = np.column_stack([np.interp(t, flight.t, flight.x_true[:, i]) for i in range(3)])
    rmse_s = np.sqrt(np.mean((smoothed[:, 1:4] - truth) ** 2))
    rmse_f = np.sqrt(np.mean((poses[:n, 1:4] - truth) ** 2))
    assert rmse_s < rmse_f, (rmse_s, rmse_f)  # 1.10 against 1.22 m when written
    assert int(diag_values_wait(peer)["smoothed_published"]) >= n


def _as_stamp_of(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def diag_values_wait(peer):
    n_diag = len(peer.diags)
    wait_for(lambda: len(peer.diags) > n_diag + 1, 10.0, "/diagnostics")
    return diag_values(peer.diags[-1])


def _straight_flight(t0: float, duration: float, datum: Datum, speed=(100.0, 0.0, 0.0)):
    """Samples of a straight, level flight north of the datum: velocity 10 Hz, fix 1 Hz."""
    from shepf_ros.core.geodesy import ned_to_geodetic

    v = np.array(speed, dtype=float)
    out = []
    for k in range(int(duration * 10) + 1):
        t = t0 + 0.1 * k
        out.append(VelocitySample(t, v))
        if k % 10 == 0:
            n, e, d = v * (t - t0) + np.array([0.0, 0.0, -2000.0])
            lat, lon, h = ned_to_geodetic(n, e, d, datum)
            cov = np.diag([9.0, 9.0, 25.0])
            out.append(FixSample(t, float(lat), float(lon), float(h), covariance_enu=cov))
    return out


def _play_samples(peer, samples, speed=10.0, extra=1.0):
    messages = [(s.stamp, *peer.message(s)) for s in samples]
    play(peer, messages, speed=speed, t_end=messages[-1][0] + extra)


def test_reset_service_and_run_time_datum(ros):
    context, spinner = ros
    datum = Datum(29.3, 90.9, 3567.5)
    node, peer = start(context, spinner, use_sim_time=True, method="sr_ukf", latency_s=0.3)
    peer.wait_for_estimator(topics=("fix", "velocity"))
    _play_samples(peer, _straight_flight(T0, 3.0, datum))
    # every sample processed (under sim time the node also waits latency_s of wall time)
    wait_for(lambda: node.pipeline.initialized and node.pipeline.horizon > T0 + 3.0, 10.0,
             "the filter to start and process the segment")

    reset = peer.node.create_client(Trigger, "/estimator/reset")
    assert reset.wait_for_service(timeout_sec=10.0)
    future = reset.call_async(Trigger.Request())
    wait_for(future.done, 10.0, "the reset response")
    assert future.result().success and not node.pipeline.initialized
    assert node.pipeline.datum == datum  # kept

    set_params = peer.node.create_client(SetParameters, "/estimator/set_parameters")
    assert set_params.wait_for_service(timeout_sec=10.0)

    def set_datum(value):
        request = SetParameters.Request(parameters=[Parameter("datum", value=value).to_parameter_msg()])
        fut = set_params.call_async(request)
        wait_for(fut.done, 10.0, "set_parameters")
        return fut.result().results[0]

    bad = set_datum([95.0, 0.0, 0.0])
    assert not bad.successful and "datum" in bad.reason
    new = Datum(29.31, 90.9, 3567.5)  # 1.1 km further north
    assert set_datum([new.lat_deg, new.lon_deg, new.h_m]).successful
    assert node.pipeline.datum == new
    _play_samples(peer, _straight_flight(T0 + 4.0, 3.0, datum))
    # under sim time the node may still be working through the first segment's tail
    wait_for(lambda: pose_row(peer.poses[-1])[0] > T0 + 6.0, 10.0, "poses of the second segment")
    with peer.lock:
        last = peer.poses[-1]
    n, e, d = geodetic_to_ned(datum.lat_deg, datum.lon_deg, datum.h_m, new)  # old origin in the new frame
    t = pose_row(last)[0] - (T0 + 4.0)
    expected_n = float(n) + 100.0 * t
    assert abs(last.pose.pose.position.x - expected_n) < 15.0, (last.pose.pose.position.x, expected_n)
    assert node.pipeline.stats["initializations"] == 2


def _call(node, srv_type, name, request):
    client = node.create_client(srv_type, name)
    assert client.wait_for_service(timeout_sec=10.0), name
    future = client.call_async(request)
    wait_for(future.done, 10.0, f"the {name} response")
    return future.result()


def test_parameter_types_and_descriptors_over_the_parameter_services(ros):
    """What ``ros2 param describe / get / set`` see: every parameter statically typed as in the
    schema (datum a double array, also when empty), its description with the unit, its range,
    read-only except datum; a string for datum is refused in one line, integers are taken."""
    context, spinner = ros
    node, peer = start(context, spinner)
    names = list(SETTINGS)
    described = _call(peer.node, DescribeParameters, "/estimator/describe_parameters",
                      DescribeParameters.Request(names=names)).descriptors
    by_name = {d.name: d for d in described}
    assert list(by_name) == names
    for name, s in SETTINGS.items():
        d = by_name[name]
        assert d.type == ROS_TYPES[s.kind].value, name
        assert d.description == s.describe() and len(d.description) > 15, name
        assert d.read_only == (name != "datum") and not d.dynamic_typing, name
    assert by_name["datum"].type == ParameterType.PARAMETER_DOUBLE_ARRAY
    r = by_name["particles"].integer_range[0]
    assert (r.from_value, r.to_value) == (2, 100000)
    r = by_name["rate_hz"].floating_point_range[0]
    assert (r.from_value, r.to_value) == (0.0, 1000.0)
    assert "(0, 1000]" in by_name["rate_hz"].additional_constraints
    assert "asr_upf" in by_name["method"].additional_constraints and "[Hz]" in by_name["rate_hz"].description

    def get(name):
        (value,) = _call(peer.node, GetParameters, "/estimator/get_parameters",
                         GetParameters.Request(names=[name])).values
        return value

    datum = get("datum")
    assert datum.type == ParameterType.PARAMETER_DOUBLE_ARRAY and list(datum.double_array_value) == []
    assert get("frame_id").string_value == "map_ned"

    def set_parameter(name, value):
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        (result,) = _call(peer.node, SetParameters, "/estimator/set_parameters", request).results
        return result

    refused = set_parameter("datum", "29.3, 90.9, 3567.5")
    assert not refused.successful and "DOUBLE_ARRAY" in refused.reason and "\n" not in refused.reason
    refused = set_parameter("particles", 100)
    assert not refused.successful and "read-only" in refused.reason
    assert set_parameter("datum", [29, 90, 3000]).successful  # an integer array, as ros2 param set gives
    datum = get("datum")
    assert datum.type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert list(datum.double_array_value) == [29.0, 90.0, 3000.0]
    assert node.params.datum == [29.0, 90.0, 3000.0]


@pytest.mark.parametrize("name, value", [("particles", 1), ("method", "ekf"), ("rate_hz", 0.0),
                                         ("datum", [1.0, 2.0]), ("velocity_frame", "nwu"),
                                         ("model_file", "/nonexistent.yaml")])
def test_invalid_parameter_refused_naming_it(ros, name, value):
    context, _ = ros
    with pytest.raises(ValueError, match=name):
        EstimatorNode(context=context, parameter_overrides=[Parameter(name, value=value)])


def test_nothing_published_before_fix_and_velocity_then_ned_frames_and_pressure(ros):
    """Two fixes alone publish nothing (diagnostics say why; a third would give a velocity derived
    from the fixes); then velocity and IMU in NED axes and the height from FluidPressure (ISA,
    QNH parameter) give a pose that follows the truth."""
    from shepf_ros.estimation.samples import AltitudeSample, ImuSample
    from shepf_ros.io import messages as msgs

    types = msgs.MessageTypes.ros()
    context, spinner = ros
    datum = Datum(29.3, 90.9, 3567.5)
    qnh = 102000.0
    node, peer = start(context, spinner, use_sim_time=True, method="sr_ukf", latency_s=0.3,
                       velocity_frame="ned", imu_frame="ned", altitude_source="pressure", qnh_pa=qnh,
                       diagnostics_period_s=0.1)
    peer.velocity_frame = peer.imu_frame = "ned"
    peer.wait_for_estimator(topics=("fix", "velocity", "imu", "pressure"))
    fixes_only = [s for s in _straight_flight(T0, 1.0, datum) if isinstance(s, FixSample)]
    assert len(fixes_only) == 2
    _play_samples(peer, fixes_only, extra=1.0)
    wait_for(lambda: node.pipeline.stats["fix_waiting_for_velocity"] == len(fixes_only), 10.0, "the fixes")
    n_diag = len(peer.diags)
    wait_for(lambda: len(peer.diags) > n_diag, 10.0, "diagnostics")
    assert peer.poses == [] and peer.diags[-1].status[0].message.startswith("waiting for a valid fix")

    samples = _straight_flight(T0 + 3.0, 4.0, datum)
    messages = [(s.stamp, *peer.message(s)) for s in samples]
    for s in samples:
        if isinstance(s, VelocitySample):  # level flight at d = -2000 m: pressure of h0 + 2000 m
            alt = AltitudeSample(s.stamp + 0.05, datum.h_m + 2000.0)
            messages.append((alt.stamp, "pressure", msgs.altitude_to_pressure_msg(alt, types, qnh)))
            imu = ImuSample(s.stamp + 0.02, np.zeros(3))
            messages.append((imu.stamp, *peer.message(imu, rpy=(0.05, 0.02, 0.0))))
    messages.sort(key=lambda m: m[0])
    play(peer, messages, speed=10.0, t_end=messages[-1][0] + 1.0)
    wait_for(lambda: len(peer.poses) > 20, 10.0, "poses")
    assert node.pipeline.accepted["altitude"] > 30 and node.pipeline.accepted["imu"] > 30
    with peer.lock:
        row = pose_row(peer.poses[-1])
    t = row[0] - (T0 + 3.0)
    np.testing.assert_allclose(row[1:4], [100.0 * t, 0.0, -2000.0], atol=15.0)


def test_rcl_reads_the_packaged_parameter_file():
    """rcl's YAML parser accepts config/estimator.yaml and the node ends with the defaults."""
    context = rclpy.Context()
    path = str(EstimatorParams.default_yaml_path())
    rclpy.init(args=["estimator", "--ros-args", "--params-file", path], context=context)
    try:
        node = EstimatorNode(context=context)
        defaults = EstimatorParams()
        defaults.validate()
        assert node.params == defaults
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_node_warms_up_in_its_constructor(monkeypatch):
    """The first-call costs are paid when the node starts, not in the tick that starts the
    filter (importing the core no longer warms it up)."""
    from shepf_ros.ros import estimator_node

    calls = []
    monkeypatch.setattr(estimator_node, "warm_up", lambda: calls.append("warm_up") or 0.0)
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        overrides = [Parameter("model_file", value="base_turn")]
        node = EstimatorNode(context=context, parameter_overrides=overrides)
        assert calls == ["warm_up"]
        assert node.pipeline.initialized is False  # nothing else has stepped a filter yet
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
