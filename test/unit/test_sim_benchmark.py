"""Tests of the benchmark's regimes, runner, tables and the shepf-bench CLI (smoke run)."""
import json
import math

import numpy as np
import pytest

from shepf_ros.core.model_file import load_model
from shepf_ros.estimation.samples import ImuSample
from shepf_ros.sim import benchmark, runner, tables
from shepf_ros.sim.regimes import PAPER_Q0, PAPER_R0, regime_model, sim_config
from shepf_ros.sim.simulator import SimConfig, simulate_flight


@pytest.fixture(scope="module")
def short_flight():
    # scaled(0.3): a 200 s flight; scaled(0.1) would turn at 12 deg/s with 0.5 s roll-ins, a
    # drone rather than the airliner base_turn.yaml models (its turn-rate random walk lags)
    return simulate_flight(SimConfig().scaled(0.3), seed=4)


def test_regime_models_hand_computed():
    base = load_model()
    cfg = SimConfig()
    m = regime_model("matched", base, cfg)
    assert m.R0 == pytest.approx([9.0, 9.0, 25.0, 4.0])
    assert m.velocity_var == pytest.approx([0.01] * 3)
    assert m.acceleration_var == pytest.approx(0.05**2 + 0.01**2)
    lay = base.layout
    assert m.P0[lay.indices_of(("bv_n", "bv_e", "bv_d"))] == pytest.approx([0.05**2] * 3)
    assert m.P0[lay.index("b_baro")] <= 1e-9  # the simulated baro is unbiased and the filters know it
    assert m.process.velocity_bias == 0.0 and m.process.baro_bias == 0.0
    mis = regime_model("misspecified", base, cfg, q_scale=10.0, r_scale=0.1)
    assert mis.velocity_var == pytest.approx(PAPER_Q0[:3] * 10.0 / 0.1**2)  # 1 m^2 per 0.1 s step = 10 m/s
    assert mis.process.heading_hold == pytest.approx(PAPER_Q0[3] * 10.0 / 0.1)
    assert mis.process.turning == pytest.approx(PAPER_Q0[3] * 10.0 / 0.1)
    assert mis.R0 == pytest.approx(PAPER_R0 * 0.1)
    surv = regime_model("surveillance", base, sim_config("surveillance"))
    assert surv.R0 == pytest.approx([100.0, 100.0, 100.0, 64.0])
    assert surv.P0[lay.index("b_baro")] == pytest.approx(100.0**2)  # the 60 m bias is unknown to them
    with pytest.raises(ValueError, match="regime"):
        regime_model("optimistic", base, cfg)


def test_sweep_points_cover_each_scale_alone_and_together():
    pts = benchmark.sweep_points()
    assert pts[0] == ("Q0, R0", 1.0, 1.0)
    scales = {(q, r) for _, q, r in pts[1:]}
    for s in benchmark.SWEEP_SCALES:
        assert {(s, 1.0), (1.0, s), (s, s)} <= scales
    assert len(pts) == 1 + 3 * len(benchmark.SWEEP_SCALES)


def test_raw_conversion_error_is_the_fix_noise():
    f = simulate_flight(seed=9)
    model = load_model()
    trace = runner.run_raw(f, model.projection)
    assert trace.t.tolist() == [s.stamp for s in f.fixes]
    s = runner.score(trace, f, model.projection, None, conv_threshold_m=15.0, conv_hold_s=10.0)
    tol = 4 / math.sqrt(2 * len(f.fixes))
    assert np.sqrt(s["mse"][:3]) == pytest.approx([3.0, 3.0, 5.0], rel=tol + 0.02)
    assert math.sqrt(s["mse"][3]) < 0.3  # azimuth from the velocity sample, deg
    assert math.isnan(s["mode_episodes"])


def test_runner_gives_one_estimate_per_stamp(short_flight):
    model = regime_model("matched", load_model(), short_flight.config)
    trace = runner.run_estimator(short_flight, model, "sr_ukf", 0, 0)
    measured = sorted({s.stamp for s in short_flight.samples() if not isinstance(s, ImuSample)})
    measured = measured[measured.index(trace.t[0]):]
    # one step per distinct measurement stamp after the start, and time-update-only steps on
    # the 10 Hz grid only inside gaps longer than a period
    t = trace.t.tolist()
    assert set(measured) <= set(t) and len(set(t)) == len(t)
    extra = np.array(sorted(set(t) - set(measured)))
    assert np.allclose(extra * 10.0, np.round(extra * 10.0), atol=1e-6)
    assert np.diff(trace.t).max() <= 0.1 + 1e-6
    assert trace.alpha.shape == (trace.t.size, 4)
    assert np.allclose(trace.alpha.sum(axis=1), 1.0)
    assert np.isfinite(trace.x).all() and trace.restarts == 0


def test_score_of_a_known_error(short_flight):
    """A trace equal to the truth plus a constant 2 m north error: RMSE 2 m, NEES 4 / var."""
    t = np.arange(1.0, 40.0, 0.1)
    x = short_flight.truth_at(t)
    x[:, 0] += 2.0
    P = np.broadcast_to(np.eye(4), (t.size, 4, 4)).copy()
    trace = runner.Trace(t, x, P=P, wall_s=1.0, steps=t.size)
    s = runner.score(trace, short_flight, "tangent_plane", None, 15.0, 10.0)
    assert s["mse"][:3] == pytest.approx([4.0, 0.0, 0.0], abs=1e-9)
    assert s["nees"] == pytest.approx(4.0)
    assert not s["divergent"] and s["max_error_m"] == pytest.approx(2.0)
    x[5, 1] += 60.0
    assert runner.score(runner.Trace(t, x, P=P), short_flight, "tangent_plane", None, 15.0, 10.0)["divergent"]


def test_aggregate_pools_mse_and_ratios():
    def sc(mse, **kw):
        base = {"mse": mse, "mse_settled": mse, "mse_turns": mse, "nees": 3.0, "nis": 1.0,
                "divergent": False, "max_error_m": 1.0, "mode_wrong_fraction": 0.1, "mode_episodes": 1,
                "delays_s": [1.0, 2.0, 3.0], "ms_per_step": 1.0, "restarts": 0, "convergence_s": 1.0}
        return {**base, **kw}
    runs = [{"regime": "matched", "point": None, "scores": {"X": sc([1.0, 4.0, 9.0, 16.0]),
                                                             "limit: filter": sc([1.0, 1.0, 1.0, 1.0])}},
            {"regime": "matched", "point": None, "scores": {"X": sc([3.0, 4.0, 9.0, 0.0], divergent=True),
                                                             "limit: filter": sc([1.0, 1.0, 1.0, 1.0])}},
            {"regime": "matched", "point": None, "scores": {"X": {"failed": "FloatingPointError: boom"},
                                                             "limit: filter": sc([1.0, 1.0, 1.0, 1.0])}}]
    a = tables.aggregate(runs)["X"]
    assert a["rmse"] == pytest.approx([math.sqrt(2.0), 2.0, 3.0, math.sqrt(8.0)])
    assert a["failed"] == 1 and a["runs"] == 2 and a["divergent"] == 1
    text, aggs = tables.report("# t", runs)
    assert "| X | 1.41 | 2.00 | 3.00 |" in text and "1.41 / 2.00 / 3.00" in text  # ratios to the limit


def test_smoke_run_and_tabulate(tmp_path, capsys):
    argv = ["--runs", "1", "--particles", "20", "--out", str(tmp_path), "--duration-scale", "0.15",
            "--regime", "matched", "--workers", "1"]
    assert benchmark.main(argv) == 0
    doc = json.loads((tmp_path / "results.json").read_text())
    agg = doc["aggregate"]["matched"]
    labels = ["raw fix", "SR-UKF", "SR-UKF + smoother", "ASR-UKF", "IMM-UKF", "ASR-UPF-20",
              "ASR-UPF-20 + smoother", "limit: filter", "limit: smoother"]
    assert sorted(agg) == sorted(labels)
    for label in labels:
        assert agg[label]["runs"] == 1 and agg[label]["failed"] == 0, label
        assert all(v is not None and math.isfinite(v) for v in agg[label]["rmse"])
    out = capsys.readouterr().out
    assert "## matched (1 runs)" in out and "limit: smoother" in out
    assert "ratios to limit: smoother" in out and "within 1 s" in out
    assert benchmark.main(["--tabulate", str(tmp_path / "runs.jsonl"), "--out", str(tmp_path / "tab")]) == 0
    again = json.loads((tmp_path / "tab" / "results.json").read_text())
    for label in labels:
        assert again["aggregate"]["matched"][label]["rmse"] == pytest.approx(agg[label]["rmse"])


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
    assert "--sweep" in capsys.readouterr().out
