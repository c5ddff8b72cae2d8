"""shepf-replay on the embedded recording and on a .tlog: outputs, accuracy, equality with the
offline pipeline, Ctrl-C."""
from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from shepf_ros.core.model_file import load_model
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.pipeline import EstimationPipeline
from shepf_ros.io import convert
from shepf_ros.io.bag import BagReader, jazzy_typestore, stamp_to_ns
from shepf_ros.io.replay import cli, outputs, sources
from shepf_ros.sim import record
from shepf_ros.sim.simulator import SimConfig, simulate_flight

OUTPUT_TYPES = {"/shepf/pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
                "/shepf/mode_probabilities": "std_msgs/msg/Float64MultiArray",
                "/shepf/mode": "std_msgs/msg/String", "/shepf/odometry": "nav_msgs/msg/Odometry"}


def _csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def _bag_samples(path):
    """The recording's input samples, decoded by the node's converters (default ENU frames)."""
    conv = {"/fix": convert.navsatfix_to_sample, "/altitude": convert.point_altitude_to_sample,
            "/velocity": convert.twist_to_sample, "/imu": convert.imu_to_sample}
    with BagReader(path) as r:
        return [conv[m.topic](m.msg) for m in r.messages(list(conv))]


@pytest.mark.xdist_group("demo_run")
def test_embedded_recording_accuracy(demo_run):
    """SR-UKF on the embedded flight (fixes 3 m / 5 m 1-sigma, baro 2 m): the fused estimate must
    be no worse than twice the raw fix noise in every axis, psi within 6 deg, modes mostly right."""
    status, out, s = demo_run
    assert status == 0
    m = s["truth"]
    assert m["compared"] > 7000
    assert m["rmse_n_m"] < 6.0 and m["rmse_e_m"] < 6.0 and m["rmse_d_m"] < 10.0
    assert m["rmse_psi_deg"] < 6.0
    assert m["mode_accuracy"] > 0.9
    assert s["rejected"].get("fix_no_fix", 0) == 0 and s["initializations"] == 1
    assert s["speedup"] > 1.0
    assert (out / "track.png").stat().st_size > 10_000


@pytest.mark.xdist_group("demo_run")
def test_embedded_recording_within_the_benchmark_numbers(demo_run):
    """The benchmark's runner (sim.runner: the samples straight from the simulator, no bag, no
    ROS messages) on the same flight (the recording is shepf-sim --seed 0) with the same method
    and the model file's noise: the replay is within 25 % + 1 m (1 deg)."""
    from shepf_ros.sim import runner

    _, _, s = demo_run
    flight = simulate_flight(SimConfig(), seed=0)
    with BagReader(sources.embedded_recording()) as r:  # it is this very flight
        first = next(iter(r.messages(["/fix"]))).msg
    assert (first.latitude, first.longitude) == (flight.fixes[0].lat_deg, flight.fixes[0].lon_deg)
    model = load_model()
    trace = runner.run_estimator(flight, model, "sr_ukf", 0, 0)
    bench = np.sqrt(runner.score(trace, flight, model.projection, model, 50.0, 10.0)["mse"])  # m, m, m, deg
    got = [s["truth"][k] for k in ("rmse_n_m", "rmse_e_m", "rmse_d_m", "rmse_psi_deg")]
    for value, ref in zip(got, bench, strict=True):
        assert value <= 1.25 * ref + 1.0, (got, bench)


@pytest.mark.xdist_group("demo_run")
def test_replay_equals_offline_pipeline(demo_run):
    """Same parameters, same samples: replay's estimates equal EstimationPipeline.run's."""
    _, out, _ = demo_run
    params = EstimatorParams.from_yaml(EstimatorParams.default_yaml_path())
    params.method = "sr_ukf"
    # the embedded recording replays with its procedure's model (base_turn), not the general one
    estimates = EstimationPipeline(params, model=load_model("base_turn")).run(
        _bag_samples(sources.embedded_recording()))
    rows = _csv(out / "estimates.csv")
    assert len(rows) == len(estimates)
    got = np.array([[float(r["t_s"]), float(r["n_m"]), float(r["e_m"]), float(r["d_m"])] for r in rows])
    want = np.array([[e.t, *e.x[:3]] for e in estimates])
    np.testing.assert_allclose(got, want, atol=1e-3)  # the CSV has 4 decimals
    assert [r["map_mode"] for r in rows] == [e.map_mode_name for e in estimates]


@pytest.mark.xdist_group("demo_run")
def test_output_bag_topics_types_counts_stamps(demo_run):
    _, out, s = demo_run
    with AnyReader([out / "bag"], default_typestore=jazzy_typestore()) as r:
        info = {c.topic: (c.msgtype, c.msgcount) for c in r.connections}
        stamps = {t: [] for t in OUTPUT_TYPES}
        labels = set()
        for c, _, raw in r.messages(connections=[c for c in r.connections if c.topic in OUTPUT_TYPES]):
            msg = r.deserialize(raw, c.msgtype)
            if c.topic == "/shepf/mode_probabilities":
                labels.add(msg.layout.dim[0].label)
                assert math.isclose(float(np.sum(msg.data)), 1.0, abs_tol=1e-9)
                stamps[c.topic].append(len(stamps[c.topic]))
            elif c.topic == "/shepf/mode":
                stamps[c.topic].append(len(stamps[c.topic]))
            else:
                assert msg.header.frame_id == "map_ned"
                stamps[c.topic].append(stamp_to_ns(msg.header.stamp))
    for topic, msgtype in OUTPUT_TYPES.items():
        assert info[topic] == (msgtype, s["estimates"])
    for topic in ("/shepf/pose", "/shepf/odometry"):
        assert np.all(np.diff(stamps[topic]) >= 0)  # a fix and an altitude may share a stamp
        assert np.mean(np.diff(stamps[topic]) > 0) > 0.9
    assert labels == {"HH_CH,TN_CH,HH_DT,TN_DT"}
    with BagReader(sources.embedded_recording()) as r:
        for topic, t in r.topics.items():  # every input topic copied, type and count kept
            assert info[topic] == (t.msgtype, t.count)


def test_asr_upf_replay_matches_offline_run(tmp_path):
    """The particle filter through the replay gives the offline pipeline's numbers exactly
    (same seed, same samples), on a short simulated flight."""
    flight = simulate_flight(SimConfig().scaled(0.2), seed=5)
    bag = tmp_path / "sim"
    record.write_rosbag(flight, bag, truth_rate_hz=10.0)
    out = tmp_path / "out"
    assert cli.main([str(bag), "--out", str(out), "--particles", "40", "--seed", "7",
                        "--no-progress", "--no-plot"]) == 0
    s = json.loads((out / "summary.json").read_text())
    params = EstimatorParams.from_yaml(EstimatorParams.default_yaml_path())
    params.particles, params.seed = 40, 7
    estimates = EstimationPipeline(params).run(_bag_samples(bag))
    truth = flight.x_in(load_model().projection)  # the estimator's frame
    ref = outputs.truth_metrics([e.t for e in estimates], [e.x for e in estimates],
                               [e.map_mode for e in estimates], estimates[0].mode_names,
                               record.DEFAULT_START_TIME + flight.t, truth, [], [])
    for key in ("rmse_n_m", "rmse_e_m", "rmse_d_m", "rmse_psi_deg"):
        assert s["truth"][key] == pytest.approx(ref[key], abs=1e-4)
    assert s["particles"] == 40 and s["method"] == "asr_upf"


def test_smooth_writes_smoothed_topics_columns_and_beats_the_filter(tmp_path, capsys):
    """--smooth on a short simulated flight: one smoothed pose (map_ned) and one set of smoothed
    mode probabilities per estimate at its stamp, smoothed_* columns beside the filter's (which
    stay the run without --smooth's), a smoothed RMSE below the filtered one, peak memory
    printed."""
    flight = simulate_flight(SimConfig().scaled(0.2), seed=8)
    bag = tmp_path / "sim"
    record.write_rosbag(flight, bag, truth_rate_hz=10.0)
    base = [str(bag), "--method", "sr_ukf", "--no-progress", "--no-plot", "--model", "base_turn"]
    assert cli.main([*base, "--out", str(tmp_path / "plain")]) == 0
    assert cli.main([*base, "--out", str(tmp_path / "out"), "--smooth"]) == 0
    assert "peak memory" in capsys.readouterr().out
    out = tmp_path / "out"
    s = json.loads((out / "summary.json").read_text())
    rows, plain = _csv(out / "estimates.csv"), _csv(tmp_path / "plain" / "estimates.csv")
    assert len(rows) == len(plain) == s["estimates"] == s["smoothing"]["estimates"]
    for r, p in zip(rows, plain, strict=True):
        assert {k: r[k] for k in p} == p  # the filter's columns as without --smooth
    assert abs(sum(float(rows[5][k]) for k in rows[5] if k.startswith("smoothed_p_")) - 1.0) < 1e-5
    with AnyReader([out / "bag"], default_typestore=jazzy_typestore()) as r:
        info = {c.topic: (c.msgtype, c.msgcount) for c in r.connections}
        conns = [c for c in r.connections if c.topic == "/shepf/smoothed_pose"]
        poses = [(ts, r.deserialize(raw, c.msgtype)) for c, ts, raw in r.messages(connections=conns)]
    assert info["/shepf/smoothed_pose"] == ("geometry_msgs/msg/PoseWithCovarianceStamped", len(rows))
    assert info["/shepf/smoothed_mode_probabilities"] == ("std_msgs/msg/Float64MultiArray", len(rows))
    assert all(m.header.frame_id == "map_ned" and abs(stamp_to_ns(m.header.stamp) - ts) <= 1000
               for ts, m in poses)  # the header stamp from a float, as /shepf/pose
    np.testing.assert_allclose([stamp_to_ns(m.header.stamp) * 1e-9 for _, m in poses],
                               [float(r["t_s"]) for r in rows], atol=1e-6)
    np.testing.assert_allclose([m.pose.pose.position.x for _, m in poses],
                               [float(r["smoothed_n_m"]) for r in rows], atol=1e-4)
    sm = s["smoothing"]["truth"]
    for axis in "ned":
        assert sm[f"rmse_{axis}_m"] < 0.8 * s["truth"][f"rmse_{axis}_m"], (sm, s["truth"])
    assert 0 < s["smoothing"]["peak_memory_mb"] < 2000 and s["smoothing"]["stored_mb"] > 0


def test_tlog_replay_tracks_truth(tmp_path, capsys):
    """A pymavlink-written .tlog of a simulated flight through shepf-replay (MAVLink mapping,
    boot time -> log time) tracks the truth as well as the bag does (same 2x-fix-noise bound)."""
    flight = simulate_flight(SimConfig().scaled(0.2), seed=6)
    tlog = tmp_path / "flight.tlog"
    record.write_tlog(flight, tlog)
    out = tmp_path / "out"
    argv = [str(tlog), "--out", str(out), "--method", "sr_ukf", "--no-progress", "--no-plot",
            "--format", "mcap", "--model", "base_turn"]  # the simulated flight's procedure and datum
    assert cli.main(argv) == 0
    assert len(list((out / "bag").glob("*.mcap"))) == 1
    assert "MAVLink telemetry log" in capsys.readouterr().out
    rows = _csv(out / "estimates.csv")
    t = np.array([float(r["t_s"]) for r in rows]) - record.DEFAULT_START_TIME
    x = np.array([[float(r["n_m"]), float(r["e_m"]), float(r["d_m"])] for r in rows])
    truth = flight.truth_at(t, projection=load_model().projection)
    rmse = np.sqrt(np.mean((x - truth[:, :3]) ** 2, axis=0))
    assert rmse[0] < 6.0 and rmse[1] < 6.0 and rmse[2] < 10.0
    with BagReader(out / "bag") as r:  # the mapped inputs are in the output bag as node inputs
        assert r.topics["/fix"].count == len(flight.fixes)
        assert r.topics["/imu"].msgtype == "sensor_msgs/msg/Imu"


def test_ctrl_c_leaves_closed_valid_outputs(tmp_path, monkeypatch, capsys):
    original = sources.BagSource.events

    def interrupted(self):
        for k, ev in enumerate(original(self)):
            if k == 6000:
                raise KeyboardInterrupt
            yield ev

    monkeypatch.setattr(sources.BagSource, "events", interrupted)
    out = tmp_path / "out"
    assert cli.main(["--out", str(out), "--method", "sr_ukf", "--no-progress"]) == 130
    assert "interrupted" in capsys.readouterr().out
    rows = _csv(out / "estimates.csv")
    with AnyReader([out / "bag"], default_typestore=jazzy_typestore()) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        n = sum(1 for _ in r.messages())
    assert 0 < len(rows) == counts["/shepf/pose"]
    assert n == sum(counts.values())
    assert json.loads((out / "summary.json").read_text())["interrupted"] is True


def test_replaying_a_replay_regenerates_the_estimates(tmp_path, capsys):
    """A replay's output bag is a valid input; its old /shepf/* topics are not mixed in."""
    flight = simulate_flight(SimConfig().scaled(0.2), seed=8)
    bag = tmp_path / "sim"
    record.write_rosbag(flight, bag, duration_s=30.0)
    first, second = tmp_path / "r1", tmp_path / "r2"
    argv = ["--method", "sr_ukf", "--no-progress", "--no-plot"]
    assert cli.main([str(bag), "--out", str(first), *argv]) == 0
    assert cli.main([str(first / "bag"), "--out", str(second), *argv]) == 0
    assert "/shepf/pose of the input not copied" in capsys.readouterr().out
    a = _csv(first / "estimates.csv")
    b = _csv(second / "estimates.csv")
    assert a == b
    with BagReader(second / "bag") as r:
        assert r.topics["/shepf/pose"].count == len(b)
