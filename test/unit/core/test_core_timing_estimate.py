"""The fixes' age change, measured (core.noise.observe_fix_position), and what it does to Q.

Oracles: (a) a reference written here from the simulated residuals (the along- and across-track
components of each fix's displacement less the input's, over the speed; scipy's chi-square
median as the constant): the estimate must equal it, so a 1 % error anywhere fails; (b) the
simulated age change's variance itself (seeded Monte Carlo): the estimate is consistent with it
within three standard errors; (c) the closed form of the process noise with the floor.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from core_helpers import feed_fixes
from scipy import stats

from shepf_ros.core import noise
from shepf_ros.core.filter_config import FilterSettings
from shepf_ros.core.mode_kind import ModeKind
from shepf_ros.core.model_file import load_model

HEADING = np.radians(30.0)
UNIT = np.array([np.cos(HEADING), np.sin(HEADING)])  # along the track (n, e)


def straight_fixes(n: int, speed: float, period_s: float, age_sigma_s: float, fix_sigma_m: float,
                   seed: int):
    """Fixes (stamps (n,), positions (n, 2) [m]) of a straight flight at ``speed`` [m/s] whose
    positions are ages tau ~ N(0, age_sigma_s^2), white, old, plus isotropic fix noise."""
    rng = np.random.default_rng(seed)
    t = 100.0 + period_s * np.arange(n)
    tau = rng.normal(0.0, age_sigma_s, n)
    p = (speed * (t - tau))[:, None] * UNIT + rng.normal(0.0, fix_sigma_m, (n, 2))
    return t, p


def test_age_change_equals_the_reference_and_is_consistent_with_the_simulated_one():
    window = 10_000
    settings = FilterSettings(velocity_noise_window=window)
    model = load_model("aircraft")
    speed, period, age_sigma, fix_sigma = 200.0, 5.0, 0.8, 15.0
    t, p = straight_fixes(window + 1, speed, period, age_sigma, fix_sigma, seed=3)
    v = speed * UNIT
    ns = feed_fixes(noise.initial_noise(model, settings), t, p, v)
    assert ns.n_tau == window
    r = (np.diff(p, axis=0) - v * period) / speed  # (N-1, 2) [s]
    along = r @ UNIT
    across = r @ np.array([-UNIT[1], UNIT[0]])
    chi2 = stats.chi2(1)
    c = chi2.median()
    va, vc = np.median(along**2) / c, np.median(across**2) / c
    # the lower confidence bound: a median's standard error is 1 / (2 f(m) sqrt(n)), f the
    # density at the median m, so a variance's is va / (2 f(m) m sqrt(n)); two of them
    se = np.hypot(va, vc) / (2 * chi2.pdf(c) * c * np.sqrt(window))
    reference = va - vc - 2.0 * se
    assert ns.var_dtau == pytest.approx(reference, rel=1e-9)
    # consistent: the change of two white ages has variance 2 sigma^2, and the bound lies ~2 SE
    # (~5 %) below it
    truth = 2 * age_sigma**2
    assert abs(va - vc - truth) < 3 * se and ns.var_dtau < truth, (va - vc, ns.var_dtau, truth, se)


def test_without_an_age_the_estimate_is_near_zero_and_the_floor_stands():
    """Fix noise only (no age): the along and across medians estimate the same variance and the
    estimate is within its noise of 0; the process noise then keeps the model's floor."""
    settings = FilterSettings(velocity_noise_window=2_000)
    model = load_model("aircraft")
    speed, period = 200.0, 1.0
    t, p = straight_fixes(2_001, speed, period, 0.0, 15.0, seed=8)
    ns = feed_fixes(noise.initial_noise(model, settings), t, p, speed * UNIT)
    noise_var = 2 * (15.0 / speed) ** 2  # [s^2] of each component
    assert 0.0 <= ns.var_dtau < 3 * 0.05 * noise_var * np.sqrt(2)
    kinds = np.array([ModeKind.HEADING_HOLD_CONSTANT_HEIGHT])
    untimed = dataclasses.replace(model, process=dataclasses.replace(model.process, timing=0.0))
    q = (noise.process_noise(ns, model, kinds, 0.1, speed)
         - noise.process_noise(ns, untimed, kinds, 0.1, speed))
    floor = noise.timing_rate(model.process.timing, model.process.timing_correlation, ns.t_f)
    assert ns.var_dtau / ns.t_f < floor
    np.testing.assert_allclose(q[:, :2], floor * speed**2 * 0.1, rtol=1e-9)


def test_a_measured_age_change_above_the_floor_sets_the_timing_noise():
    """Closed form: with var_dtau over the fix period above the model's rate, the position noise
    of a step is var_dtau / t_f x V^2 x dt on n and e; nothing else changes. A model without a
    timing term (timing 0: exact stamps) never uses it."""
    model = load_model("aircraft")
    ns = noise.initial_noise(model, model.filter_defaults)._replace(t_f=5.0, var_dtau=1.5)
    untimed = dataclasses.replace(model, process=dataclasses.replace(model.process, timing=0.0))
    kinds = np.array([ModeKind.HEADING_HOLD_DESCENT, ModeKind.TURNING_CONSTANT_HEIGHT])
    dt, speed = 0.1, 90.0
    q = noise.process_noise(ns, model, kinds, dt, speed)
    q0 = noise.process_noise(ns, untimed, kinds, dt, speed)
    np.testing.assert_allclose(q[:, :2] - q0[:, :2], 1.5 / 5.0 * speed**2 * dt, rtol=1e-9)
    np.testing.assert_array_equal(q[:, 2:], q0[:, 2:])
    no_estimate = noise.process_noise(ns._replace(var_dtau=np.nan), model, kinds, dt, speed)
    rate = noise.timing_rate(model.process.timing, model.process.timing_correlation, 5.0)
    np.testing.assert_allclose(no_estimate[:, :2] - q0[:, :2], rate * speed**2 * dt, rtol=1e-9)


def test_the_estimate_waits_for_enough_pairs_and_skips_slow_and_far_ones():
    """(Which methods and models measure at all is the step's: the estimator test below.)"""
    model = load_model("aircraft")
    settings = model.filter_defaults
    speed = 200.0
    t, p = straight_fixes(noise.TIMING_MIN_PAIRS + 1, speed, 1.0, 0.5, 1.0, seed=1)
    short = feed_fixes(noise.initial_noise(model, settings), t[:-1], p[:-1], speed * UNIT)
    assert short.n_tau == noise.TIMING_MIN_PAIRS - 1 and np.isnan(short.var_dtau)
    assert np.isfinite(feed_fixes(noise.initial_noise(model, settings), t, p, speed * UNIT).var_dtau)
    slow = noise.CRUISE_SPEED * 0.9
    ts, ps = straight_fixes(noise.TIMING_MIN_PAIRS + 1, slow, 1.0, 0.0, 0.0, seed=2)
    assert feed_fixes(noise.initial_noise(model, settings), ts, ps, slow * UNIT).n_tau == 0
    far = noise.TIMING_MAX_GAP_S * 1.1
    tf, pf = straight_fixes(noise.TIMING_MIN_PAIRS + 1, speed, far, 0.5, 1.0, seed=2)
    assert feed_fixes(noise.initial_noise(model, settings), tf, pf, speed * UNIT).n_tau == 0


def test_a_restart_keeps_the_measured_age_change_and_its_white_part_and_nothing_else():
    model = load_model("aircraft")
    settings = model.filter_defaults
    speed = 200.0
    t, p = straight_fixes(30, speed, 5.0, 0.8, 10.0, seed=5)
    old = feed_fixes(noise.initial_noise(model, settings), t, p, speed * UNIT)
    for k in range(6):
        old = noise.observe_velocity(old, 300.0 + k, np.array([150.0 + k * k, 10.0, 0.0]), settings, True)
    old = old._replace(alpha=old.alpha * 3.0, beta=old.beta * 7.0)
    assert np.isfinite(old.var_dtau) and np.isfinite(old.white_tau) and np.isfinite(old.t_f)
    fresh = noise.initial_noise(model, settings)
    new = noise.carried(fresh, old)
    for name in noise.NoiseState._fields:
        kept = name in ("tau_hist", "n_tau", "var_dtau", "white_tau")
        np.testing.assert_array_equal(getattr(new, name), getattr(old if kept else fresh, name), err_msg=name)


@pytest.mark.parametrize("model_name, method, learns", [("aircraft", "asr_ukf", True),
                                                        ("aircraft", "sr_ukf", False),
                                                        ("base_turn", "asr_ukf", False)])
def test_an_estimator_measures_the_age_change_of_its_fixes(model_name, method, learns):
    """The step wires the input and the fixes into the estimate: fixes every 5 s of a racetrack
    (legs of 100 fixes, north-east and back, 75 km) at 150 m/s whose positions are white ages of
    0.7 s old; the estimate, a bound 2 standard errors (~10 %) below the age change, is within
    3 standard errors of that bound under 2 x 0.49 s^2 (2,000 pairs, 20 of them across a
    reversal). Only an adaptive method with a model that has a timing term measures it."""
    from shepf_ros.core.estimators import make_estimator
    from shepf_ros.core.geodesy import Datum, ned_to_geodetic
    from shepf_ros.core.types import Measurement

    base = load_model(model_name)
    window = 2_000
    model = dataclasses.replace(base, filter_defaults=dataclasses.replace(base.filter_defaults,
                                                                          velocity_noise_window=window))
    est = make_estimator(model, method, datum=Datum(47.0, 8.0, 500.0))
    speed, period, age, leg_s = 150.0, 5.0, 0.7, 500.0
    rng = np.random.default_rng(12)
    t = period * np.arange(window + 1)
    def along(tt):  # distance along UNIT [m]: a triangle wave, out and back every leg
        phase = np.mod(tt, 2 * leg_s)
        return speed * np.where(phase < leg_s, phase, 2 * leg_s - phase)
    p = along(t - rng.normal(0.0, age, t.size))[:, None] * UNIT + rng.normal(0.0, 3.0, (t.size, 2))
    lat, lon, h = ned_to_geodetic(p[:, 0], p[:, 1], np.full(t.size, -1000.0), est.datum)
    def u(tt):  # (6,) the input over the step ending at tt: velocity n, e, d, then acceleration
        return np.r_[np.sign(along(tt) - along(tt - period)) * speed * UNIT, 0.0, 0.0, 0.0, 0.0]
    est.initialize_from_fix(0.0, Measurement.fix(float(lat[0]), float(lon[0]), float(h[0])), u(period))
    for k in range(1, t.size):
        est.step(float(t[k]), u(t[k]), Measurement.fix(float(lat[k]), float(lon[k]), float(h[k])))
    ns = est.state.noise
    if not learns:
        assert ns.n_tau == 0 and np.isnan(ns.var_dtau)
        return
    assert ns.n_tau == window - 1  # the start's fix is not paired
    truth = 2 * age**2
    se = 2.33 * truth / np.sqrt(window - 1)  # the along-track median's; the across one is ~0
    assert abs(ns.var_dtau - (truth - 2 * se)) < 3 * se * np.sqrt(2), (ns.var_dtau, truth, se)
