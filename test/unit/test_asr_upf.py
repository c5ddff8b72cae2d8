"""Tests of the ASR-UPF (shepf_ros.core.asr_upf and its use in shepf_ros.core.hybrid).

Oracles: scipy.stats / scipy.special for the densities, a closed-form Kalman filter for the
particle filter's limit on a linear-Gaussian model, and the simulated truth's R for the
adaptive noise estimate.
"""
import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from shepf_ros.core import asr_upf
from shepf_ros.core.geodesy import Datum, geodetic_to_ned, ned_to_geodetic
from shepf_ros.core.hybrid import FilterConfig, HybridFilter
from shepf_ros.core.measurement import MeasurementModel
from shepf_ros.core.model_file import parse_model
from shepf_ros.core.types import Measurement

DATUM = Datum(47.0, 8.0, 500.0)
U_REST = np.zeros(6)  # V = 0: every lateral sub-model is the identity, heading hold + level: x' = x


def test_fading_weight_closed_form():
    b = 0.9
    assert asr_upf.fading_weight(1, b) == pytest.approx(1.0 / (1.0 + b))
    assert asr_upf.fading_weight(2, b) == pytest.approx((1 - b) / (1 - b**3))
    assert asr_upf.fading_weight(10_000, b) == pytest.approx(1 - b)


def test_log_normal_diag_matches_scipy():
    rng = np.random.default_rng(0)
    r = rng.standard_normal((5, 3))
    var = rng.uniform(0.1, 4.0, (5, 3))
    expected = [multivariate_normal(np.zeros(3), np.diag(v)).logpdf(x) for x, v in zip(r, var, strict=True)]
    np.testing.assert_allclose(asr_upf.log_normal_diag(r, var), expected, rtol=1e-12)


def test_draw_from_posterior_density_and_moments():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((4, 4)) * np.array([[1.0], [1.0], [1.0], [0.1]])  # psi sd < 0.3 rad
    P = A @ A.T + np.diag([1.0, 1.0, 1.0, 1e-3])
    S = np.linalg.cholesky(P)
    x = np.array([10.0, -5.0, 3.0, 1.0])
    xs, log_q = asr_upf.draw_from_posterior(np.tile(x, (20000, 1)), np.tile(S, (20000, 1, 1)),
                                            np.random.default_rng(2))
    # psi comes back wrapped to [0, 2 pi): compare the unwrapped draw with scipy's density
    d = xs - x
    d[:, 3] = np.mod(d[:, 3] + np.pi, 2 * np.pi) - np.pi
    np.testing.assert_allclose(log_q[:50], multivariate_normal(np.zeros(4), P).logpdf(d[:50]), rtol=1e-10)
    assert ((xs[:, 3] >= 0) & (xs[:, 3] < 2 * np.pi)).all()
    # moments: mean within 4 standard errors, covariance within 5 %
    se = np.sqrt(np.diag(P) / len(xs))
    assert (np.abs(d.mean(axis=0)) < 4 * se).all()
    np.testing.assert_allclose(np.cov(d.T), P, rtol=0.05, atol=0.05 * np.abs(P).max())


def test_log_predictive_matches_scipy():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((3, 4, 4))
    S = np.linalg.cholesky(A @ np.swapaxes(A, -1, -2) + np.eye(4))
    xp = rng.standard_normal((3, 4))
    xs = xp + rng.standard_normal((3, 4))
    expected = [multivariate_normal(m, s @ s.T).logpdf(v) for v, m, s in zip(xs, xp, S, strict=True)]
    np.testing.assert_allclose(asr_upf.log_predictive(xs, xp, S), expected, rtol=1e-11)


def test_normalise_and_effective_sample_size():
    rng = np.random.default_rng(4)
    logw = rng.normal(0, 3, (2, 50))
    n = asr_upf.normalise_log_weights(logw)
    np.testing.assert_allclose(n, logw - logsumexp(logw, axis=1, keepdims=True), atol=1e-12)
    w = np.exp(n)
    np.testing.assert_allclose(asr_upf.effective_sample_size(n), 1.0 / np.sum(w * w, axis=1), rtol=1e-12)
    assert asr_upf.effective_sample_size(np.full(50, -np.log(50))) == pytest.approx(50.0)


# ------------------------------------------------------------ particle filter -> Kalman filter
Q_RW = np.array([4.0, 4.0, 4.0, 1e-6])  # random-walk variances per 0.1 s step [m^2, rad^2]
R_RW = np.array([1.0, 1.0, 1.0])  # fix noise north, east, up [m^2]


def random_walk_model(Q, R0, P0, importance_prior="predictive"):
    return parse_model({
        "modes": [{"name": "HH_CH", "lateral": "heading_hold", "vertical": "constant_height"}],
        "projection": "tangent_plane", "dt_nominal": 0.1,
        "noise": {"P0": list(P0), "Q0": list(Q), "R0": list(R0), "q_min": [1e-6] * 4, "r_min": [1e-4] * 3},
        "filter": {"importance_prior": importance_prior},
    })


def random_walk_fixes(seed, steps, Q, R):
    """Truth x_k = x_{k-1} + w within metres of the datum (geodesy linear to ~1e-5 m), fixes."""
    rng = np.random.default_rng(seed)
    x = np.array([0.0, 0.0, 0.0, 1.0])
    fixes = []
    for _ in range(steps):
        x = x + np.sqrt(Q) * rng.standard_normal(4)
        z = x[:3] + np.sqrt(R) * rng.standard_normal(3)
        fixes.append(Measurement.fix(*ned_to_geodetic(*z, DATUM)))
    return fixes


def kalman_positions(fixes, P0):
    """Closed-form KF of the position random walk, with the fixes converted to NED."""
    x, P = np.zeros(3), np.diag(P0[:3])
    out = []
    for y in fixes:
        P = P + np.diag(Q_RW[:3])
        z = np.array(geodetic_to_ned(*y.values, DATUM))
        K = P @ np.linalg.inv(P + np.diag(R_RW))
        x = x + K @ (z - x)
        P = (np.eye(3) - K) @ P
        out.append(x)
    return np.array(out), P


def particle_positions(model, fixes, N, seed, importance_prior):
    cfg = FilterConfig(particles=N, sampling=True, adaptive=False, importance_prior=importance_prior)
    hf = HybridFilter(model, MeasurementModel(DATUM, "tangent_plane"), cfg, np.random.default_rng(seed))
    hf.initialize(np.array([0.0, 0.0, 0.0, 1.0]), np.diag(model.P0))
    return np.array([hf.step(U_REST, 0.1, y, None).x[:3] for y in fixes])


PARTICLES = (30, 300, 3000)
EFFICIENCY = 0.1


@pytest.mark.parametrize("importance_prior", ["transition", "predictive"])
def test_particle_estimate_converges_to_kalman_filter(importance_prior):
    """RMS distance to the KF mean falls like 1 / sqrt(N) (Monte Carlo error of a weighted mean).

    Here R << Q per axis, so the particles' SR-UKF proposal N(x^+, P^+) is close to the optimal
    one (variance 0.83 against 0.80 m^2); the unobserved azimuth random walk makes the
    proposal of psi (k+1) times wider than its transition density after k steps, which costs
    an efficiency N_eff / N ~ sqrt(2k + 1) / (k + 1) ~ 0.3 at k = 20. Bound at the largest N:
    the error of an estimate as good as EFFICIENCY * N independent posterior draws,
    ``sqrt(tr P_KF) / sqrt(EFFICIENCY * N)``, a third of the efficiency the theory gives.
    Between successive N (x10) the error must fall by at least 2 (1 / sqrt(N): 3.16).
    """
    P0 = np.array([4.0, 4.0, 4.0, 1e-6])
    model = random_walk_model(Q_RW, R_RW, P0, importance_prior)
    rms = np.zeros(len(PARTICLES))
    seeds = range(5)
    for seed in seeds:
        fixes = random_walk_fixes(seed, 20, Q_RW, R_RW)
        kf, P_kf = kalman_positions(fixes, P0)
        for i, N in enumerate(PARTICLES):
            pf = particle_positions(model, fixes, N, 100 + seed, importance_prior)
            rms[i] += np.sqrt(np.mean(np.sum((pf - kf) ** 2, axis=1))) / len(seeds)
    sigma = np.sqrt(np.trace(P_kf))
    bound = sigma / np.sqrt(EFFICIENCY * PARTICLES[-1])
    table = ", ".join(f"N={N}: {e:.3f} m" for N, e in zip(PARTICLES, rms, strict=True))
    assert rms[0] / rms[1] >= 2.0 and rms[1] / rms[2] >= 2.0, f"error does not fall like 1/sqrt(N): {table}"
    assert rms[-1] <= bound, f"error {rms[-1]:.3f} m at N={PARTICLES[-1]} above {bound:.3f} m: {table}"


# ------------------------------------------------------------ adaptive R (eqs. 5-8)
@pytest.mark.parametrize("r_factor", [10.0, 1.0])
def test_adaptive_r_recovers_the_true_measurement_noise(r_factor):
    """Adaptive SR-UKF (one particle), assumed R0, true R = r_factor * R0, 2000 fixes at 10 Hz.

    Tolerance: with forgetting factor b = 0.9 the weights d_k -> 1 - b = 0.1, an exponential
    window of (1 + b) / (1 - b) = 19 effective samples of ``r^2 - H P H^T``, each with relative
    standard deviation ~ sqrt(2) S / R ~ 1.6 (S = H P H^T + R, P ~ R / 4 here), so one estimate
    scatters by ~0.37 R and is skewed like a chi-square of 19 degrees of freedom (median 0.97 of
    its mean). The median over the last 1000 steps (~50 independent windows) is then within
    ~5 % of 0.97 R; the accepted band [0.8, 1.25] R leaves room for the filter's own lag.
    The starting point R0 = R / 10 is far outside it.
    """
    Q = np.array([0.25, 0.25, 0.25, 1e-6])
    R0 = np.array([1.0, 1.0, 2.0])
    R_true = r_factor * R0
    P0 = np.array([4.0, 4.0, 4.0, 1e-6])
    model = random_walk_model(Q, R0, P0)
    hf = HybridFilter(model, MeasurementModel(DATUM, "tangent_plane"),
                      FilterConfig(particles=1, adaptive=True), np.random.default_rng(0))
    hf.initialize(np.array([0.0, 0.0, 0.0, 1.0]), np.diag(P0))
    rng = np.random.default_rng(11)
    x = np.array([0.0, 0.0, 0.0, 1.0])
    R_hat = []
    for _ in range(2000):
        x = x + np.sqrt(Q) * rng.standard_normal(4)
        z = x[:3] + np.sqrt(R_true) * rng.standard_normal(3)
        hf.step(U_REST, 0.1, Measurement.fix(*ned_to_geodetic(*z, DATUM)), None)
        R_hat.append(hf.Rm[0, :3].copy())
    ratio = np.median(np.array(R_hat[1000:]), axis=0) / R_true  # (3,) north, east, up
    assert ((ratio > 0.8) & (ratio < 1.25)).all(), (
        f"median adapted R / true R = {np.round(ratio, 3).tolist()} (north, east, up); "
        f"adapted Q / true Q = {np.round(hf.Qm[0, :3] / Q[:3], 4).tolist()}")
