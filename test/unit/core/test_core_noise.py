"""Noise estimation (core.noise): the velocity-noise estimator and variational-Bayes R.

Oracles: (a) white noise of known variance (seeded Monte Carlo over independent channels, a
z-test on their mean); (b) the true R of simulated fixes, and a reference variational-Bayes
Kalman filter (Sarkka & Nummenmaa 2009) written here for a scalar linear model; (c) the
monotonicity of the Riccati recursion in R: a filter whose R never goes below the reported
variance has a posterior covariance never below that of the filter that uses the reported
variance itself.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pymap3d
import pytest
from scipy import stats

from shepf_ros.core import noise
from shepf_ros.core.estimators import make_estimator
from shepf_ros.core.filter_config import FilterSettings
from shepf_ros.core.mode_kind import ModeKind
from shepf_ros.core.model_file import load_model, parse_model
from shepf_ros.core.noise import VB_ITERATIONS, VB_TOLERANCE
from shepf_ros.core.types import BARO, Measurement

DATUM = {"lat_deg": 29.3, "lon_deg": 90.9, "h_m": 3567.5}


# ------------------------------------------------------------------ (a) velocity noise
@pytest.mark.parametrize("intervals", ["equal", "unequal"])
def test_velocity_noise_estimator_is_the_median_of_the_window_and_consistent(intervals):
    """An aircraft at ~60 m/s in a slow turn, speeding up, plus white noise of variance var on
    each axis. (1) The estimate equals the reference written here (speed, middle speed x
    unwrapped track, down; scipy's chi-square median as the constant): a 1 % error anywhere
    fails it. (2) It is consistent with the true var: the median of 10,000 differences has a
    relative standard error of ~2.3 % per axis, so the mean of the three is within 5 % of var.
    (3) The model's velocity_var stands until the minimum number of differences."""
    window = 10_000
    settings = FilterSettings(velocity_noise_window=window)
    rng = np.random.default_rng(4)
    N, var = window + 2, 0.04
    h = np.full(N - 1, 0.1) if intervals == "equal" else rng.uniform(0.05, 0.25, N - 1)
    t = np.concatenate([[0.0], np.cumsum(h)]) + 3.0
    speed, track = 60.0 + 0.01 * t, np.radians(10.0) + np.radians(1.0) * t
    v = np.column_stack([speed * np.cos(track), speed * np.sin(track), 2.0 + 0.0 * t])
    v += rng.normal(0.0, np.sqrt(var), v.shape)
    model = load_model()
    ns = noise.initial_noise(model, settings)
    for k, tk in enumerate(t):
        ns = noise.observe_velocity(ns, float(tk), v[k], settings, adaptive=True)
        if k == noise.VELOCITY_NOISE_MIN_SAMPLES:  # one difference short of the minimum
            np.testing.assert_array_equal(ns.var_v, model.velocity_var)
    assert ns.n_dd == window
    s_ = np.hypot(v[:, 0], v[:, 1])
    polar = np.column_stack([s_, np.unwrap(np.arctan2(v[:, 1], v[:, 0])), v[:, 2]])  # (N, 3)
    dd = np.diff(polar, axis=0)[1:] / h[1:, None] - np.diff(polar, axis=0)[:-1] / h[:-1, None]
    dd[:, 1] *= s_[1:-1]
    gain = 1.0 / h[:-1] ** 2 + (1.0 / h[:-1] + 1.0 / h[1:]) ** 2 + 1.0 / h[1:] ** 2
    reference = np.median(dd * dd / gain[:, None], axis=0) / stats.chi2(1).median()
    np.testing.assert_allclose(ns.var_v, reference, rtol=1e-9)
    assert abs(ns.var_v.mean() / var - 1.0) < 0.05, ns.var_v


def test_velocity_noise_of_a_slow_vehicle_uses_north_and_east():
    """Below CRUISE_SPEED the track means nothing: the differences are north / east / down."""
    hist = np.array([[0.0, 1.0, 0.5, 0.0], [1.0, 1.2, 0.4, 0.1], [3.0, 0.9, 0.9, 0.0]])
    h1, h2 = 1.0, 2.0
    dd = (hist[2, 1:] - hist[1, 1:]) / h2 - (hist[1, 1:] - hist[0, 1:]) / h1
    gain = 1.0 / h1**2 + (1.0 / h1 + 1.0 / h2) ** 2 + 1.0 / h2**2
    np.testing.assert_allclose(noise.normalised_second_differences(hist), dd * dd / gain, rtol=1e-12)


def test_velocity_noise_ignores_the_manoeuvres_of_sparse_samples():
    """Velocities 10 s apart of an airliner (230 m/s) that turns 90 deg at 3 deg/s every 300 s,
    plus white noise of 1 m^2/s^2. In north / east every difference inside a turn is ~6 m/s^2;
    in speed and track only the two around each roll-in or roll-out (~12 m/s^2, read as noise:
    ~2,400 m^2/s^2), 7 % of them. The median stays within 20 % of the noise; the mean of the
    track's differences (what the estimator this replaced took) is more than 50x it."""
    model = load_model()
    settings = FilterSettings(velocity_noise_window=10_000)  # all 3,000 differences: 4 % spread
    rng = np.random.default_rng(8)
    t = np.arange(0.0, 30000.0, 10.0)
    rate = np.where(t % 300.0 < 30.0, np.radians(3.0), 0.0)  # 30 s of every 300 s
    psi = np.concatenate([[0.0], np.cumsum(rate[:-1] * 10.0)])
    v = np.column_stack([230.0 * np.cos(psi), 230.0 * np.sin(psi), np.zeros_like(t)])
    v += rng.normal(0.0, 1.0, v.shape) * np.array([1.0, 1.0, 0.0])
    ns = noise.initial_noise(model, settings)
    for tk, vk in zip(t, v, strict=True):
        ns = noise.observe_velocity(ns, float(tk), vk, settings, adaptive=True)
    assert np.all(np.abs(ns.var_v[:2] - 1.0) < 0.2), ns.var_v
    across = ns.dd_hist[-ns.n_dd:, 1]  # the track's differences: the roll-ins and roll-outs are in them
    assert across.mean() > 50.0


def test_velocity_noise_skips_repeated_and_old_samples():
    model = load_model()
    settings = model.filter_defaults
    ns = noise.initial_noise(model, settings)
    ns = noise.observe_velocity(ns, 1.0, np.array([1.0, 2.0, 3.0]), settings, True)
    assert noise.observe_velocity(ns, 1.1, np.array([1.0, 2.0, 3.0]), settings, True) is ns  # stale copy
    assert noise.observe_velocity(ns, 0.9, np.array([1.5, 2.0, 3.0]), settings, True) is ns  # older


# ------------------------------------------------------------------ (b) VB R recovers the true R
R_TRUE = np.array([9.0, 4.0, 25.0, 2.25])  # north, east, up, baro [m^2]


def rest_model(R0, forgetting=0.998):
    return parse_model({
        "datum": DATUM, "projection": "tangent_plane", "track_measurement": False,
        "modes": [{"name": "HH_CH", "lateral": "heading_hold", "vertical": "constant_height"}],
        "noise": {"P0": {"position": [25.0, 25.0, 25.0], "psi": 0.01}, "velocity_var": [0.0, 0.0, 0.0],
                  "R0": R0[:3].tolist(), "R0_baro": float(R0[3]),
                  "process": {"horizontal": 1e-6, "level": 1e-6, "heading_hold": 1e-8}},
        "filter": {"forgetting_factor": forgetting},
    })


def rest_position():
    return pymap3d.ned2geodetic(300.0, -200.0, -1000.0, DATUM["lat_deg"], DATUM["lon_deg"], DATUM["h_m"])


def noisy_fix(rng, lat, lon, h, R, reported=None):
    """A fix and a baro altitude of a vehicle at (lat, lon, h), noise R (4,) in local N, E, U."""
    dn, de, du, db = rng.normal(0.0, np.sqrt(R))
    la, lo, hh = pymap3d.ned2geodetic(dn, de, -du, lat, lon, h)
    return Measurement.fix(la, lo, hh, reported).merge(Measurement.baro(h + db))


@pytest.mark.parametrize("scale", [0.01, 100.0])
def test_vb_recovers_a_100x_misspecified_R(scale):
    """At rest, perfect (zero) inputs, fixes with noise R_TRUE; R0 = scale * R_TRUE. With
    forgetting rho = 0.997 the estimate is an exponentially weighted mean of chi-square(1)
    terms: its relative spread is sqrt(2 (1 - rho) / (1 + rho)) = 5.5 %, so 20 % is a
    3.6-sigma bound per row (the state's own error is negligible: P << R after 1200 fixes)."""
    model = rest_model(scale * R_TRUE, forgetting=0.997)
    est = make_estimator(model, "asr_ukf")
    rng = np.random.default_rng(8)
    lat, lon, h = rest_position()
    est.initialize_from_fix(0.0, Measurement.fix(lat, lon, h), np.zeros(6))
    for k in range(1, 1201):
        est.step(float(k), np.zeros(6), noisy_fix(rng, lat, lon, h, R_TRUE))
    ns = est.state.noise
    R_est = ns.beta / ns.alpha * model.R0
    np.testing.assert_allclose(R_est, R_TRUE, rtol=0.2, err_msg=f"R0 = {scale} x true: R estimate {R_est}")


GC_DATUM = {"lat_deg": 29.3, "lon_deg": 90.9, "h_m": 3567.5}


def scalar_model():
    """Great-circle map, vehicle at rest, baro only: h = h0 - d exactly, so the d marginal is a
    scalar linear random walk observed with noise (n, e, psi are untouched by it)."""
    return parse_model({
        "datum": GC_DATUM, "projection": "great_circle", "track_measurement": False,
        "modes": [{"name": "HH_CH", "lateral": "heading_hold", "vertical": "constant_height"}],
        "noise": {"P0": {"position": [25.0, 25.0, 36.0], "psi": 0.01}, "velocity_var": [0.0, 0.0, 0.0],
                  "R0": [9.0, 9.0, 25.0], "R0_baro": 4.0, "process": {"level": 0.5}},
        "filter": {"forgetting_factor": 0.95, "prior_strength": 3.0},
    })


class ReferenceVBKF:
    """Scalar variational-Bayes adaptive Kalman filter (Sarkka & Nummenmaa 2009, alg. 1), on
    the scale s of a reference variance r_ref (R = s r_ref, s ~ IG(a, b)), z = h0 - d.

    Conventions of the core (noise.py): IG started at a0, a0 max(1, P0 / r_ref); forgetting
    a <- rho a, b <- rho b at each update; the fixed-point iteration starts from the previous
    step's b / a and stops when R changes by at most VB_TOLERANCE relatively (or after
    VB_ITERATIONS); the state is then updated with the final R.
    """

    def __init__(self, m, P, r_ref, a0, rho, h0):
        self.m, self.P, self.r_ref, self.rho, self.h0 = m, P, r_ref, rho, h0
        self.a, self.b = a0, a0 * max(1.0, P / r_ref)

    def predict(self, q):
        self.P = self.P + q

    def update(self, y):
        a = self.rho * self.a + 0.5
        b_prior = self.rho * self.b
        Pm, mm = self.P, self.m
        R = self.b / self.a * self.r_ref
        b = self.b
        for _ in range(VB_ITERATIONS):
            S = Pm + R
            K = -Pm / S  # H = -1
            m_post = mm + K * (y - (self.h0 - mm))
            P_post = Pm - K * K * S
            b = b_prior + 0.5 * ((y - (self.h0 - m_post)) ** 2 + P_post) / self.r_ref
            R_new = b / a * self.r_ref
            done = abs(R_new - R) <= VB_TOLERANCE * R
            R = R_new
            if done:
                break
        S = Pm + R
        K = -Pm / S
        self.m = mm + K * (y - (self.h0 - mm))
        self.P = Pm - K * K * S
        self.a, self.b = a, b


def test_vb_step_by_step_equals_reference_vb_kalman_filter():
    model = scalar_model()
    est = make_estimator(model, "asr_ukf")
    h0 = GC_DATUM["h_m"]
    d0 = -1500.0
    x0 = np.array([0.0, 0.0, d0, 1.0])
    est.initialize(0.0, x0)
    ref = ReferenceVBKF(d0, model.P0[2], model.R0[BARO], model.filter_defaults.prior_strength,
                        model.filter_defaults.forgetting_factor, h0)
    rng = np.random.default_rng(3)
    d_true = d0 + rng.normal(0, 6.0)
    t = 0.0
    worst = 0.0
    for k in range(300):
        dt = float(rng.uniform(0.2, 1.0))
        t += dt
        d_true += rng.normal(0.0, np.sqrt(model.process.level * dt))
        sigma = 4.0 if k < 150 else 0.7  # the noise changes: R must follow it
        y = h0 - d_true + rng.normal(0.0, sigma)
        e = est.step(t, np.zeros(6), Measurement.baro(y))
        ref.predict(model.process.level * dt)
        ref.update(y)
        ns = est.state.noise
        got = np.array([e.x[2], e.P[2, 2], ns.beta[BARO] / ns.alpha[BARO]])
        want = np.array([ref.m, ref.P, ref.b / ref.a])
        worst = max(worst, float(np.max(np.abs(got - want) / np.abs(want))))
    assert worst <= 1e-9, f"largest relative difference from the reference VB-KF: {worst:.3e}"
    # non-vacuous: R moved far from its prior in both directions
    assert ref.b / ref.a * model.R0[BARO] < 1.0


# ------------------------------------------------------------------ (c) a reported variance is a floor
def test_reported_variance_is_a_floor_of_the_adapted_R():
    """Fixes that report 4 / 4 / 9 m^2 but are ten times better: the VB scale runs far below
    one, yet the adaptive filter must not trust them beyond the report. Since the posterior
    covariance is monotone in R (Riccati), the adaptive filter's P never goes below that of
    the non-adaptive filter that uses the reported variances."""
    reported = np.array([4.0, 4.0, 9.0])
    model = rest_model(np.array([9.0, 9.0, 25.0, 4.0]), forgetting=0.98)
    adaptive = make_estimator(model, "asr_ukf")
    fixed = make_estimator(model, "sr_ukf")
    rng = np.random.default_rng(1)
    lat, lon, h = rest_position()
    for est in (adaptive, fixed):
        est.initialize_from_fix(0.0, Measurement.fix(lat, lon, h), np.zeros(6))
    R_actual = np.r_[reported / 100.0, 1e-4]
    for k in range(1, 301):
        y = noisy_fix(rng, lat, lon, h, R_actual, reported)
        y = Measurement.fix(y.lat_deg, y.lon_deg, y.h_m, reported)  # fix only
        ea = adaptive.step(float(k), np.zeros(6), y)
        ef = fixed.step(float(k), np.zeros(6), y)
        assert np.all(np.diag(ea.P)[:3] >= np.diag(ef.P)[:3] * (1 - 1e-9)), f"step {k}: P below the floor's"
        ns = adaptive.state.noise
        R = noise.measurement_variances(ns, model, y.rows, reported, np.r_[reported, np.nan, np.nan, np.nan],
                                        {}, True)
        assert np.all(R >= reported)
    ns = adaptive.state.noise
    assert np.all(ns.beta[:3] / ns.alpha[:3] < 0.2)  # the data alone would have trusted them more


def test_a_lower_reported_scale_min_lets_vb_go_below_the_report_down_to_that_fraction():
    """The same fixes, ten times better than they report, with ``reported_scale_min`` 0.05 (a
    report that is a bound, as ADS-B's NACp): R goes below the report, never below 5 % of it."""
    reported = np.array([4.0, 4.0, 9.0])
    model = dataclasses.replace(rest_model(np.array([9.0, 9.0, 25.0, 4.0]), forgetting=0.98),
                                reported_scale_min=0.05)
    est = make_estimator(model, "asr_ukf")
    rng = np.random.default_rng(1)
    lat, lon, h = rest_position()
    est.initialize_from_fix(0.0, Measurement.fix(lat, lon, h), np.zeros(6))
    R_actual = np.r_[reported / 100.0, 1e-4]
    for k in range(1, 301):
        y = noisy_fix(rng, lat, lon, h, R_actual, reported)
        y = Measurement.fix(y.lat_deg, y.lon_deg, y.h_m, reported)
        est.step(float(k), np.zeros(6), y)
        R = noise.measurement_variances(est.state.noise, model, y.rows, reported,
                                        np.r_[reported, np.nan, np.nan, np.nan], {}, True)
        assert np.all(R >= 0.05 * reported * (1 - 1e-12))
    assert np.all(R < 0.2 * reported)  # the data took it below the report, towards the floor


def test_timing_noise_adds_its_density_times_the_squared_speed_on_n_and_e():
    base = load_model()
    timed = dataclasses.replace(base, process=dataclasses.replace(base.process, timing=0.05))
    ns = noise.initial_noise(base, base.filter_defaults)
    kinds = np.array([ModeKind.HEADING_HOLD_DESCENT, ModeKind.TURNING_CONSTANT_HEIGHT])
    dt, speed = 0.1, 120.0
    q0 = noise.process_noise(ns, base, kinds, dt, speed)
    q1 = noise.process_noise(ns, timed, kinds, dt, speed)
    np.testing.assert_allclose(q1[:, :2] - q0[:, :2], 0.05 * speed**2 * dt, rtol=1e-12)
    np.testing.assert_array_equal(q1[:, 2:], q0[:, 2:])


@pytest.mark.parametrize("period_s", [0.2, 1.0, 10.0])
def test_timing_rate_over_one_fix_period_is_the_change_of_a_gauss_markov_age(period_s):
    """Oracle: a fix age simulated as a stationary Gauss-Markov (Ornstein-Uhlenbeck) process of
    diffusion q and correlation time t_c (variance q t_c / 2), sampled at two fixes period_s
    apart, exactly discretised. The variance of its change is what the random walk of rate
    ``timing_rate`` must add over that period. N = 400,000 pairs: the sample variance's standard
    error is 0.22 %, so a 1 % error in the rate is a 4.5-sigma miss."""
    q, t_c, n = 0.07, 1.0, 400_000
    rng = np.random.default_rng(11)
    var = q * t_c / 2.0
    a = np.exp(-period_s / t_c)
    tau0 = rng.normal(0.0, np.sqrt(var), n)
    tau1 = a * tau0 + rng.normal(0.0, np.sqrt(var * (1.0 - a * a)), n)
    d = tau1 - tau0
    sample_var, se = d.var(), d.var() * np.sqrt(2.0 / n)
    z = (noise.timing_rate(q, t_c, period_s) * period_s - sample_var) / se
    assert abs(z) < 3.5, f"rate x period vs the simulated change's variance {sample_var:.5f}: z = {z:.1f}"


def test_timing_rate_limits_random_walk_for_close_fixes_and_bounded_change_for_far_ones():
    """Closed forms of the two limits: fixes much closer than t_c see the random walk q; fixes
    much further apart see independent ages, a change of variance q t_c whatever their spacing;
    no correlation time (0) is the random walk at every spacing."""
    q, t_c = 0.07, 1.0
    assert noise.timing_rate(q, t_c, 1e-4) == pytest.approx(q, rel=1e-4)
    assert noise.timing_rate(q, t_c, 1e3) * 1e3 == pytest.approx(q * t_c, rel=1e-9)
    assert noise.timing_rate(q, 0.0, 10.0) == q
    assert noise.timing_rate(q, t_c, np.nan) == q  # no period seen yet: the random walk


def test_fix_period_is_learnt_from_the_fixes_and_sets_the_timing_noise():
    """Regular fixes 10 s apart: the period estimate converges to 10 s (an EWMA from the first
    interval on, so exactly 10 here), a repeated stamp changes nothing, and the position noise
    of a step is then the Gauss-Markov rate for that period times V^2."""
    base = load_model()
    timed = dataclasses.replace(base, process=dataclasses.replace(base.process, timing=0.07,
                                                                  timing_correlation=1.0))
    ns = noise.initial_noise(timed, timed.filter_defaults)
    assert np.isnan(ns.t_f)
    for t in (100.0, 110.0, 120.0, 120.0, 130.0):
        ns = noise.observe_fix(ns, t)
    assert ns.t_f == pytest.approx(10.0, rel=1e-12) and ns.t_fix == 130.0
    ns2 = noise.observe_fix(ns, 131.0)
    assert ns2.t_f == pytest.approx(0.9 * 10.0 + 0.1 * 1.0, rel=1e-12)
    kinds = np.array([ModeKind.HEADING_HOLD_DESCENT])
    dt, speed = 1.0, 230.0
    q_untimed = noise.process_noise(ns, base, kinds, dt, speed)
    q_timed = noise.process_noise(ns, timed, kinds, dt, speed)
    ou_change = 0.07 * 1.0 * (1.0 - np.exp(-10.0))  # variance of the age's change over 10 s [s^2]
    np.testing.assert_allclose(q_timed[:, :2] - q_untimed[:, :2], ou_change / 10.0 * speed**2 * dt,
                               rtol=1e-12)


def test_an_estimator_learns_the_fix_period_from_its_fixes_only():
    """The step wires fixes (not baro rows, not bare predictions) into the fix period: fixes
    every 10 s with baro rows and predictions at 1 s between them give t_f = 10 s."""
    model = rest_model(R_TRUE)
    est = make_estimator(model, "sr_ukf")
    lat, lon, h = rest_position()
    est.initialize_from_fix(0.0, Measurement.fix(lat, lon, h), np.zeros(6))
    for k in range(1, 61):
        y = Measurement.fix(lat, lon, h) if k % 10 == 0 else Measurement.baro(h) if k % 10 == 5 else None
        est.step(float(k), np.zeros(6), y)
    assert est.state.noise.t_f == pytest.approx(10.0, rel=1e-12)
    assert est.state.noise.t_fix == 60.0


def test_column_medians_are_numpys_to_the_bit():
    """The window's median (run every step) against np.median: odd and even lengths, a NaN."""
    rng = np.random.default_rng(3)
    for k in range(1, 41):
        a = rng.chisquare(1.0, (k, 3)) * rng.uniform(0.1, 100.0)
        if k % 7 == 0:
            a[rng.integers(k), 1] = np.nan
        np.testing.assert_array_equal(noise._column_medians(a), np.median(a, axis=0))
