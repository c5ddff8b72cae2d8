"""The vertical-speed mode evidence (core/vertical_speed.py).

Oracles: scipy.stats for the level density (a normal contaminated by the uniform climb /
descent density, capped at that density) and the uniform density itself; and the simulator's
truth at the level-off, where a guard that fires while the aircraft still descends left the
height 2.4 m off.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from core_helpers import flight, run_estimator
from scipy import stats

from shepf_ros.core import vertical_speed
from shepf_ros.core.estimators import make_estimator
from shepf_ros.core.model_file import load_model
from shepf_ros.core.types import Measurement

V_D = np.array([0.4, -0.3, 1.2])  # m/s, local NED: the sample's down speed is 1.2 m/s


def _bank(model, modes, rng):
    n = model.layout.dim
    x = rng.normal(size=(len(modes), n)) * 0.05
    S = np.tril(rng.normal(size=(len(modes), n, n))) * 0.1
    return x, S, np.asarray(modes)


def test_densities_against_scipy():
    model = load_model("base_turn")  # modes HH_CH (level), TN_CH (level), HH_DT, TN_DT
    x, S, mode = _bank(model, [0, 1, 2, 3, 0], np.random.default_rng(3))
    var_vd = 0.0123
    got = vertical_speed.log_likelihood(model, var_vd, x, S, mode, Measurement.track(V_D))
    k = model.layout.index("bv_d")
    free = stats.uniform(-model.vertical_speed_max, 2 * model.vertical_speed_max).pdf(V_D[2])
    eps = vertical_speed.OUTLIER_FRACTION
    for b in range(len(mode)):
        if model.modes[mode[b]].vertical == "constant_height":
            sd = np.sqrt(model.level_vertical_speed_var + var_vd + S[b, k] @ S[b, k])
            expected = min((1 - eps) * stats.norm(x[b, k], sd).pdf(V_D[2]) + eps * free, free)
        else:
            expected = free
        assert got[b] == pytest.approx(np.log(expected), rel=1e-12, abs=1e-12)


def test_a_level_looking_sample_never_favours_level():
    """A zero vertical speed: the level density exceeds the uniform one, and is capped at it."""
    model = load_model("base_turn")
    x, S, mode = _bank(model, [0, 2], np.random.default_rng(2))
    x[:, model.layout.index("bv_d")] = 0.0
    ll = vertical_speed.log_likelihood(model, 0.01, x, S, mode, Measurement.track(np.zeros(3)))
    assert ll[0] == ll[1] == pytest.approx(-np.log(2 * model.vertical_speed_max), rel=1e-12)


def test_no_evidence_without_velocity_or_without_the_setting():
    model = load_model("base_turn")
    x, S, mode = _bank(model, [0, 2], np.random.default_rng(0))
    assert vertical_speed.log_likelihood(model, 0.01, x, S, mode, None) is None
    assert vertical_speed.log_likelihood(model, 0.01, x, S, mode, Measurement.baro(100.0)) is None
    paper = load_model("base_turn_paper")
    xp, Sp, mp = _bank(paper, [0, 2], np.random.default_rng(0))
    assert vertical_speed.log_likelihood(paper, 0.01, xp, Sp, mp, Measurement.track(V_D)) is None


def test_a_corrupt_sample_costs_a_level_mode_a_bounded_factor():
    model = load_model("base_turn")
    x, S, mode = _bank(model, [0, 2], np.random.default_rng(1))
    corrupt = Measurement.track(np.array([0.0, 0.0, 500.0]))
    ll = vertical_speed.log_likelihood(model, 0.01, x, S, mode, corrupt)
    assert ll[0] - ll[1] == pytest.approx(np.log(vertical_speed.OUTLIER_FRACTION), abs=1e-9)


def _level_off_run(model, method, particles=0):
    """Estimates of ``method`` on seed 1 up to 30 s after its level-off, and the height errors
    [m] (with their times relative to the level-off [s]) from 5 s before it."""
    fl = flight(0.5, 1)
    t_level = fl.switch_times[2]
    out = run_estimator(make_estimator(model, method, particles=particles, seed=1), fl, t_end=t_level + 30.0)
    t = np.array([e.t for e in out])
    d = np.array([e.x[2] for e in out])
    sel = t >= t_level - 5.0
    err = np.abs(d[sel] - fl.truth_at(t[sel], model.projection)[:, 2])
    return out, t_level, t[sel] - t_level, err


@pytest.mark.parametrize("method, particles", [("sr_ukf", 0), ("asr_upf", 100)])
def test_an_early_level_off_does_not_cost_metres_of_height(method, particles):
    """Seed 1 levels off where the guard lets the filters switch 2.7 s early, while the aircraft
    still descends: without the evidence the height was 2.4 (SR-UKF) / 2.8 m (ASR-UPF) off
    after the switch; with it 0.4-0.6 m. Bound: 1 m from 5 s before the level-off to 30 s after."""
    model = load_model("base_turn")
    out, t_level, dt, err = _level_off_run(model, method, particles)
    assert err.max() <= 1.0, f"height {err.max():.2f} m off at t - t_level = {dt[err.argmax()]:.1f} s"
    q = model.mode_names.index("HH_CH")
    won = [e.t for e in out if e.t >= t_level - 10.0 and e.mode_probabilities[q] > 0.5]
    assert won and abs(won[0] - t_level) <= 2.0


def test_without_the_setting_the_early_level_off_is_metres_off():
    """The same flight without the evidence: the failure the evidence removes (so the bound above
    is not met by the flight alone)."""
    model = dataclasses.replace(load_model("base_turn"), level_vertical_speed_var=None)
    assert _level_off_run(model, "sr_ukf")[3].max() > 1.5
