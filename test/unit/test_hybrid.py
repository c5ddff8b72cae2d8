"""Tests of the hybrid step (shepf_ros.core.hybrid.HybridFilter).

Oracles: FilterPy's ``IMMEstimator`` with ``KalmanFilter`` modes (constant transition
probabilities, linear two-mode model), and the core's own single SR-UKF chain for the
one-mode reduction (itself checked against FilterPy in test_sigma_sr_ukf.py).
"""
import numpy as np
from filterpy.kalman import IMMEstimator, KalmanFilter
from scipy.linalg import expm

from shepf_ros.core.geodesy import Datum, ned_to_geodetic
from shepf_ros.core.hybrid import FilterConfig, HybridFilter
from shepf_ros.core.measurement import MeasurementModel
from shepf_ros.core.model_file import load_model, parse_model
from shepf_ros.core.process import propagate, state_residual
from shepf_ros.core.sigma_points import SigmaWeights
from shepf_ros.core.sr_ukf import measurement_update, predict_measurement, time_update
from shepf_ros.core.types import Measurement

DT = 0.1


class LinearNEH:
    """A linear measurement model with the interface HybridFilter uses (duck-typed).

    ``y.values`` carry (n [m], e [m], h = -d [m]) instead of (lat, lon, h), so that the hybrid
    engine can be compared with linear Kalman filters exactly.
    """

    H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0]])

    def metric(self, X, y):
        return X @ self.H[np.flatnonzero(y.present)].T

    @staticmethod
    def metric_value(y):
        return np.asarray(y.values, float)[np.flatnonzero(y.present)]


Q_IMM = np.array([0.5, 0.5, 0.02, 1e-6])
R_IMM = np.array([4.0, 4.0, 9.0])
RATES = {"LEVEL": {"DESC": 0.5}, "DESC": {"LEVEL": 0.3}}  # 1/s


def two_mode_model():
    return parse_model({
        "modes": [{"name": "LEVEL", "lateral": "heading_hold", "vertical": "constant_height"},
                  {"name": "DESC", "lateral": "heading_hold", "vertical": "descent"}],
        "initial_mode": "LEVEL", "dt_nominal": DT, "imm_rates": RATES,
        "noise": {"P0": [9.0, 9.0, 9.0, 1e-4], "Q0": Q_IMM.tolist(), "R0": R_IMM.tolist()},
    })


def switching_truth(seed, steps=200):
    """Level, descent at 6 m/s, level again; u = (0, 0, v_d, 0, 0, 0): no lateral motion."""
    rng = np.random.default_rng(seed)
    x = np.array([10.0, -20.0, -1500.0, 1.0])
    out = []
    for k in range(steps):
        descending = 60 <= k < 130
        u = np.array([0.0, 0.0, 6.0, 0.0, 0.0, 0.0])
        if descending:
            x[2] += u[2] * DT
        x = x + np.sqrt(Q_IMM) * rng.standard_normal(4)
        z = LinearNEH.H @ x + np.sqrt(R_IMM) * rng.standard_normal(3)
        out.append((u, z))
    return out


def filterpy_imm(x0, P0, M):
    B = np.zeros((4, 6))
    B[2, 2], B[2, 5] = DT, 0.5 * DT * DT  # descent: d += v_d dt + a_d dt^2 / 2
    filters = []
    for Bq in (np.zeros((4, 6)), B):
        kf = KalmanFilter(dim_x=4, dim_z=3, dim_u=6)
        kf.x, kf.P = x0.copy(), P0.copy()
        kf.F, kf.B, kf.H = np.eye(4), Bq, LinearNEH.H.copy()
        kf.Q, kf.R = np.diag(Q_IMM), np.diag(R_IMM)
        filters.append(kf)
    return IMMEstimator(filters, np.array([1.0, 0.0]), M)


def test_constant_rate_hybrid_reproduces_filterpy_imm():
    model = two_mode_model()
    G = model.imm_rates
    M = expm(G * DT)  # FilterPy: M[i, j] = P(mode i -> mode j), rows sum to one
    np.testing.assert_allclose(G, [[-0.5, 0.5], [0.3, -0.3]])  # gamma[i, j] is i -> j as well
    x0 = np.array([10.0, -20.0, -1500.0, 1.0])
    P0 = np.diag(model.P0)
    hf = HybridFilter(model, LinearNEH(), FilterConfig(particles=1, constant_transitions=True),
                      np.random.default_rng(0))
    hf.initialize(x0, P0)
    imm = filterpy_imm(x0, P0, M)
    worst = {"x": 0.0, "P": 0.0, "mu": 0.0, "modes": 0.0}
    mu_desc = []
    for u, z in switching_truth(3):
        r = hf.step(u, DT, Measurement(z, np.ones(3, bool)), None)
        imm.predict(u)
        imm.update(z)
        worst["x"] = max(worst["x"], np.linalg.norm(r.x - imm.x) / np.linalg.norm(imm.x))
        worst["P"] = max(worst["P"], np.linalg.norm(r.P - imm.P) / np.linalg.norm(imm.P))
        worst["mu"] = max(worst["mu"], np.abs(r.alpha - imm.mu).max())
        for q, f in enumerate(imm.filters):
            worst["modes"] = max(worst["modes"], np.linalg.norm(hf.xq[q] - f.x) / np.linalg.norm(f.x))
        mu_desc.append(imm.mu[1])
    assert all(v <= 1e-9 for v in worst.values()), f"largest relative differences: {worst}"
    # the scenario is informative: the descent mode is recognised and then left again
    mu_desc = np.array(mu_desc)
    assert mu_desc[90:130].mean() > 0.8 and mu_desc[170:].mean() < 0.4
    # both modes stayed active throughout (no mode skipped by mode_epsilon)
    assert min(np.min(mu_desc), np.min(1 - mu_desc)) > 10 * model.mode_epsilon


# ------------------------------------------------------------------ one mode
DATUM = Datum(29.3, 90.9, 3567.5)
Q_ONE = np.array([1.0, 1.0, 0.5, 1e-4])  # per 0.1 s


def one_mode_model():
    return parse_model({
        "modes": [{"name": "TN_DT", "lateral": "turning", "vertical": "descent"}],
        "projection": "tangent_plane", "dt_nominal": DT,
        "noise": {"P0": [25.0, 25.0, 25.0, 1e-3], "Q0": Q_ONE.tolist(), "R0": [4.0, 4.0, 9.0],
                  "R0_baro": 16.0},
        "filter": {"alpha": 0.5, "beta": 2.0, "kappa": 0.0},
    })


def test_one_mode_hybrid_reduces_to_the_single_sr_ukf():
    model = one_mode_model()
    meas = MeasurementModel(DATUM, "tangent_plane")
    w = SigmaWeights(4, 0.5, 2.0, 0.0)
    x0 = np.array([800.0, 300.0, -2000.0, np.radians(10.0)])
    P0 = np.diag(model.P0)
    hf = HybridFilter(model, meas, FilterConfig(particles=1), np.random.default_rng(0))
    hf.initialize(x0, P0)
    x, S = x0[None].copy(), np.linalg.cholesky(P0)[None]
    rng = np.random.default_rng(5)
    truth = x0.copy()
    turn = (np.array([True]), np.array([True]))
    worst_x = worst_P = 0.0
    for k in range(120):
        dt = float(rng.uniform(0.05, 0.3))
        psi = truth[3]
        u = np.array([60 * np.cos(psi), 60 * np.sin(psi), 3.0, -60 * 0.05 * np.sin(psi),
                      60 * 0.05 * np.cos(psi), 0.0])  # 0.05 rad/s right turn
        truth = propagate(truth[None], u, dt, *turn)[0]
        lat, lon, h = ned_to_geodetic(*truth[:3], DATUM)
        y = None
        if k % 4 == 1:
            y = Measurement.height(h + 3 * rng.standard_normal())  # baro, R0_baro
        elif k % 4 != 3:
            y = Measurement.fix(lat, lon, h, R=np.array([4.0, 4.0, 9.0]))
        r = hf.step(u, dt, y, None)
        # the same filter written with the sr_ukf pieces
        sqrtQ = np.diag(np.sqrt(Q_ONE * dt / DT))[None]
        x, S, _ = time_update(x, S, sqrtQ, lambda X, u=u, dt=dt: propagate(X, u, dt, *turn), w)
        if y is not None:
            Rrow = np.array([4.0, 4.0, 9.0, 16.0])[y.noise_rows]
            pm = predict_measurement(x, S, lambda X, y=y: meas.metric(X, y), w)
            sqrtR = np.diag(np.sqrt(Rrow))[None]
            x, S, _, _, _ = measurement_update(x, S, pm, meas.metric_value(y), sqrtR, w)
        P = S[0] @ S[0].T
        worst_x = max(worst_x, np.linalg.norm(state_residual(r.x, x[0])) / np.linalg.norm(x[0]))
        worst_P = max(worst_P, np.linalg.norm(r.P - P) / np.linalg.norm(P))
        assert r.alpha.tolist() == [1.0]
    assert worst_x <= 1e-12 and worst_P <= 1e-10, (worst_x, worst_P)


def test_inactive_modes_are_skipped_not_divided_by_zero():
    model = load_model()  # base turn: starts in HH_DT, far from every guard here
    meas = MeasurementModel(model.datum, model.projection)
    hf = HybridFilter(model, meas, FilterConfig(particles=1), np.random.default_rng(0))
    x0 = np.array([0.0, 0.0, -3632.5, np.radians(107.0)])
    hf.initialize(x0, np.diag(model.P0))
    u = np.array([120 * np.cos(np.radians(107.0)), 120 * np.sin(np.radians(107.0)), 5.0, 0, 0, 0])
    for _ in range(20):
        r = hf.step(u, DT, None, None)
        assert np.isfinite(r.x).all() and np.isfinite(r.P).all()
    np.testing.assert_array_equal(r.alpha, [0.0, 0.0, 1.0, 0.0])
    # the never-active modes were not propagated: they still hold the initial state
    for q in (0, 1, 3):
        np.testing.assert_array_equal(hf.xq[q], x0)
    # the fused output is the active mode's; it moved along 107 deg (at most 20 * 0.1 s * 120 m/s:
    # the mean of cos/sin over a spreading azimuth is shorter) and descended exactly 10 m
    np.testing.assert_array_equal(r.x, hf.xq[2])
    assert 200.0 < np.hypot(*r.x[:2]) <= 240.0
    assert abs(np.degrees(np.arctan2(r.x[1], r.x[0])) - 107.0) < 0.5
    assert abs(r.x[2] - (-3632.5 + 10.0)) < 1e-9
