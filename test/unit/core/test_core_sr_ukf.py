"""The batched, pure SR-UKF (core.sr_ukf) against FilterPy.

Oracles: FilterPy's ``UnscentedKalmanFilter`` with ``MerweScaledSigmaPoints`` of the same
alpha / beta / kappa (its predict redraws the sigma points from the predicted mean and
covariance, as the core's measurement update does), with an angle state handled by residual /
mean / state-add functions written here (not the core's); and FilterPy's linear
``KalmanFilter`` on a linear model with irregular intervals (on a linear model the UKF is exact).
"""
from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

from shepf_ros.core.linalg import chol_psd
from shepf_ros.core.sigma_points import SigmaWeights
from shepf_ros.core.sr_ukf import measurement_update, predict_measurement, time_update
from shepf_ros.core.state import StateLayout

TWO_PI = 2.0 * np.pi
BEACON = np.array([400.0, -250.0])
PSI = 2  # index of the angle in the nonlinear model's state (n, e, psi, omega, V)


# ------------------------------------------------------------------ oracle-side angle handling
def wrap(a):
    """[-pi, pi) (written here, not core.frames)."""
    return (np.asarray(a) + np.pi) % TWO_PI - np.pi


def residual_x(a, b):
    d = np.array(a, float) - b
    d[PSI] = wrap(d[PSI])
    return d


def x_mean_fn(sigmas, Wm):
    """Weighted mean; the angle as the first point plus the weighted wrapped offsets from it."""
    m = Wm @ sigmas
    ref = sigmas[0, PSI]
    m[PSI] = (ref + Wm @ wrap(sigmas[:, PSI] - ref)) % TWO_PI
    return m


def state_add(x, dx):
    out = np.array(x, float) + dx
    out[PSI] %= TWO_PI
    return out


# ------------------------------------------------------------------ the nonlinear model
def fx_single(x, dt):
    n, e, psi, om, V = x
    mid = psi + 0.5 * om * dt
    return np.array([n + V * dt * np.cos(mid), e + V * dt * np.sin(mid), (psi + om * dt) % TWO_PI, om, V])


def fx_batch(X, dt):
    return np.apply_along_axis(fx_single, -1, X, dt)


def hx_single(x):
    return np.array([np.hypot(x[0] - BEACON[0], x[1] - BEACON[1]), x[1], x[4]])


def hx_batch(X):
    return np.stack([np.hypot(X[..., 0] - BEACON[0], X[..., 1] - BEACON[1]), X[..., 1], X[..., 4]], axis=-1)


LAYOUT = StateLayout(("n", "e", "psi", "omega", "V"), (PSI,))
Q_FULL = np.array([[0.5, 0.1, 0, 0, 0], [0.1, 0.4, 0, 0, 0], [0, 0, 1e-3, 1e-4, 0],
                   [0, 0, 1e-4, 1e-4, 0], [0, 0, 0, 0, 0.05]])
R_DIAG = np.array([4.0, 9.0, 0.25])


@pytest.mark.parametrize("alpha, beta, kappa", [(1.0, 2.0, 0.0), (0.5, 2.0, 0.0), (1.0, 0.0, -2.0)])
def test_nonlinear_angle_model_equals_filterpy_ukf(alpha, beta, kappa):
    n = LAYOUT.dim
    w = SigmaWeights(n, alpha, beta, kappa)
    if (alpha, beta) == (0.5, 2.0):
        assert w.Wc[0] < 0  # the downdate branch of the factor update is exercised
    rng = np.random.default_rng(11)
    # three filters in one batch, all starting with psi just below 2 pi so that the angle wraps
    x0 = np.array([[0.0, 0.0, 6.1, 0.25, 30.0], [50.0, -20.0, 6.2, 0.3, 25.0],
                   [-30.0, 60.0, 0.1, -0.2, 35.0]])
    P0 = np.diag([25.0, 25.0, 0.05, 0.01, 4.0])
    P0[0, 1] = P0[1, 0] = 5.0
    B = x0.shape[0]
    x, S = x0.copy(), np.broadcast_to(np.linalg.cholesky(P0), (B, n, n)).copy()
    sqrtQ = np.broadcast_to(np.linalg.cholesky(Q_FULL), (B, n, n))
    ukfs = []
    for b in range(B):
        pts = MerweScaledSigmaPoints(n, alpha=alpha, beta=beta, kappa=kappa)
        f = UnscentedKalmanFilter(dim_x=n, dim_z=3, dt=0.1, hx=hx_single, fx=fx_single, points=pts,
                                  residual_x=residual_x, x_mean_fn=x_mean_fn, state_add=state_add)
        f.x, f.P, f.Q, f.R = x0[b].copy(), P0.copy(), Q_FULL.copy(), np.diag(R_DIAG)
        ukfs.append(f)
    truth = x0 + rng.normal(0, 1, x0.shape) * [3, 3, 0.1, 0.02, 1]
    wraps = 0
    worst_x = worst_P = 0.0
    for _ in range(100):
        dt = float(rng.uniform(0.05, 0.5))
        psi_before = truth[:, PSI].copy()
        truth = fx_batch(truth, dt)
        wraps += int(np.sum(np.abs(truth[:, PSI] - psi_before) > np.pi))
        x, S, fb = time_update(x, S, sqrtQ, lambda X, dt=dt: fx_batch(X, dt), w, LAYOUT.residual, LAYOUT.mean)
        assert fb == 0
        z = hx_batch(truth) + rng.normal(0, 1, (B, 3)) * np.sqrt(R_DIAG)
        pm = predict_measurement(x, S, hx_batch, w, LAYOUT.residual)
        x, S, Sy, fb = measurement_update(x, S, pm, z, np.broadcast_to(R_DIAG, (B, 3)), w, LAYOUT.normalize)
        assert fb == 0
        for b, f in enumerate(ukfs):
            f.predict(dt=dt)
            f.update(z[b])
            np.testing.assert_allclose(Sy[b] @ Sy[b].T, f.S, rtol=1e-9, atol=1e-9 * np.abs(f.S).max())
            d = residual_x(x[b], f.x)
            worst_x = max(worst_x, np.abs(d).max() / max(1.0, np.abs(f.x).max()))
            P = S[b] @ S[b].T
            worst_P = max(worst_P, np.abs(P - f.P).max() / np.abs(f.P).max())
    assert worst_x <= 1e-9 and worst_P <= 1e-9, (worst_x, worst_P)
    # the scenario exercises the wrap: the true angles crossed 0 / 2 pi repeatedly
    assert wraps >= 3
    assert all(0.0 <= xi < TWO_PI for xi in x[:, PSI])


def test_angle_mean_across_zero_matches_oracle():
    """Points on both sides of 0 / 2 pi average near 0, not near pi (StateLayout.mean vs oracle)."""
    X = np.array([[0, 0, 6.2, 0, 0], [1, 0, 0.05, 0, 0], [2, 0, 6.25, 0, 0]], float)
    W = np.array([0.5, 0.25, 0.25])
    m = LAYOUT.mean(X[None], W, axis=1)[0]
    np.testing.assert_allclose(residual_x(m, x_mean_fn(X, W)), 0.0, atol=1e-15)
    assert abs(wrap(m[PSI] - (0.5 * (6.2 - TWO_PI) + 0.25 * 0.05 + 0.25 * (6.25 - TWO_PI)))) < 1e-15


def _cv(dt, q):
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    return F, Q


def test_linear_model_irregular_intervals_equals_kalman_filter():
    """Constant velocity, irregular dt, predict-only steps and repeated updates without a
    predict between them: the SR-UKF is the Kalman filter exactly (to rounding)."""
    layout = StateLayout(("p", "v"), ())
    w = SigmaWeights(2, 1.0, 2.0, 0.0)
    rng = np.random.default_rng(5)
    q, r = 0.3, 2.5
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.x = np.array([1.0, -2.0])
    kf.P = np.diag([10.0, 4.0])
    kf.H = np.array([[1.0, 0.0]])
    kf.R = np.array([[r]])
    x, S = kf.x.copy()[None], np.linalg.cholesky(kf.P)[None]
    truth = np.array([0.0, -1.5])
    n_upd = n_pred = 0
    for _ in range(150):
        if rng.random() < 0.85:
            dt = float(rng.exponential(0.7)) + 0.01
            F, Q = _cv(dt, q)
            truth = F @ truth
            x, S, fb = time_update(x, S, np.linalg.cholesky(Q)[None], lambda X, F=F: X @ F.T, w,
                                   layout.residual, layout.mean)
            kf.predict(F=F, Q=Q)
            n_pred += 1
        for _ in range(int(rng.integers(0, 3))):  # 0, 1 or 2 updates at this time
            z = np.array([truth[0] + rng.normal(0, np.sqrt(r))])
            pm = predict_measurement(x, S, lambda X: X[..., :1], w, layout.residual)
            x, S, _, fb = measurement_update(x, S, pm, z, np.array([[r]]), w, layout.normalize)
            assert fb == 0
            kf.update(z)
            n_upd += 1
        np.testing.assert_allclose(x[0], kf.x, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(S[0] @ S[0].T, kf.P, rtol=1e-9, atol=1e-12)
    assert n_upd > 100 and n_pred > 100


def test_weighted_factor_reproduces_covariance_with_negative_w0c():
    """The factor after a downdate (W0c < 0) is a Cholesky factor of the brute-force
    covariance sum_i Wc_i D_i D_i^T + Q (computed here with full matrices)."""
    from shepf_ros.core.sr_ukf import weighted_factor

    rng = np.random.default_rng(2)
    n = 4
    w = SigmaWeights(n, 0.4, 2.0, 0.0)
    assert w.Wc[0] < 0
    D = rng.normal(size=(3, 2 * n + 1, n))
    D[:, 0] *= 0.1  # keep the result positive definite
    N = np.stack([chol_psd(np.eye(n) * (b + 1)) for b in range(3)])
    S, fb = weighted_factor(D, N, w)
    assert fb == 0
    P = np.einsum("k,bki,bkj->bij", w.Wc, D, D) + N @ np.swapaxes(N, -1, -2)
    np.testing.assert_allclose(S @ np.swapaxes(S, -1, -2), P, rtol=1e-12, atol=1e-12)
    assert np.allclose(S, np.tril(S))
