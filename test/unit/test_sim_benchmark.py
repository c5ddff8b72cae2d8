"""Tests of the noise regimes, the estimator runner and the shepf-bench CLI (smoke run)."""
import json
import math

import numpy as np
import pytest

from shepf_ros.core.model_file import load_model
from shepf_ros.sim import benchmark, runner, tables
from shepf_ros.sim.regimes import filter_noise, matched_noise
from shepf_ros.sim.simulator import SimConfig, simulate_flight


def test_matched_noise_hand_computed():
    cfg = SimConfig(velocity_sigma_mps=0.1, velocity_bias_sigma_mps=0.0, imu_sigma_mps2=0.05,
                    imu_bias_sigma_mps2=0.0, outbound_speed_mps=115.0, inbound_speed_mps=100.0,
                    turn_rate_deg_s=1.2, fix_sigma_h_m=3.0, fix_sigma_v_m=5.0, baro_sigma_m=2.0)
    noise = matched_noise(cfg, dt_nominal=0.1)
    w = math.radians(1.2)
    q_psi = 0.01 * (0.05**2 + w**2 * 0.1**2) / 100.0**2
    assert noise.Q0 == pytest.approx([1e-4, 1e-4, 1e-4, q_psi], rel=1e-12)
    assert noise.R0 == pytest.approx([9.0, 9.0, 25.0, 4.0])
    mis = filter_noise("misspecified", cfg, 0.1)
    assert mis.Q0 is None and mis.R0 is None
    with pytest.raises(ValueError, match="regime"):
        filter_noise("optimistic", cfg, 0.1)


@pytest.fixture(scope="module")
def short_flight():
    return simulate_flight(SimConfig().scaled(0.1), seed=4)


def test_raw_conversion_error_is_the_fix_noise():
    f = simulate_flight(seed=9)
    model = load_model()
    trace = runner.run_raw(f, model.projection)
    assert trace.t.tolist() == [s.stamp for s in f.fixes]
    s = runner.score(trace, f, model.projection, conv_threshold_m=15.0, conv_hold_s=10.0)
    tol = 4 / math.sqrt(2 * len(f.fixes))
    assert s["rmse"][:3] == pytest.approx([3.0, 3.0, 5.0], rel=tol + 0.02)
    # azimuth from the velocity sample: error ~ velocity noise / ground speed, well under a degree
    assert s["rmse"][3] < 0.3
    assert math.isnan(s["mode_episodes"])


def test_runner_steps_every_stamp(short_flight):
    model = load_model()
    noise = filter_noise("misspecified", short_flight.config, model.dt_nominal)
    trace = runner.run_estimator(short_flight, model, "sr_ukf", 1, 0, noise)
    stamps = sorted({s.stamp for s in short_flight.samples()} - {0.0})
    fix_t = {s.stamp for s in short_flight.fixes}
    both = [t for t in stamps if t in fix_t and t in {a.stamp for a in short_flight.altitudes}]
    assert trace.t.tolist() == stamps
    assert trace.steps == len(stamps) + len(both)
    assert trace.alpha.shape == (len(stamps), 4)
    assert np.allclose(trace.alpha.sum(axis=1), 1.0)
    assert np.isfinite(trace.x).all()


def test_smoke_run_writes_results_and_figures(tmp_path, capsys):
    argv = ["--runs", "2", "--particles", "50", "--out", str(tmp_path), "--duration-scale", "0.1"]
    rc = benchmark.main(argv)
    assert rc == 0
    doc = json.loads((tmp_path / "results.json").read_text())
    labels = ["raw fix", "SR-UKF", "ASR-UKF", "IMM-UKF", "ASR-UPF-50"]
    for regime in ("matched", "misspecified"):
        agg = doc["aggregate"][regime]
        assert sorted(agg) == sorted(labels)
        for label in labels:
            a = agg[label]
            assert a["runs"] == 2 and a["failed"] == 0, (regime, label)
            assert len(a["rmse"]) == 4 and all(v is not None and math.isfinite(v) for v in a["rmse"])
            assert a["ms_per_step"] is not None and a["ms_per_step"] > 0
            if label != "raw fix":
                assert a["mode_episodes"] is not None and a["mode_wrong_fraction"] is not None
        assert len(doc["runs"][regime]) == 2
        assert doc["runs"][regime][0]["seed"] == 0 and doc["runs"][regime][1]["seed"] == 1
    assert doc["config"]["runs"] == 2 and doc["versions"]["numpy"] == np.__version__
    assert len(doc["figures"]) == 10
    for name in doc["figures"]:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (tmp_path / "table.md").read_text()
    assert "ratio ASR-UPF-50 / SR-UKF" in table and "paper (ASR-UPF-300 / SR-UKF) | 0.330" in table
    assert "regime: matched" in capsys.readouterr().out
    # re-tabulating the streamed runs gives the same aggregate as the finished benchmark
    assert len((tmp_path / "runs.jsonl").read_text().splitlines()) == 4
    assert benchmark.main(["--tabulate", str(tmp_path / "runs.jsonl"), "--out", str(tmp_path / "tab")]) == 0
    again = json.loads((tmp_path / "tab" / "results.json").read_text())
    for regime in ("matched", "misspecified"):
        for label in labels:
            expected = doc["aggregate"][regime][label]["rmse"]
            assert again["aggregate"][regime][label]["rmse"] == pytest.approx(expected)


def test_same_data_for_every_method_and_regime(short_flight):
    """Both regimes of run r fly seed S + r; the jobs differ only in the regime."""
    job = {"regime": "matched", "run": 0, "seed": 4, "sim_config": SimConfig().scaled(0.1),
           "model_path": None, "projection": "model", "particles": [], "conv_threshold": 15.0,
           "conv_hold": 10.0, "keep_example": False}
    a = benchmark.run_unit(job)
    b = benchmark.run_unit({**job, "regime": "misspecified"})
    assert a["switch_times"] == b["switch_times"] == short_flight.switch_times.tolist()
    assert a["scores"]["raw fix"]["rmse"] == b["scores"]["raw fix"]["rmse"]  # same fixes
    assert a["scores"]["SR-UKF"]["rmse"] != b["scores"]["SR-UKF"]["rmse"]  # different filter noise


def test_aggregate_pools_mse():
    runs = [{"scores": {"X": {"mse": [1.0, 4.0, 9.0, 16.0], "mode_episodes": 1, "mode_wrong_fraction": 0.1,
                              "delays_s": [1.0, None, 3.0], "convergence_s": 2.0, "ms_per_step": 1.0,
                              "fallbacks": 0}}},
            {"scores": {"X": {"mse": [3.0, 4.0, 9.0, 0.0], "mode_episodes": 3, "mode_wrong_fraction": 0.3,
                              "delays_s": [2.0, 4.0, math.nan], "convergence_s": math.nan, "ms_per_step": 3.0,
                              "fallbacks": 2}}},
            {"scores": {"X": {"failed": "FloatingPointError: boom"}}}]
    a = tables.aggregate(runs, ["X"])["X"]
    assert a["rmse"] == pytest.approx([math.sqrt(2.0), 2.0, 3.0, math.sqrt(8.0)])
    assert a["mode_episodes"] == 2.0 and a["delay_s"] == pytest.approx(2.5)
    assert a["missed_switches"] == 2 and a["converged"] == 1 and a["convergence_s"] == 2.0
    assert a["failed"] == 1 and a["runs"] == 2


@pytest.mark.parametrize("argv, message", [
    (["--particles", "1"], "particle"),
    (["--particles", "a,b"], "integers"),
    (["--runs", "0"], "must be > 0"),
    (["--regime", "wild"], "invalid choice"),
    (["--duration-scale", "2"], "duration-scale"),
    (["--model", "/nonexistent/model.yaml"], "cannot read"),
    (["--tabulate", "/nonexistent/runs.jsonl"], "--tabulate"),
])
def test_cli_errors_are_one_line(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        benchmark.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_help(capsys):
    with pytest.raises(SystemExit) as exc:
        benchmark.main(["--help"])
    assert exc.value.code == 0
    assert "--quick" in capsys.readouterr().out
