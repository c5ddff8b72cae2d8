"""The estimator interface (core.estimators): every method runs, runs reproducibly, rejects bad
input without touching its state, and a gated outlier is as if it had never come.

Oracles: finiteness and the shape of a probability / covariance; a twin estimator (same model,
same seed) that never sees the bad input or the outlier.
"""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from core_helpers import flight, run_estimator, ticks

from shepf_ros.core.estimators import METHODS, make_estimator
from shepf_ros.core.model_file import load_model
from shepf_ros.core.types import Measurement


def gate_for(est, t, u):
    """The outlier gate in this core's convention, found by asking a copy of ``est``: a
    chi-square threshold on the NIS (30; older API, any value > 0), or a probability of
    rejecting a consistent measurement (1e-6; newer API, values in (0, 1) only). Either way a
    1 km outlier is far beyond it and a consistent fix well inside it."""
    try:
        copy.deepcopy(est).step(t, u, None, gate=30.0)
        return 30.0
    except ValueError:
        return 1e-6


@pytest.mark.parametrize("model_name", ["base_turn", "base_turn_paper"])
@pytest.mark.parametrize("method", METHODS)
def test_every_method_runs_with_finite_output(method, model_name):
    model = load_model(model_name)
    est = make_estimator(model, method, particles=8, seed=0)
    out = run_estimator(est, flight(0.5, 0), t_end=10.0)
    assert len(out) >= 90
    n = model.layout.dim
    for e in out:
        assert e.x.shape == (n,) and e.P.shape == (n, n)
        assert np.isfinite(e.x).all() and np.isfinite(e.P).all()
        np.testing.assert_allclose(e.P, e.P.T, atol=1e-9 * np.abs(e.P).max())
        assert np.linalg.eigvalsh(e.P).min() > 0
        assert abs(e.mode_probabilities.sum() - 1.0) < 1e-12 and (e.mode_probabilities >= 0).all()
        assert 0.0 <= e.psi < 2 * np.pi
    truth = flight(0.5, 0).truth_at([out[-1].t], model.projection)[0]
    assert np.linalg.norm(out[-1].x[:3] - truth[:3]) < 30.0  # it tracks the aircraft


def _snapshot(est):
    return est.state, est.last, est.rng.bit_generator.state


def _near_wpt1(est, seed_flight=0):
    fl = flight(0.5, seed_flight)
    ts = fl.switch_times[0]
    return run_estimator(est, fl, t_start=ts - 8.0, t_end=ts + 8.0)


@pytest.mark.parametrize("resampling", ["optimal", "systematic"])
def test_same_seed_gives_bit_identical_output(resampling):
    """Around WPT1 with a small budget, so that the histories are selected (random) often."""
    runs = []
    for _ in range(2):
        est = make_estimator(load_model(), "asr_upf", particles=4, seed=123, resampling=resampling)
        runs.append(_near_wpt1(est))
    a, b = runs
    assert max(e.diagnostics["particles"] for e in a) == 4  # the budget binds: selection ran
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.x, y.x) and np.array_equal(x.P, y.P)
        assert np.array_equal(x.mode_probabilities, y.mode_probabilities)
        assert x.diagnostics["n_eff"] == y.diagnostics["n_eff"]


def _bad_calls(t, u, y):
    fix = Measurement.fix(y.lat_deg, y.lon_deg, y.h_m)
    return {
        "u NaN": (t + 0.1, np.r_[u[:5], np.nan], None),
        "u inf": (t + 0.1, np.r_[np.inf, u[1:]], None),
        "u wrong shape": (t + 0.1, u[:5], None),
        "u 2-D": (t + 0.1, u[None], None),
        "t NaN": (math.nan, u, None),
        "t inf": (math.inf, u, None),
        "time backwards": (t - 0.1, u, None),
        "lat 999": (t + 0.1, u, Measurement.fix(999.0, y.lon_deg, y.h_m)),
        "lon 999": (t + 0.1, u, Measurement.fix(y.lat_deg, 999.0, y.h_m)),
        "lat NaN, lon set": (t + 0.1, u, Measurement(math.nan, y.lon_deg, y.h_m)),
        "h inf": (t + 0.1, u, Measurement.fix(y.lat_deg, y.lon_deg, math.inf)),
        "baro inf": (t + 0.1, u, Measurement.baro(math.inf)),
        "fix variance 0": (t + 0.1, u, Measurement.fix(y.lat_deg, y.lon_deg, y.h_m, [0.0, 4.0, 9.0])),
        "fix variance < 0": (t + 0.1, u, Measurement.fix(y.lat_deg, y.lon_deg, y.h_m, [4.0, -1.0, 9.0])),
        "fix variance inf": (t + 0.1, u, Measurement.fix(y.lat_deg, y.lon_deg, y.h_m, [4.0, 4.0, np.inf])),
        "fix variance shape": (t + 0.1, u, Measurement.fix(y.lat_deg, y.lon_deg, y.h_m, [4.0, 4.0])),
        "baro variance 0": (t + 0.1, u, Measurement.baro(5000.0, 0.0)),
        "baro variance < 0": (t + 0.1, u, Measurement.baro(5000.0, -2.0)),
        "velocity NaN": (t + 0.1, u, fix.merge(Measurement.track([np.nan, 1.0, 0.0]))),
        "velocity shape": (t + 0.1, u, fix.merge(Measurement.track([1.0, 0.0]))),
        "empty measurement": (t + 0.1, u, Measurement()),
        "not a measurement": (t + 0.1, u, (y.lat_deg, y.lon_deg)),
        "gate 0": (t + 0.1, u, fix, 0.0),
    }


@pytest.mark.parametrize("method", ["asr_upf", "asr_ukf"])
def test_bad_input_raises_and_leaves_the_state_untouched(method):
    fl = flight(0.5, 0)
    est = make_estimator(load_model(), method, particles=8, seed=5)
    twin = make_estimator(load_model(), method, particles=8, seed=5)
    for e in (est, twin):
        run_estimator(e, fl, t_end=5.0)
    t, u = est.t, np.array([60.0, 80.0, 3.0, 0.0, 0.0, 0.0])
    y = Measurement.fix(29.29, 90.91, 5000.0)
    before = _snapshot(est)
    for name, call in _bad_calls(t, u, y).items():
        with pytest.raises(ValueError):
            est.step(*call[:3], gate=call[3] if len(call) > 3 else None)
        after = _snapshot(est)
        assert after[0] is before[0] and after[1] is before[1], f"{name}: state replaced"
        assert after[2] == before[2], f"{name}: random stream advanced"
    # and the estimator continues exactly as the twin that never saw the bad input
    a = est.step(t + 0.1, u, y)
    b = twin.step(t + 0.1, u, y)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.P, b.P)


def _run_replacing_fix(method, replace, k_fix=15, t_end=22.0):
    """Gated steps of ``flight(0.5, 0)`` whose ``k_fix``-th fix measurement is ``replace(y)``
    (None: no measurement at that step). Returns (every estimate, the replaced step's)."""
    est = make_estimator(load_model(), method, particles=8, seed=2)
    outs, u_prev, k, gate, replaced = [], None, 0, None, None
    for t, u, y in ticks(flight(0.5, 0)):
        if t > t_end:
            break
        if not est.initialized:
            if u is not None and y is not None and y.has_fix:
                est.initialize_from_fix(t, y, u)
                u_prev = u
            continue
        this = False
        if y is not None and y.has_fix:
            k += 1
            if k == k_fix:
                y, this = replace(y), True
        gate = gate_for(est, t, u_prev) if gate is None else gate
        e = est.step(t, u_prev, y, gate=gate)
        replaced = e if this else replaced
        outs.append(e)
        if u is not None:
            u_prev = u
    return outs, replaced


@pytest.mark.parametrize("method", ["asr_upf", "asr_ukf", "sr_ukf"])
def test_gated_outlier_leaves_the_run_identical(method):
    """Run A gets a fix 1 km off horizontally and vertically (alone) at one step; its twin B gets
    nothing at that step. The gate tests the fix's horizontal rows and its height apart: both
    are refused, so nothing of the step is fused."""
    a, outlier = _run_replacing_fix(method, lambda y: Measurement.fix(y.lat_deg + 0.01, y.lon_deg,
                                                                      y.h_m + 1000.0))
    b, _ = _run_replacing_fix(method, lambda y: None)
    assert outlier.diagnostics["rejected"] is True
    assert len(a) == len(b) > 200
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.x, y.x) and np.array_equal(x.P, y.P)
        assert np.array_equal(x.mode_probabilities, y.mode_probabilities)


@pytest.mark.parametrize("method", ["asr_upf", "sr_ukf"])
def test_a_corrupt_baro_sample_beside_a_good_fix_leaves_the_fix_used(method):
    """Run A's 15th fix comes with a baro altitude 1 km off; twin B gets the fix alone. The gate
    refuses the baro only: A fuses the fix as B does (same state after the step, to rounding)."""
    def fix(y):
        return Measurement.fix(y.lat_deg, y.lon_deg, y.h_m)

    _, a = _run_replacing_fix(method, lambda y: fix(y).merge(Measurement.baro(y.h_m + 1000.0)))
    _, b = _run_replacing_fix(method, fix)
    assert (a.diagnostics["refused"], b.diagnostics["refused"]) == (("altitude",), ())
    assert not a.diagnostics["rejected"] and a.diagnostics["rows"] == b.diagnostics["rows"] == 3
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.P, b.P, rtol=0, atol=1e-9)


@pytest.mark.parametrize("gate, rows", [(1e-3, 1), (1e-3, 2), (1e-3, 6), (0.05, 3)])
def test_gate_bound_is_the_chi_square_quantile(gate, rows):
    """The NIS bound of the outlier gate (scipy.special's inverse survival function in the core)
    equals scipy.stats' chi-square quantile ``1 - gate``."""
    from scipy.stats import chi2

    from shepf_ros.core.bank import _gate_bound

    assert _gate_bound(gate, rows) == pytest.approx(chi2.ppf(1.0 - gate, rows), rel=1e-9)
