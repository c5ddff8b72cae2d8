"""Bias states of the packaged base-turn model, learned by the hybrid SR-UKF on a simulated flight.

Oracle: the biases put into the simulated sensors (the simulator's own per-run velocity bias
plus a constant 0.2 m/s added here to the east axis of every velocity sample; a 60 m baro
bias), and the filter's own covariance: each estimate must lie within 3 sigma of the truth
(for a consistent Gaussian estimate that fails with probability 0.3 %), and sigma must be
small enough that a filter which had learned nothing (estimate 0) would fail.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from core_helpers import VelocitySample, flight, run_estimator

from shepf_ros.core.estimators import make_estimator
from shepf_ros.core.model_file import load_model

ADDED_V_BIAS = np.array([0.0, 0.2, 0.0])  # m/s, local NED
BARO_BIAS = 60.0  # m


@pytest.fixture(scope="module")
def biased_run():
    base = flight(0.5, 1, baro_bias_m=BARO_BIAS)
    vel = [VelocitySample(s.stamp, np.asarray(s.v_ned) + ADDED_V_BIAS) for s in base.velocities]
    fl = dataclasses.replace(base, velocities=vel)
    model = load_model()
    est = make_estimator(model, "sr_ukf")
    out = run_estimator(est, fl, t_end=300.0)
    true_v_bias = np.asarray(fl.true_noise["velocity_bias_mps"]) + ADDED_V_BIAS
    truth = fl.truth_at([e.t for e in out])
    nees = np.array([d @ np.linalg.solve(e.P[:3, :3], d) for d, e in
                     zip(np.array([e.x[:3] for e in out]) - truth[:, :3], out, strict=True)])
    t = np.array([e.t for e in out])
    return model, out[-1], true_v_bias, nees[t >= 60.0]


def test_velocity_bias_is_estimated_within_3_sigma_after_300s(biased_run):
    model, e, true_b, _ = biased_run
    assert e.t >= 299.0
    idx = model.layout.indices_of(("bv_n", "bv_e", "bv_d"))
    b, sd = e.x[idx], np.sqrt(np.diag(e.P)[idx])
    k = 1  # the axis with the added bias
    assert abs(b[k] - true_b[k]) < 3 * sd[k], f"bv_e = {b[k]:.3f} +- {sd[k]:.3f}, true {true_b[k]:.3f}"
    assert abs(true_b[k]) > 3 * sd[k]  # informative: an unlearned (zero) bias would fail
    # the simulator's own bias on the other axes (|b| ~ 0.05 m/s) is learned as well
    assert np.all(np.abs(b - true_b) < 3 * sd), f"bias {b} +- {sd}, true {true_b}"


def test_baro_bias_is_learned_against_the_gnss_height(biased_run):
    model, e, _, _ = biased_run
    i = model.layout.index("b_baro")
    b, sd = e.x[i], np.sqrt(e.P[i, i])
    assert abs(b - BARO_BIAS) < 3 * sd, f"b_baro = {b:.2f} +- {sd:.2f} m, true {BARO_BIAS}"
    assert BARO_BIAS > 3 * sd


def test_position_error_is_consistent_with_the_covariance(biased_run):
    """NEES of the 3 position states after the first 60 s. For a consistent filter each NEES is
    chi-square(3), mean 3; consecutive values are strongly correlated (the error changes over
    tens of seconds), so the ~2400 steps count as ~50 independent samples: the mean's standard
    error is ~sqrt(2 * 3 / 50) = 0.35, and [2, 4.5] is a ~3-sigma band around 3 (the issue's
    own target for the benchmark is [2, 5])."""
    *_, nees = biased_run
    assert 2.0 <= nees.mean() <= 4.5, f"mean NEES {nees.mean():.2f}"
