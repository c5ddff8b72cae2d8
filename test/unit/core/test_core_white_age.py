"""The white part of the fixes' age (core.noise: the age change over one and two fix intervals),
how it splits the age between Q and R (``noise.timing_noise``), and the fix's along-track row
that takes it (``bank.update``, ``noise.vb_update``).

Oracles: (a) a reference written here from the simulated residuals over one and two intervals
(scipy's chi-square median as the constant), to 1e-9; (b) the simulated white part itself
(seeded Monte Carlo, three standard errors); (c) closed forms of the split; (d) the linear
Kalman update with the full 2 x 2 fix noise ``R0 I + r V^2 u u^T`` (u the input's direction),
which the turned, diagonal rows must equal on both kernel backends; (e) the conditional second
moment of the adapted noise given the innovation, from the joint Gaussian of (noise, innovation).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from core_helpers import feed_fixes
from scipy import stats

from shepf_ros.core import bank, kernels, noise
from shepf_ros.core.filter_config import FilterConfig
from shepf_ros.core.geodesy import Datum, ned_to_geodetic
from shepf_ros.core.mode_kind import ModeKind
from shepf_ros.core.model_file import load_model
from shepf_ros.core.observation import Observer
from shepf_ros.core.types import BARO, EAST, NORTH, Measurement

HEADING = np.radians(30.0)
UNIT = np.array([np.cos(HEADING), np.sin(HEADING)])  # along the track (n, e)
ACROSS = np.array([-UNIT[1], UNIT[0]])


def walk_and_white_fixes(n: int, speed: float, period_s: float, walk_s2: float, white_s: float,
                         fix_sigma_m: float, seed: int):
    """Fixes (stamps (n,), positions (n, 2) [m]) of a straight flight at ``speed`` [m/s] whose
    positions are ``tau`` old: a random walk of variance ``walk_s2`` [s^2] per fix interval plus
    white ages of sigma ``white_s`` [s]; plus isotropic fix noise."""
    rng = np.random.default_rng(seed)
    t = 100.0 + period_s * np.arange(n)
    tau = np.cumsum(rng.normal(0.0, np.sqrt(walk_s2), n)) + rng.normal(0.0, white_s, n)
    p = (speed * (t - tau))[:, None] * UNIT + rng.normal(0.0, fix_sigma_m, (n, 2))
    return t, p


def median_variances(p: np.ndarray, v: np.ndarray, lag: int, speed: float, period: float):
    """Along- and across-track median variance estimates [s^2] of the displacement over ``lag``
    fixes less the input's, over the speed: the reference, written apart from the code."""
    r = (p[lag:] - p[:-lag] - v * period * lag) / speed  # (N - lag, 2) [s]
    c = stats.chi2(1).median()
    return np.median((r @ UNIT) ** 2) / c, np.median((r @ ACROSS) ** 2) / c


def test_white_age_equals_the_reference_and_is_consistent_with_the_simulated_one():
    window = 10_000
    model = load_model("aircraft")
    settings = dataclasses.replace(model.filter_defaults, velocity_noise_window=window)
    speed, period, walk, white, fix_sigma = 200.0, 5.0, 0.1, 0.5, 15.0
    t, p = walk_and_white_fixes(window + 1, speed, period, walk, white, fix_sigma, seed=4)
    v = speed * UNIT
    ns = feed_fixes(noise.initial_noise(model, settings), t, p, v)
    assert ns.n_tau == window
    va1, vc1 = median_variances(p, v, 1, speed, period)
    va2, vc2 = median_variances(p, v, 2, speed, period)  # every pair two apart (the first fix has none)
    # a median variance's standard error is va / (2 f(m) m sqrt(n)), f the chi-square(1) density
    # at its median m; of the white part (2 g1 - g2) / 2 with g1, g2 taken as independent
    chi2 = stats.chi2(1)
    se_rel = 1.0 / (2 * chi2.pdf(chi2.median()) * chi2.median())
    se1 = se_rel * np.hypot(va1, vc1) / np.sqrt(window)
    se2 = se_rel * np.hypot(va2, vc2) / np.sqrt(window - 1)
    se = 0.5 * np.hypot(2 * se1, se2)
    point = ((2 * (va1 - vc1)) - (va2 - vc2)) / 2
    assert ns.white_tau == pytest.approx(point - 1.0 * se, rel=1e-9)  # one standard error below
    # consistent: gamma_1 = walk + 2 white^2, gamma_2 = 2 walk + 2 white^2
    assert abs(point - white**2) < 3 * se, (point, white**2, se)


def test_a_random_walk_age_has_no_white_part():
    """Only a walk (and fix noise): the white part is within its noise of 0, so the split keeps
    nearly all of the age change in Q."""
    window = 5_000
    model = load_model("aircraft")
    settings = dataclasses.replace(model.filter_defaults, velocity_noise_window=window)
    speed, period, walk = 200.0, 5.0, 0.3
    t, p = walk_and_white_fixes(window + 1, speed, period, walk, 0.0, 5.0, seed=9)
    ns = feed_fixes(noise.initial_noise(model, settings), t, p, speed * UNIT)
    assert 0.0 <= ns.white_tau < 0.05 * walk, ns.white_tau
    rate, white = noise.timing_noise(ns, model)
    assert white == ns.white_tau and rate * ns.t_f > 0.9 * ns.var_dtau


def test_timing_noise_splits_the_age_change_between_the_walk_and_the_white_part():
    """Closed forms: the change over a fix period (the floor's, or the measured one where larger)
    less twice the white part is the walk over that period; the white part is at most half of
    the change; unmeasured it is 0; no fix period yet, or no timing term: the floor's rate."""
    model = load_model("aircraft")
    p = model.process
    t_f = 10.0
    floor = noise.timing_rate(p.timing, p.timing_correlation, t_f) * t_f  # [s^2] over t_f
    ns = noise.initial_noise(model, model.filter_defaults)._replace(t_f=t_f)
    assert noise.timing_noise(ns, model) == pytest.approx((floor / t_f, 0.0), rel=1e-12)
    ns_w = ns._replace(white_tau=0.2 * floor)
    assert noise.timing_noise(ns_w, model) == pytest.approx((0.6 * floor / t_f, 0.2 * floor), rel=1e-12)
    ns_m = ns._replace(var_dtau=3.0 * floor, white_tau=floor)
    assert noise.timing_noise(ns_m, model) == pytest.approx((floor / t_f, floor), rel=1e-12)
    ns_cap = ns._replace(white_tau=5.0 * floor)
    assert noise.timing_noise(ns_cap, model) == pytest.approx((0.0, 0.5 * floor), abs=1e-15)
    assert noise.timing_noise(ns_w._replace(t_f=np.nan), model) == (p.timing, 0.0)
    untimed = dataclasses.replace(model, process=dataclasses.replace(p, timing=0.0))
    assert noise.timing_noise(ns_w, untimed) == (0.0, 0.0)
    # and Q takes the walk: n and e get rate V^2 dt more than without a timing term
    kinds = np.array([ModeKind.HEADING_HOLD_CONSTANT_HEIGHT])
    dt, speed = 0.5, 230.0
    q = (noise.process_noise(ns_w, model, kinds, dt, speed)
         - noise.process_noise(ns_w, untimed, kinds, dt, speed))
    np.testing.assert_allclose(q[0, :2], 0.6 * floor / t_f * speed**2 * dt, rtol=1e-9)


def _one_filter_update(white: float, backend: str, velocity: np.ndarray):
    """bank.update of one filter at the datum with a fix 40 m north-east of it and the input
    ``velocity`` (3,) [m/s]: returns (x, P posterior, the filter's prior P, the fix's NED (3,),
    the reported variances (3,) (north and east unequal), the update's NIS)."""
    model = load_model("aircraft")
    datum = Datum(47.0, 8.0, 500.0)
    observer = Observer(datum, model.projection, model.layout)
    cfg = FilterConfig("sr_ukf", None, False, False, model.filter_defaults)  # R is the report
    n = model.layout.dim
    rng = np.random.default_rng(5)
    L = rng.normal(0.0, 1.0, (n, n))
    P = L @ L.T / n + np.diag(np.r_[400.0, 300.0, 200.0, np.full(n - 3, 0.01)])
    P[3:, :3] = P[:3, 3:] = 0.0  # position independent of the rest (a linear measurement of it)
    P[3:, 3:] = np.diag(np.full(n - 3, 0.01))
    x = np.zeros(n)
    x[3] = np.arctan2(velocity[1], velocity[0])
    fix_ned = np.array([30.0, 25.0, -12.0])
    lat, lon, h = ned_to_geodetic(*fix_ned, datum)
    R_rep = np.array([36.0, 64.0, 81.0])
    y = Measurement.fix(float(lat), float(lon), float(h), R=R_rep)
    ns = noise.initial_noise(model, cfg.settings)._replace(t_f=1.0, white_tau=white)
    u = np.r_[velocity, 0.0, 0.0, 0.0]
    ctx = bank.StepContext(u, 0.0, np.eye(3), np.eye(3))
    sw = bank.sigma_weights(model, cfg.settings)
    with kernels.using(backend):
        res = bank.update(model, observer, cfg, ns, x[None], np.linalg.cholesky(P)[None], np.ones(1), y,
                          ctx, sw, None)
    S_post = res.S[0]
    return res.x[0], S_post @ S_post.T, P, fix_ned, R_rep, res.nis


def _kalman(P: np.ndarray, fix_ned: np.ndarray, R: np.ndarray):
    """The linear Kalman update of the position (n, e, d) of a state at 0 with the fix (n, e, up
    = -d): posterior mean and covariance of the whole state, and the innovation's NIS."""
    n = P.shape[0]
    H = np.zeros((3, n))
    H[0, 0] = H[1, 1] = 1.0
    H[2, 2] = -1.0
    z = np.array([fix_ned[0], fix_ned[1], -fix_ned[2]])
    Syy = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(Syy)
    return K @ z, P - K @ H @ P, float(z @ np.linalg.solve(Syy, z))


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("white", [0.0, 0.004])
def test_the_fix_update_with_a_white_age_is_the_kalman_update_with_along_track_noise(backend, white):
    """The turned rows' noise: the reported north / east variances as the diagonal of their
    turn (``bank._variances_in_track_axes``), plus ``r V^2`` along; the NIS the gate tests
    includes it."""
    if backend == "numba" and not kernels.HAVE_NUMBA:
        pytest.skip("numba not installed")
    velocity = np.array([150.0, 200.0, 0.0])  # 250 m/s
    x, P_post, P, fix_ned, R_rep, nis = _one_filter_update(white, backend, velocity)
    R = np.diag(R_rep)
    if white > 0:
        u = velocity[:2] / np.linalg.norm(velocity[:2])
        U = np.array([u, [-u[1], u[0]]])  # (along, across) = U (n, e)
        along_across = np.diag(np.diag(U @ np.diag(R_rep[:2]) @ U.T)) + np.diag([white * 250.0**2, 0.0])
        R[:2, :2] = U.T @ along_across @ U
    x_ref, P_ref, nis_ref = _kalman(P, fix_ned, R)
    np.testing.assert_allclose(x[:3], x_ref[:3], atol=1e-4)
    np.testing.assert_allclose(P_post[:3, :3], P_ref[:3, :3], rtol=1e-5, atol=1e-6)
    assert nis == pytest.approx(nis_ref, rel=1e-5)


def test_a_slow_input_keeps_the_fix_rows_north_and_east():
    """Below CRUISE_SPEED the input has no direction to turn the rows to: the fix has its own
    noise only, whatever the white part."""
    velocity = np.array([1.0, 1.0, 0.0]) * noise.CRUISE_SPEED * 0.5
    x, P_post, P, fix_ned, R_rep, _ = _one_filter_update(0.004, "numpy", velocity)
    x_ref, P_ref, _ = _kalman(P, fix_ned, np.diag(R_rep))
    np.testing.assert_allclose(x[:3], x_ref[:3], atol=1e-4)


def test_vb_update_with_a_known_part_takes_the_adapted_parts_posterior_moment():
    """noise.vb_update's fixed point with a known variance c beside the adapted R: the
    increment of beta is E[v^2 | r] / (2 ref) for the adapted noise v, from the joint Gaussian
    of (v, r) with r = h + v + w, h ~ N(0, Pzz), w ~ N(0, c); with c = 0 the update is the plain
    one. The returned R solves R = beta / alpha (scale times ref) with that increment."""
    model = load_model("aircraft")
    settings = model.filter_defaults
    ns = noise.initial_noise(model, settings)._replace(alpha=np.full(4, 6.0), beta=np.full(4, 3.0))
    rows = np.array([NORTH, EAST, BARO])
    ref = np.array([20.0, 20.0, 50.0])
    reported = np.full(6, np.nan)  # none reported: no floor on the scale
    r = np.array([9.0, -2.0, 4.0])
    Pzz = np.array([30.0, 30.0, 10.0])
    known = np.array([70.0, 0.0, 0.0])
    new, R = noise.vb_update(ns, model, settings, rows, ref, reported, r, Pzz, known)
    rho = settings.forgetting_factor
    for k, row in enumerate(rows):
        cov = np.array([[R[k], R[k]], [R[k], Pzz[k] + R[k] + known[k]]])  # (v, r)
        mean_v = cov[0, 1] / cov[1, 1] * r[k]
        var_v = cov[0, 0] - cov[0, 1] ** 2 / cov[1, 1]
        increment = 0.5 * (mean_v**2 + var_v) / ref[k]  # of beta
        alpha = rho * ns.alpha[row] + 0.5
        # the fixed point, to VB_TOLERANCE (1e-4 in R)
        assert new.beta[row] - rho * ns.beta[row] == pytest.approx(increment, rel=1e-3)
        assert R[k] == pytest.approx(new.beta[row] / new.alpha[row] * ref[k], rel=1e-12)
        assert new.alpha[row] == pytest.approx(alpha, rel=1e-12)
    plain_state, plain = noise.vb_update(ns, model, settings, rows[1:], ref[1:], reported, r[1:], Pzz[1:])
    np.testing.assert_array_equal(plain, R[1:])
