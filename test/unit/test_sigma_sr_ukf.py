"""Tests of shepf_ros.core.sigma_points and shepf_ros.core.sr_ukf.

Oracles: FilterPy 2.0.0 (``MerweScaledSigmaPoints``, ``UnscentedKalmanFilter``), given the same
process and measurement functions, and a closed-form linear Kalman filter.
"""
import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from scipy.linalg import cholesky

from shepf_ros.core.geodesy import Datum, ned_to_geodetic
from shepf_ros.core.measurement import MeasurementModel
from shepf_ros.core.process import propagate, state_residual, weighted_state_mean
from shepf_ros.core.sigma_points import SigmaWeights, sigma_points
from shepf_ros.core.sr_ukf import measurement_update, predict_measurement, time_update
from shepf_ros.core.types import Measurement

DATUM = Datum(29.3, 90.9, 3567.5)
TURN_DESCENT = (np.array([True]), np.array([True]))  # one mode: turning + descent
Q_STEP = np.array([4.0, 4.0, 1.0, 2e-4])  # process variances per second [m^2, rad^2]
R_FIX = np.array([9.0, 9.0, 16.0])  # fix variances north, east, up [m^2] (scaled per case)


@pytest.mark.parametrize("alpha,beta,kappa", [(1.0, 2.0, 0.0), (0.1, 2.0, 0.0), (0.5, 2.0, 0.0),
                                              (1e-3, 2.0, 0.0), (1.0, 0.0, -1.0), (0.3, 1.0, 3.0)])
def test_weights_and_points_match_filterpy(alpha, beta, kappa):
    w = SigmaWeights(4, alpha, beta, kappa)
    fp = MerweScaledSigmaPoints(4, alpha, beta, kappa)
    np.testing.assert_allclose(w.Wm, fp.Wm, rtol=1e-13)
    np.testing.assert_allclose(w.Wc, fp.Wc, rtol=1e-13)
    assert abs(w.Wm.sum() - 1.0) < 1e-9 * np.abs(w.Wm).max()
    rng = np.random.default_rng(1)
    A = rng.standard_normal((4, 4))
    P = A @ A.T + np.eye(4)
    x = rng.standard_normal(4)
    X = sigma_points(x, np.linalg.cholesky(P), w.gamma)
    np.testing.assert_allclose(X, fp.sigma_points(x, P), rtol=1e-12, atol=1e-12)


def test_negative_center_weight_cases_exist():
    # the comparisons below include W0c < 0 (applied by a rank-1 downdate)
    assert SigmaWeights(4, 0.1, 2.0, 0.0).Wc[0] < 0
    assert SigmaWeights(4, 0.5, 2.0, 0.0).Wc[0] < 0
    assert SigmaWeights(4, 1.0, 2.0, 0.0).Wc[0] > 0


def test_invalid_sigma_parameters_raise():
    with pytest.raises(ValueError, match="alpha"):
        SigmaWeights(4, 0.0)
    with pytest.raises(ValueError, match="lambda"):
        SigmaWeights(4, 1.0, 2.0, -4.0)


def flight(seed, scale, steps=200):
    """A turning, descending flight with irregular dt and a mix of full / height-only fixes.

    ``scale`` multiplies the position variances of Q, R and P0 (1: 3 m GNSS fixes).
    Returns a list of (dt [s], u (6,), Measurement or None), the initial state (4,) and P0.
    """
    rng = np.random.default_rng(seed)
    q = Q_STEP * np.array([scale, scale, scale, 1.0])
    r = R_FIX * scale
    x = np.array([1500.0, -800.0, -2500.0, np.radians(350.0)])
    out = []
    for k in range(steps):
        dt = float(rng.uniform(0.05, 0.4))
        V = 70.0 + 5.0 * np.sin(0.05 * k)
        psi_dot = np.radians(3.0) * np.sin(0.02 * k + 1.0)  # turning left and right
        vn, ve = V * np.cos(x[3]), V * np.sin(x[3])
        at = 0.25 * np.cos(0.05 * k)
        an = at * np.cos(x[3]) - V * psi_dot * np.sin(x[3])
        ae = at * np.sin(x[3]) + V * psi_dot * np.cos(x[3])
        u = np.array([vn, ve, 4.0, an, ae, 0.01])
        x = propagate(x[None], u, dt, *TURN_DESCENT)[0] + np.sqrt(q * dt) * rng.standard_normal(4)
        lat, lon, h = ned_to_geodetic(*x[:3], DATUM)
        kind = k % 5
        if kind in (0, 1, 3):
            noise = np.sqrt(r) * rng.standard_normal(3)
            y = Measurement.fix(lat + noise[0] / 111e3, lon + noise[1] / 97e3, h + noise[2], R=r)
        elif kind == 2:
            y = Measurement.height(h + np.sqrt(r[2]) * rng.standard_normal(), var_m2=r[2])
        else:
            y = None
        out.append((dt, u, y))
    x0 = np.array([1500.0, -800.0, -2500.0, np.radians(352.0)])
    P0 = np.diag([100.0 * scale, 100.0 * scale, 50.0 * scale, np.radians(3.0) ** 2])
    return out, x0, P0, q


def r_rows(y):
    """The measurement's variances of its present rows (m,) [m^2]."""
    return y.R[np.flatnonzero(y.present)]


class CoreSRUKF:
    """The core SR-UKF driven through sr_ukf.time_update / predict_measurement / measurement_update."""

    def __init__(self, x0, P0, q, w, meas):
        self.x, self.S, self.w, self.meas = x0[None].copy(), np.linalg.cholesky(P0)[None], w, meas
        self.q = q
        self.fallbacks = 0

    def predict(self, dt, u):
        sqrtQ = np.diag(np.sqrt(self.q * dt))[None]

        def fx(X):  # (1, 9, 4)
            return propagate(X, u, dt, *TURN_DESCENT)

        self.x, self.S, fb = time_update(self.x, self.S, sqrtQ, fx, self.w)
        self.fallbacks += fb

    def update(self, y):
        pm = predict_measurement(self.x, self.S, lambda X: self.meas.metric(X, y), self.w)
        sqrtR = np.diag(np.sqrt(r_rows(y)))[None]
        self.x, self.S, _, _, fb = measurement_update(self.x, self.S, pm, self.meas.metric_value(y),
                                                      sqrtR, self.w)
        self.fallbacks += fb

    @property
    def P(self):
        return self.S[0] @ self.S[0].T


def filterpy_ukf(x0, P0, alpha, beta, kappa, meas):
    """FilterPy's UKF with the core's process / measurement functions and angle handling."""
    points = MerweScaledSigmaPoints(4, alpha, beta, kappa, sqrt_method=cholesky)

    def fx(s, dt, u):
        return propagate(s[None], u, dt, *TURN_DESCENT)[0]

    def hx(s, y):
        return meas.metric(s, y)

    def x_mean(sigmas, Wm):
        return weighted_state_mean(sigmas, Wm, axis=0)

    def state_add(x, dx):
        out = x + dx
        out[3] = np.mod(out[3], 2.0 * np.pi)
        return out

    ukf = UnscentedKalmanFilter(4, 3, 0.1, hx, fx, points, x_mean_fn=x_mean,
                                residual_x=state_residual, state_add=state_add)
    ukf.x, ukf.P = x0.copy(), P0.copy()
    return ukf


def rel_mean_error(x_core, x_ref):
    """Relative difference ||dx|| / ||x_ref|| (m and rad), the psi difference wrapped."""
    return float(np.linalg.norm(state_residual(x_core, x_ref)) / np.linalg.norm(x_ref))


def rel_cov_error(P_core, P_ref):
    """Largest element difference relative to sqrt(P_ii P_jj) (stricter than a matrix norm)."""
    s = np.sqrt(np.diag(P_ref))
    return float(np.max(np.abs(P_core - P_ref) / np.outer(s, s)))


# The geodetic h(x) carries rounding of ~4e-10 m (latitudes in degrees, ECEF at 6.4e6 m); the
# unscented mean of h amplifies it by sum|Wm| (199 at alpha = 0.1, 7 at alpha = 0.5), so two
# correct implementations whose sigma points differ in the last bit differ by ~1e-7 m in the
# predicted fix at alpha = 0.1 (~3e-9 m at alpha = 0.5). A 1e-9 relative comparison below
# alpha = 1 thus needs position uncertainties of tens of metres (scale 100: 30 m fixes); the
# metre-level scenario (scale 1, 3 m fixes) is used at alpha = 1, where the floor allows it.
CASES = [  # alpha, kappa, scale, projection of h(x)
    (1.0, 0.0, 1.0, "tangent_plane"),
    (1.0, 0.0, 1.0, "great_circle"),
    (1.0, 0.0, 100.0, "tangent_plane"),
    (0.5, 0.0, 100.0, "tangent_plane"),  # W0c = -0.25
    (0.1, 0.0, 100.0, "tangent_plane"),  # W0c = -96.01
    (0.1, 0.0, 100.0, "great_circle"),
    (0.3, 1.0, 100.0, "tangent_plane"),  # W0c = -5.98
]


@pytest.mark.parametrize("alpha,kappa,scale,projection", CASES)
def test_sr_ukf_matches_filterpy_ukf_200_steps(alpha, kappa, scale, projection):
    beta = 2.0
    meas = MeasurementModel(DATUM, projection)
    steps, x0, P0, q = flight(seed=int(alpha * 100 + kappa + scale), scale=scale)
    core = CoreSRUKF(x0, P0, q, SigmaWeights(4, alpha, beta, kappa), meas)
    ref = filterpy_ukf(x0, P0, alpha, beta, kappa, meas)
    worst_x = worst_psi = worst_P = 0.0
    psi_deg = []
    for dt, u, y in steps:
        core.predict(dt, u)
        ref.Q = np.diag(q * dt)
        ref.predict(dt=dt, u=u)
        if y is not None:
            core.update(y)
            ref.update(meas.metric_value(y), R=np.diag(r_rows(y)), y=y)
        worst_x = max(worst_x, rel_mean_error(core.x[0], ref.x))
        worst_psi = max(worst_psi, abs(state_residual(core.x[0], ref.x)[3]))
        worst_P = max(worst_P, rel_cov_error(core.P, ref.P))
        psi_deg.append(np.degrees(ref.x[3]))
    assert worst_x <= 1e-9, f"mean differs from FilterPy by {worst_x:.3g} (relative)"
    assert worst_psi <= 1e-9, f"psi differs from FilterPy by {worst_psi:.3g} rad"
    assert worst_P <= 1e-9, f"covariance differs from FilterPy by {worst_P:.3g} (relative)"
    assert core.fallbacks == 0
    # the flight crossed psi = 0 / 360 deg, so the wrapped means and residuals were exercised
    psi_deg = np.array(psi_deg)
    assert (psi_deg > 350).any() and (psi_deg < 10).any()


def linear_model(dt):
    """An affine process x' = F(dt) x + b(dt) and a linear measurement H, in 4 states.

    The core treats state index 3 as an angle; the scenario keeps it near pi with a spread far
    below pi, so the wrapping is never active and the model is exactly linear.
    """
    F = np.eye(4)
    F[0, 3] = 2.0 * dt
    F[1, 2] = -0.5 * dt
    F[2, 1] = 0.1 * dt
    b = np.array([30.0, -10.0, 2.0, 0.0]) * dt
    return F, b


H_LIN = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.3], [0.0, 0.0, 1.0, 0.0]])
Q_LIN = np.array([2.0, 1.0, 0.5, 1e-4])  # per second
R_LIN = np.array([4.0, 2.0, 9.0])


@pytest.mark.parametrize("alpha", [1.0, 0.1])
def test_sr_ukf_equals_linear_kalman_filter_irregular_dt(alpha):
    rng = np.random.default_rng(42)
    w = SigmaWeights(4, alpha, 2.0, 0.0)
    x_true = np.array([0.0, 0.0, 0.0, np.pi])
    x_kf = np.array([5.0, -3.0, 2.0, np.pi + 0.02])
    P_kf = np.diag([25.0, 25.0, 9.0, 1e-3])
    x_sr, S_sr = x_kf[None].copy(), np.linalg.cholesky(P_kf)[None]
    worst_x = worst_P = 0.0
    for k in range(150):
        dt = float(rng.choice([0.01, 0.1, 0.25, 1.0, 2.0]) * rng.uniform(0.5, 1.5))
        F, b = linear_model(dt)
        Q = np.diag(Q_LIN * dt)
        x_true = F @ x_true + b + np.sqrt(Q_LIN * dt) * rng.standard_normal(4)
        # closed-form Kalman filter
        x_kf = F @ x_kf + b
        P_kf = F @ P_kf @ F.T + Q
        x_sr, S_sr, _ = time_update(x_sr, S_sr, np.sqrt(Q)[None], lambda X, F=F, b=b: X @ F.T + b, w)
        rows = [0, 1, 2] if k % 3 else [2]  # partial measurement vectors
        if k % 4 != 3:
            H, R = H_LIN[rows], np.diag(R_LIN[rows])
            z = H @ x_true + np.sqrt(R_LIN[rows]) * rng.standard_normal(len(rows))
            Sinn = H @ P_kf @ H.T + R
            K = np.linalg.solve(Sinn, H @ P_kf).T
            x_kf = x_kf + K @ (z - H @ x_kf)
            P_kf = (np.eye(4) - K @ H) @ P_kf @ (np.eye(4) - K @ H).T + K @ R @ K.T
            pm = predict_measurement(x_sr, S_sr, lambda X, H=H: X @ H.T, w)
            x_sr, S_sr, _, _, _ = measurement_update(x_sr, S_sr, pm, z, np.sqrt(R)[None], w)
        P_sr = S_sr[0] @ S_sr[0].T
        worst_x = max(worst_x, rel_mean_error(x_sr[0], x_kf))
        worst_P = max(worst_P, rel_cov_error(P_sr, P_kf))
    assert worst_x <= 1e-10, f"mean differs from the Kalman filter by {worst_x:.3g}"
    assert worst_P <= 1e-10, f"covariance differs from the Kalman filter by {worst_P:.3g}"
