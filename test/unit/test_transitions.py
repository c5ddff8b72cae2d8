"""Tests of shepf_ros.core.transitions: normal CDFs, guard matrices, constant-rate matrices.

Oracles: scipy.stats (multivariate normal CDF with a tight tolerance), scipy.integrate.quad of
the bivariate normal, closed-form orthant probabilities, the two-state Markov chain's closed
form, and 1-D normal CDFs for the base-turn guards (whose Sigma is diagonal).
"""
import numpy as np
import pytest
from scipy import integrate
from scipy.stats import multivariate_normal, norm

from shepf_ros.core.model_file import load_model
from shepf_ros.core.transitions import (
    bivariate_normal_cdf,
    constant_rate_matrix,
    guard_matrix,
    normal_cdf,
    wrap_deg,
)


def bvn_quad(h, k, rho):
    """P(X <= h, Y <= k), standard normals with correlation rho, by 1-D quadrature."""
    s = np.sqrt(1.0 - rho * rho)
    val, _ = integrate.quad(lambda x: norm.pdf(x) * norm.cdf((k - rho * x) / s), -np.inf, h,
                            epsabs=1e-13, epsrel=1e-12, limit=200)
    return val


def mvn_scipy(z, C):
    """scipy's multivariate normal CDF, seeded, at a tolerance far below the tests' ones."""
    return float(multivariate_normal.cdf(z, mean=np.zeros(len(z)), cov=C, abseps=1e-10, releps=1e-10,
                                         rng=np.random.default_rng(0)))


BVN_CASES = [(0.3, -0.4, 0.5), (-1.2, -0.7, -0.6), (2.0, 1.5, 0.9), (-2.5, 3.0, -0.95),
             (0.0, 1.1, 0.4), (-0.8, 0.0, -0.3), (0.0, 0.0, 0.7), (1e-3, -1e-3, 0.2),
             (4.0, -4.0, 0.1), (-3.0, -3.0, 0.99)]


@pytest.mark.parametrize("h,k,rho", BVN_CASES)
def test_bivariate_cdf_matches_quadrature_and_scipy(h, k, rho):
    got = bivariate_normal_cdf(h, k, rho)
    assert got == pytest.approx(bvn_quad(h, k, rho), abs=1e-10)
    C = np.array([[1.0, rho], [rho, 1.0]])
    assert got == pytest.approx(mvn_scipy(np.array([h, k]), C), abs=1e-8)


def test_bivariate_orthant_closed_form():
    for rho in (-0.9, -0.3, 0.0, 0.5, 0.95):
        expected = 0.25 + np.arcsin(rho) / (2 * np.pi)
        assert bivariate_normal_cdf(0.0, 0.0, rho) == pytest.approx(expected, abs=1e-14)


def test_bivariate_degenerate_correlations():
    assert bivariate_normal_cdf(0.5, 1.0, 1.0) == pytest.approx(norm.cdf(0.5), abs=1e-14)
    assert bivariate_normal_cdf(0.5, 1.0, -1.0) == pytest.approx(norm.cdf(0.5) - norm.cdf(-1.0), abs=1e-14)
    assert bivariate_normal_cdf(-1.0, 0.5, -1.0) == 0.0


def test_normal_cdf_1d_and_diagonal():
    assert normal_cdf(np.array([1.3]), np.array([[4.0]])) == pytest.approx(norm.cdf(0.65), abs=1e-15)
    z = np.array([1.0, -2.0, 0.5])
    C = np.diag([2.0, 3.0, 0.5])
    expected = np.prod(norm.cdf(z / np.sqrt(np.diag(C))))
    assert normal_cdf(z, C) == pytest.approx(expected, abs=1e-14)
    assert normal_cdf(z, C) == pytest.approx(mvn_scipy(z, C), abs=1e-8)


@pytest.mark.parametrize("seed", range(5))
def test_normal_cdf_correlated_2d_scaled(seed):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((2, 2)) * [[3.0], [0.5]]
    C = A @ A.T + 0.1 * np.eye(2)
    z = rng.standard_normal(2) * np.sqrt(np.diag(C))
    sd = np.sqrt(np.diag(C))
    rho = C[0, 1] / (sd[0] * sd[1])
    assert normal_cdf(z, C) == pytest.approx(bvn_quad(z[0] / sd[0], z[1] / sd[1], rho), abs=1e-10)
    assert normal_cdf(z, C) == pytest.approx(mvn_scipy(z, C), abs=1e-8)


# Three or more correlated guard rows go to scipy's QMC integration, documented to abseps 1e-5;
# a guard probability needs no more. The tolerance below is twice that documented accuracy.
TOL_3D = 2e-5


def test_normal_cdf_3d_orthant_closed_form():
    # P(Z <= 0) in 3-D: 1/8 + (asin r12 + asin r13 + asin r23) / (4 pi)
    C = np.array([[2.0, 0.6, -0.4], [0.6, 1.0, 0.3], [-0.4, 0.3, 0.5]])
    sd = np.sqrt(np.diag(C))
    r = C / np.outer(sd, sd)
    expected = 0.125 + (np.arcsin(r[0, 1]) + np.arcsin(r[0, 2]) + np.arcsin(r[1, 2])) / (4 * np.pi)
    assert normal_cdf(np.zeros(3), C) == pytest.approx(expected, abs=TOL_3D)


def test_normal_cdf_3d_against_scipy_tight():
    C = np.array([[2.0, 0.6, -0.4], [0.6, 1.0, 0.3], [-0.4, 0.3, 0.5]])
    z = np.array([0.7, -0.2, 0.4])
    assert normal_cdf(z, C) == pytest.approx(mvn_scipy(z, C), abs=TOL_3D)


def test_normal_cdf_3d_is_deterministic():
    # same inputs, same probability: the estimators promise bit-identical runs for one seed
    C = np.array([[2.0, 0.6, -0.4], [0.6, 1.0, 0.3], [-0.4, 0.3, 0.5]])
    z = np.array([0.7, -0.2, 0.4])
    values = {normal_cdf(z, C) for _ in range(4)}
    assert len(values) == 1, f"3-D normal CDF varies between calls: {sorted(values)}"


def test_wrap_deg():
    np.testing.assert_allclose(wrap_deg(np.array([0.0, 190.0, -190.0, 360.0, 540.0, -180.0])),
                               [0.0, -170.0, 170.0, 0.0, 180.0, 180.0])


# ---------------------------------------------------------------- base-turn guards (DESIGN.md 3)
HH_CH, TN_CH, HH_DT, TN_DT = range(4)
MU_34 = (-2239.767, -108.127)  # m3 -> m4: (d, -psi_deg)
SD_34 = (3.046, 1.862)
MU_43 = (-2084.072, -274.845)
SD_43 = (2.536, 1.387)
MU_31 = -1783.758
SD_31 = 1.653


def states(d, psi_deg, P_diag=(1.0, 1.0, 0.0, 0.0)):
    """All four modes at the same (0, 0, d, psi) with covariance diag(P_diag) (psi in rad^2)."""
    x = np.tile([0.0, 0.0, d, np.radians(psi_deg)], (4, 1))
    P = np.tile(np.diag(P_diag).astype(float), (4, 1, 1))
    return x, P


def expected_34(d, psi_deg, var_d=0.0, var_psi_deg2=0.0):
    z1 = (d - MU_34[0]) / np.sqrt(SD_34[0] ** 2 + var_d)
    z2 = (-psi_deg - MU_34[1]) / np.sqrt(SD_34[1] ** 2 + var_psi_deg2)
    return norm.cdf(z1) * norm.cdf(z2)


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_rows_sum_to_one_everywhere(model):
    rng = np.random.default_rng(0)
    for _ in range(200):
        x, P = states(rng.uniform(-4000, -1000), rng.uniform(0, 360), (4.0, 4.0, rng.uniform(0, 50), 1e-3))
        G = guard_matrix(model, x, P)
        assert G.shape == (4, 4)
        assert (G >= 0).all() and (G <= 1).all()
        np.testing.assert_allclose(G.sum(axis=1), 1.0, atol=1e-12)


def test_far_from_guards_is_identity(model):
    x, P = states(-3600.0, 200.0)  # high above WPT1 and not yet on the inbound track
    np.testing.assert_allclose(guard_matrix(model, x, P), np.eye(4), atol=1e-12)


def test_guard_m3_to_m4_exactly_at_the_waypoint(model):
    # z = 0 in both rows: Phi = 1/2 * 1/2; m3 -> m1 is far (d << -1783.758)
    x, P = states(MU_34[0], -MU_34[1])
    G = guard_matrix(model, x, P)
    assert G[HH_DT, TN_DT] == pytest.approx(0.25, abs=1e-9)
    assert G[HH_DT, HH_DT] == pytest.approx(0.75, abs=1e-9)
    assert G[HH_DT, HH_CH] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(G[[HH_CH, TN_CH]], np.eye(4)[[HH_CH, TN_CH]], atol=1e-12)


@pytest.mark.parametrize("d,psi_deg", [(-2245.0, 105.0), (-2236.0, 109.0), (-2230.0, 100.0),
                                       (-2239.767, 108.127 + 360.0)])
def test_guard_m3_to_m4_matches_normal_cdf(model, d, psi_deg):
    x, P = states(d, psi_deg)
    G = guard_matrix(model, x, P)
    g = expected_34(d, psi_deg % 360.0)
    assert G[HH_DT, TN_DT] == pytest.approx(g, abs=1e-12)
    assert G[HH_DT, HH_DT] == pytest.approx(1.0 - g, abs=1e-12)


def test_guard_uses_the_mode_covariance_in_guard_units(model):
    var_d, var_psi = 16.0, np.radians(2.0) ** 2  # psi variance in rad^2 -> (2 deg)^2 in guard units
    d, psi_deg = -2235.0, 106.0
    x, P = states(d, psi_deg, (1.0, 1.0, var_d, var_psi))
    G = guard_matrix(model, x, P)
    assert G[HH_DT, TN_DT] == pytest.approx(expected_34(d, psi_deg, var_d, 4.0), abs=1e-12)


def test_guard_m4_to_m3_wraps_the_azimuth(model):
    # inbound track 274.845 deg: z2 = -psi + 274.845 wrapped; at psi = 274.845 deg Phi(z2) = 1/2
    for psi in (274.845, 274.845 - 360.0):
        x, P = states(MU_43[0], psi)
        assert guard_matrix(model, x, P)[TN_DT, HH_DT] == pytest.approx(0.25, abs=1e-9)
    x, P = states(-2080.0, 273.0)
    z1 = (-2080.0 - MU_43[0]) / SD_43[0]
    z2 = (-273.0 - MU_43[1]) / SD_43[1]
    assert guard_matrix(model, x, P)[TN_DT, HH_DT] == pytest.approx(norm.cdf(z1) * norm.cdf(z2), abs=1e-12)


def test_guard_m3_to_m1_level_off_and_row_renormalised(model):
    x, P = states(MU_31, 10.0)  # at the level-off height, azimuth far below 108 deg: m3->m4 fires too
    G = guard_matrix(model, x, P)
    g31 = 0.5
    g34 = expected_34(MU_31, 10.0)
    assert g34 == pytest.approx(1.0, abs=1e-9)
    # gamma_33 = 1 - g31 - g34 clipped at 0, then the row renormalised over (g31, g34)
    assert G[HH_DT, HH_DT] == 0.0
    assert G[HH_DT, HH_CH] == pytest.approx(g31 / (g31 + g34), abs=1e-9)
    assert G[HH_DT, TN_DT] == pytest.approx(g34 / (g31 + g34), abs=1e-9)
    x, P = states(MU_31 + 3 * SD_31, 200.0)  # below the level-off height on the inbound leg
    G = guard_matrix(model, x, P)
    assert G[HH_DT, HH_CH] == pytest.approx(norm.cdf(3.0), abs=1e-12)


def test_constant_rate_matrix_two_state_closed_form():
    a, b, dt = 0.3, 0.05, 0.7
    G = np.array([[-a, a], [b, -b]])
    e = np.exp(-(a + b) * dt)
    expected = np.array([[b + a * e, a - a * e], [b - b * e, a + b * e]]) / (a + b)
    np.testing.assert_allclose(constant_rate_matrix(G, dt), expected, atol=1e-14)


def test_constant_rate_matrix_of_the_model_is_stochastic(model):
    for dt in (0.0, 0.1, 1.0, 30.0):
        M = constant_rate_matrix(model.imm_rates, dt)
        np.testing.assert_allclose(M.sum(axis=1), 1.0, atol=1e-12)
        assert (M >= 0).all()
    # oracle: the Kolmogorov forward equation dp/dt = p G integrated numerically from each mode
    G, T = model.imm_rates, 20.0
    for i in range(4):
        sol = integrate.solve_ivp(lambda t, p: p @ G, (0.0, T), np.eye(4)[i], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(constant_rate_matrix(G, T)[i], sol.y[:, -1], atol=1e-10)
