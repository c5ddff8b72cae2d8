"""Tests of shepf_ros.core.estimators: every method on a short synthetic flight, determinism,
bad input (clear ValueError, state untouched) and the azimuth wrap at 0 / 360 deg.
"""
import numpy as np
import pytest
from shepf_ros.core.measurement import MeasurementModel
from shepf_ros.core.process import wrap_pi

from shepf_ros.core.estimators import METHODS, make_estimator
from shepf_ros.core.geodesy import Datum
from shepf_ros.core.model_file import load_model, parse_model
from shepf_ros.core.types import Measurement

DT = 0.1
PARTICLES = 40


@pytest.fixture(scope="module")
def model():
    return load_model()


def base_turn_flight(model, seed, steps=40):
    """Outbound leg from the IAF: track 107 deg, 120 m/s, descending 5 m/s; fixes and baro.

    Returns (t0, first fix, u0) and a list of (t, u (6,), Measurement or None).
    Inputs are given in the datum's axes (the convergence is < 0.01 deg within 5 km).
    """
    rng = np.random.default_rng(seed)
    meas = MeasurementModel(model.datum, model.projection)
    psi = np.radians(107.0)
    u = np.array([120 * np.cos(psi), 120 * np.sin(psi), 5.0, 0.0, 0.0, 0.0])
    x = np.array([0.0, 0.0, -3632.5, psi])

    def fix(x):
        lat, lon, h = meas.geodetic(x)
        noise = rng.standard_normal(3)
        return Measurement.fix(float(lat) + 1e-5 * noise[0], float(lon) + 1e-5 * noise[1],
                               float(h) + noise[2])

    first = fix(x)
    out = []
    for k in range(1, steps + 1):
        x = x + np.array([u[0] * DT, u[1] * DT, u[2] * DT, 0.0])
        uk = u + np.array([0.3, -0.3, 0.1, 0.0, 0.0, 0.0]) * rng.standard_normal(6)
        if k % 3 == 0:
            y = fix(x)
        elif k % 3 == 1:
            y = Measurement.height(float(meas.geodetic(x)[2]) + 2 * rng.standard_normal())
        else:
            y = None
        out.append((k * DT, uk, y))
    return (0.0, first, u), out


def run(model, method, seed, flight, bad=None):
    """Run an estimator through the flight; ``bad(est)`` is called before step 10 if given."""
    (t0, y0, u0), steps = flight
    est = make_estimator(model, method, particles=PARTICLES, seed=seed)
    est.initialize_from_fix(t0, y0, u0)
    out = []
    for k, (t, u, y) in enumerate(steps):
        if bad is not None and k == 10:
            t_before, x_before = est.t, est.last.x.copy()
            with pytest.raises(ValueError) as info:
                bad(est, t, u, y)
            assert "\n" not in str(info.value) and str(info.value)
            assert est.t == t_before
            np.testing.assert_array_equal(est.last.x, x_before)
        e = est.step(t, u, y)
        out.append(np.concatenate([e.x, e.P.ravel(), e.mode_probabilities]))
    return np.array(out)


@pytest.fixture(scope="module")
def flight(model):
    return base_turn_flight(model, seed=1)


@pytest.mark.parametrize("method", METHODS)
def test_every_method_runs_and_gives_finite_output(model, flight, method):
    (t0, y0, u0), steps = flight
    est = make_estimator(model, method, particles=PARTICLES, seed=0)
    assert not est.initialized
    est.initialize_from_fix(t0, y0, u0)
    assert est.initialized and est.mode_names == model.mode_names
    for t, u, y in steps:
        e = est.step(t, u, y)
        assert e.t == t == est.t
        assert np.isfinite(e.x).all() and np.isfinite(e.P).all()
        assert 0.0 <= e.x[3] < 2 * np.pi
        np.testing.assert_allclose(e.P, e.P.T, atol=1e-9 * np.abs(e.P).max())
        assert np.linalg.eigvalsh(e.P).min() > 0
        assert e.mode_probabilities.sum() == pytest.approx(1.0, abs=1e-12)
        assert (e.mode_probabilities >= 0).all()
        assert e.map_mode == int(np.argmax(e.mode_probabilities))
        assert (e.innovation_nis is None) == (y is None)
    # the track is followed: 40 steps of 12 m along 107 deg, 0.5 m down each
    assert abs(np.degrees(e.x[3]) - 107.0) < 3.0
    track = 40 * 12 * np.array([np.cos(np.radians(107)), np.sin(np.radians(107))])
    assert np.hypot(*(e.x[:2] - track)) < 10
    assert e.map_mode_name == "HH_DT"


@pytest.mark.parametrize("method", METHODS)
def test_same_seed_is_bit_identical(model, flight, method):
    a = run(model, method, 7, flight)
    b = run(model, method, 7, flight)
    np.testing.assert_array_equal(a, b)


def test_different_seed_changes_the_particle_filter(model, flight):
    a = run(model, "asr_upf", 7, flight)
    b = run(model, "asr_upf", 8, flight)
    assert np.abs(a[:, :4] - b[:, :4]).max() > 1e-6


def bad_cases():
    nan_u = np.array([100.0, 0, 0, 0, 0, np.nan])
    inf_u = np.array([100.0, 0, 0, np.inf, 0, 0])
    return {
        "nan_in_u": lambda est, t, u, y: est.step(t, nan_u, y),
        "inf_in_u": lambda est, t, u, y: est.step(t, inf_u, y),
        "u_wrong_shape": lambda est, t, u, y: est.step(t, u[:5], y),
        "u_not_numeric": lambda est, t, u, y: est.step(t, ["a"] * 6, y),
        "nan_in_y": lambda est, t, u, y: est.step(t, u, Measurement.fix(np.nan, 90.9, 7000.0)),
        "inf_height": lambda est, t, u, y: est.step(t, u, Measurement.height(np.inf)),
        "lat_999": lambda est, t, u, y: est.step(t, u, Measurement.fix(999.0, 90.9, 7000.0)),
        "lon_out_of_range": lambda est, t, u, y: est.step(t, u, Measurement.fix(29.3, 400.0, 7000.0)),
        "y_values_wrong_shape": lambda est, t, u, y: est.step(
            t, u, Measurement(np.zeros(2), np.ones(2, bool))),
        "y_not_a_measurement": lambda est, t, u, y: est.step(t, u, (29.3, 90.9, 7000.0)),
        "y_no_rows": lambda est, t, u, y: est.step(t, u, Measurement(np.zeros(3), np.zeros(3, bool))),
        "lat_without_lon": lambda est, t, u, y: est.step(
            t, u, Measurement(np.array([29.3, 0.0, 0.0]), np.array([True, False, False]))),
        "negative_R": lambda est, t, u, y: est.step(
            t, u, Measurement.fix(29.3, 90.9, 7000.0, R=[1.0, -1.0, 1.0])),
        "negative_dt": lambda est, t, u, y: est.step(t - 1.0, u, y),
        "nan_time": lambda est, t, u, y: est.step(np.nan, u, y),
        "negative_gate": lambda est, t, u, y: est.step(t, u, y, gate=-1.0),
    }


BAD = bad_cases()


@pytest.mark.parametrize("case", sorted(BAD))
@pytest.mark.parametrize("method", ["asr_upf", "sr_ukf"])
def test_bad_input_raises_and_leaves_the_state_untouched(model, flight, method, case):
    reference = run(model, method, 3, flight)
    with_bad_call = run(model, method, 3, flight, bad=BAD[case])
    np.testing.assert_array_equal(with_bad_call, reference)


def test_not_initialised_raises(model):
    est = make_estimator(model, "sr_ukf")
    with pytest.raises(ValueError, match="not initiali"):
        est.step(0.0, np.zeros(6))


def test_construction_and_initialisation_errors(model):
    with pytest.raises(ValueError, match="method"):
        make_estimator(model, "kalman")
    with pytest.raises(ValueError, match="particles"):
        make_estimator(model, "asr_upf", particles=1)
    with pytest.raises(ValueError, match="resampling"):
        make_estimator(model, "asr_upf", resampling="magic")
    est = make_estimator(model, "sr_ukf")
    with pytest.raises(ValueError, match="x0"):
        est.initialize(0.0, np.zeros(3))
    with pytest.raises(ValueError, match="P0"):
        est.initialize(0.0, np.zeros(4), P0=-np.eye(4))
    with pytest.raises(ValueError, match="full fix"):
        est.initialize_from_fix(0.0, Measurement.height(7000.0), np.zeros(6))
    assert not est.initialized


# ------------------------------------------------------------------ psi = 0 / 360 deg
WRAP_DATUM = Datum(47.0, 8.0, 500.0)


def wrap_model():
    return parse_model({
        "modes": [{"name": "HH_CH", "lateral": "heading_hold", "vertical": "constant_height"},
                  {"name": "TN_CH", "lateral": "turning", "vertical": "constant_height"}],
        "projection": "tangent_plane", "dt_nominal": DT,
        "imm_rates": {"HH_CH": {"TN_CH": 0.5}, "TN_CH": {"HH_CH": 0.5}},
        "noise": {"P0": [4.0, 4.0, 4.0, 1e-3], "Q0": [0.1, 0.1, 0.1, 1e-5], "R0": [4.0, 4.0, 9.0],
                  "r_min": [0.25, 0.25, 0.25]},
    })


def fly_oscillating_track(method, base_deg):
    """80 m/s with the track oscillating +-4 deg (period 20 s) about ``base_deg``, 2 m fixes at
    10 Hz, 30 s. Returns the estimated and true azimuths (300,) [rad]."""
    model = wrap_model()
    meas = MeasurementModel(WRAP_DATUM, "tangent_plane")
    rng = np.random.default_rng(2)
    V, A, T = 80.0, np.radians(4.0), 20.0
    base = np.radians(base_deg)
    x = np.array([0.0, 0.0, -1000.0, 0.0])

    def fix(x):
        lat, lon, h = meas.geodetic(x + np.append(2.0 * rng.standard_normal(3), 0.0))
        return Measurement.fix(float(lat), float(lon), float(h))

    def inputs(t):
        psi = base + A * np.sin(2 * np.pi * t / T)
        w = A * 2 * np.pi / T * np.cos(2 * np.pi * t / T)  # turn rate [rad/s]
        vn, ve = V * np.cos(psi), V * np.sin(psi)
        return np.array([vn, ve, 0.0, -ve * w, vn * w, 0.0]), psi

    est = make_estimator(model, method, particles=100, seed=0, datum=WRAP_DATUM)
    u0, _ = inputs(0.0)
    est.initialize_from_fix(0.0, fix(x), u0)
    psi_est, psi_true = [], []
    for k in range(1, 301):
        t = k * DT
        u_mid, _ = inputs(t - DT / 2)
        x[0] += u_mid[0] * DT
        x[1] += u_mid[1] * DT
        u, psi = inputs(t)
        e = est.step(t, u, fix(x))
        psi_est.append(e.x[3])
        psi_true.append(psi)
    psi_est = np.array(psi_est)
    assert ((psi_est >= 0) & (psi_est < 2 * np.pi)).all()
    if base_deg == 0.0:  # the estimates really crossed north
        assert (np.degrees(psi_est) > 356).any() and (np.degrees(psi_est) < 4).any()
    return psi_est, np.array(psi_true)


def azimuth_steps_and_errors(psi_est, psi_true):
    """Largest one-step change after the first second (before it the estimate converges from
    P0, psi sd 1.8 deg) and largest wrapped error after 5 s, both [deg]."""
    step = np.degrees(np.abs(wrap_pi(np.diff(psi_est))))[10:]
    err = np.degrees(np.abs(wrap_pi(psi_est - psi_true)))[50:]
    return step.max(), err.max()


@pytest.mark.parametrize("base_deg", [0.0, 180.0], ids=["north_wrap", "south_control"])
@pytest.mark.parametrize("method", ["imm_ukf", "sr_ukf", "asr_ukf"])
def test_azimuth_estimates_do_not_jump(method, base_deg):
    """About north (crossing 0 / 360 deg) or, as a wrap-free control with the same noise, about
    south. The truth turns by at most 0.13 deg per 0.1 s step; an estimate that jumps by more
    than 1 deg in a step, or is off by more than 5 deg, is broken (a wrong wrap gives ~180 deg).
    """
    step, err = azimuth_steps_and_errors(*fly_oscillating_track(method, base_deg))
    assert step < 1.0, f"azimuth estimate jumped by {step:.2f} deg in one step"
    assert err < 5.0, f"wrapped azimuth error up to {err:.2f} deg"


def test_particle_azimuth_across_north_behaves_like_the_control():
    """ASR-UPF: crossing north changes nothing. Its errors carry particle noise and an adapted R
    (the heading-hold model lags the oscillation), so its own absolute accuracy is the
    benchmark's business; here the wrap-crossing run must jump no more than 1 deg per step and
    be as good as the same flight about south (within 25 % + 0.25 deg of its worst error)."""
    step_n, err_n = azimuth_steps_and_errors(*fly_oscillating_track("asr_upf", 0.0))
    step_s, err_s = azimuth_steps_and_errors(*fly_oscillating_track("asr_upf", 180.0))
    assert max(step_n, step_s) < 1.0, f"azimuth jumped by {step_n:.2f} (north) / {step_s:.2f} (south) deg"
    assert err_n <= 1.25 * err_s + 0.25, f"worst error {err_n:.2f} deg across north vs {err_s:.2f} deg south"


@pytest.mark.parametrize("method", ["asr_upf", "sr_ukf"])
def test_gate_rejects_an_outlier_like_a_missing_fix(model, flight, method):
    """A fix 500 m off, gated at the chi-square(3) 99.9 % point (16.27), is not fused: the run
    equals the one without that fix; the genuine fixes pass the same gate."""
    (t0, y0, u0), steps = flight
    k_out = 11  # steps[11] is flight step 12: a full fix
    t, u, y = steps[k_out]
    assert y is not None and y.present.all()
    outlier = Measurement.fix(y.values[0] + 500.0 / 111e3, y.values[1], y.values[2])
    runs = {}
    for variant in ("outlier", "none"):
        est = make_estimator(model, method, particles=PARTICLES, seed=4)
        est.initialize_from_fix(t0, y0, u0)
        out = []
        for k, (tk, uk, yk) in enumerate(steps):
            if k == k_out:
                yk = outlier if variant == "outlier" else None
            e = est.step(tk, uk, yk, gate=16.27)
            if k == k_out and variant == "outlier":
                assert e.diagnostics["rejected"] and e.innovation_nis > 16.27
            elif yk is not None and yk.present.all():
                nis = e.innovation_nis
                assert not e.diagnostics["rejected"], f"genuine fix rejected at step {k} (NIS {nis})"
            out.append(np.concatenate([e.x, e.P.ravel(), e.mode_probabilities]))
        runs[variant] = np.array(out)
    np.testing.assert_array_equal(runs["outlier"], runs["none"])
