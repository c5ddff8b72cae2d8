"""The Gaussian hybrid step (core.imm) with constant rates against FilterPy's IMMEstimator.

Oracle: FilterPy's ``IMMEstimator`` over two linear ``KalmanFilter`` modes (level / descent),
with the transition matrix ``expm(G dt)`` of the model's rates computed here with scipy. The
process is exactly linear (core_helpers explains why: great-circle input map, zero horizontal
velocity, a duck-typed linear observer), so the SR-UKF bank must reproduce the IMM to rounding.
"""
from __future__ import annotations

import numpy as np
from core_helpers import (
    DT_LIN,
    P0_LIN,
    X0_LIN,
    LinearObserver,
    kalman_filter,
    linear_context,
    linear_model,
    metric_fix,
    step_config,
    switching_truth,
)
from filterpy.kalman import IMMEstimator
from scipy.linalg import expm

from shepf_ros.core import imm, noise
from shepf_ros.core.linalg import chol_psd

RATES = {"LEVEL": {"DESC": 0.5}, "DESC": {"LEVEL": 0.3}}  # 1/s


def test_constant_rate_imm_equals_filterpy_imm():
    model = linear_model(RATES)
    G = np.array([[-0.5, 0.5], [0.3, -0.3]])
    np.testing.assert_allclose(model.imm_rates, G)
    M = expm(G * DT_LIN)  # FilterPy: M[i, j] = P(mode i -> mode j)
    observer = LinearObserver(model.layout)
    gb = imm.initial(model, X0_LIN, chol_psd(np.diag(P0_LIN)))
    ns = noise.initial_noise(model, model.filter_defaults)
    oracle = IMMEstimator([kalman_filter("LEVEL"), kalman_filter("DESC")], np.array([1.0, 0.0]), M)
    worst = {"x": 0.0, "P": 0.0, "mu": 0.0, "mode_x": 0.0, "mode_P": 0.0}
    mu_desc = []
    for u, z in switching_truth(3):
        gb, ns, out = imm.step(model, observer, step_config(model), gb, ns, linear_context(u), metric_fix(z),
                               None)
        oracle.predict(u)
        oracle.update(z)
        worst["x"] = max(worst["x"], np.abs(out.x - oracle.x).max() / np.abs(oracle.x).max())
        worst["P"] = max(worst["P"], np.abs(out.P - oracle.P).max() / np.abs(oracle.P).max())
        worst["mu"] = max(worst["mu"], np.abs(out.alpha - oracle.mu).max())
        for q, f in enumerate(oracle.filters):
            Pq = gb.S[q] @ gb.S[q].T
            worst["mode_x"] = max(worst["mode_x"], np.abs(gb.x[q] - f.x).max() / np.abs(f.x).max())
            worst["mode_P"] = max(worst["mode_P"], np.abs(Pq - f.P).max() / np.abs(f.P).max())
        assert out.n_fallback == 0
        mu_desc.append(oracle.mu[1])
    assert all(v <= 1e-9 for v in worst.values()), f"largest relative differences: {worst}"
    # the scenario is informative: the descent is recognised and then left again, and both
    # modes stayed active throughout (none was skipped by mode_epsilon)
    mu_desc = np.array(mu_desc)
    assert mu_desc[90:130].mean() > 0.8 and mu_desc[170:].mean() < 0.4
    assert min(mu_desc.min(), (1 - mu_desc).min()) > 10 * model.filter_defaults.mode_epsilon
