"""The smoother (core.smoother) against oracles written here or taken from FilterPy.

* single mode, linear model: the unscented RTS smoother over the SR-UKF's recorded steps is the
  linear RTS smoother (written below from the textbook recursion) to rounding;
* single mode, nonlinear model with an angle state: FilterPy's
  ``UnscentedKalmanFilter.rts_smoother`` over FilterPy's own forward pass;
* the estimators on a simulated flight: the smoothed covariance's trace is never larger than the
  filtered one's, and the fixed-lag smoother is the full one over its window.

The two-mode smoother against brute-force enumeration: test_core_smoother_modes.py.
"""
from __future__ import annotations

import numpy as np
import pytest
from core_helpers import (
    run_estimator,
    smoothed_arrays,
)
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from test_core_sr_ukf import (
    LAYOUT,
    Q_FULL,
    R_DIAG,
    fx_batch,
    fx_single,
    hx_batch,
    hx_single,
    residual_x,
    state_add,
    x_mean_fn,
)

from shepf_ros.core import smoother
from shepf_ros.core.estimators import make_estimator
from shepf_ros.core.linalg import chol_psd
from shepf_ros.core.sigma_points import SigmaWeights
from shepf_ros.core.sr_ukf import measurement_update, predict_measurement, time_update
from shepf_ros.core.state import StateLayout


# ------------------------------------------------------------------ single-mode driver
def single_mode_transition(x0, P0, xp, Pp, C, x, P, start=False):
    """The Transition of a one-mode filter's step (no mixing: the prior is the last filtered)."""
    n = x0.shape[-1]
    z = np.zeros((1, n))
    return smoother.Transition(np.array([0]), x0[None], P0[None], xp[None], Pp[None], C[None],
                               np.array([0]), np.array([0]), np.array([1.0]), z, z.copy(), x[None], P[None],
                               np.array([1.0]), start)


def sr_ukf_record(layout, w, x, P, steps, hx, R_diag):
    """Run a one-filter SR-UKF over ``steps`` ((fx, sqrtQ, z) per step) and record every step;
    returns the recorder (float64) and the filtered means and covariances."""
    rec = smoother.SmoothingRecorder(layout, ("ONLY",), dtype=np.float64)
    xb, S = x[None].copy(), chol_psd(P)[None]
    xs, Ps = [], []
    for k, (fx, sqrtQ, z) in enumerate(steps):
        x_prev, P_prev = xb[0].copy(), S[0] @ S[0].T
        xb, S, fb, C = time_update(xb, S, sqrtQ[None], fx, w, layout.residual, layout.mean, cross=True)
        assert fb == 0
        xp, Pp = xb[0].copy(), S[0] @ S[0].T
        pm = predict_measurement(xb, S, hx, w, layout.residual)
        xb, S, _, fb = measurement_update(xb, S, pm, z[None], R_diag[None], w, layout.normalize)
        assert fb == 0
        xs.append(xb[0].copy())
        Ps.append(S[0] @ S[0].T)
        rec.add(float(k), single_mode_transition(x_prev, P_prev, xp, Pp, C[0], xs[-1], Ps[-1], start=k == 0))
    return rec, np.array(xs), np.array(Ps)


def linear_rts(F, Q, xs, Ps):
    """The Rauch-Tung-Striebel smoother over filtered ``xs``, ``Ps`` (textbook form)."""
    xs_s, Ps_s = xs.copy(), Ps.copy()
    for k in range(len(xs) - 2, -1, -1):
        Fk, Qk = F[k + 1], Q[k + 1]  # F[k], Q[k]: the step into k
        x_pred = Fk @ xs[k]
        P_pred = Fk @ Ps[k] @ Fk.T + Qk
        G = Ps[k] @ Fk.T @ np.linalg.inv(P_pred)
        xs_s[k] = xs[k] + G @ (xs_s[k + 1] - x_pred)
        Ps_s[k] = Ps[k] + G @ (Ps_s[k + 1] - P_pred) @ G.T
    return xs_s, Ps_s


# ------------------------------------------------------------------ tests
def test_unscented_rts_equals_linear_rts_on_a_linear_model():
    """A 4-state constant-velocity model with irregular dt and coupled noise: every smoothed
    mean and covariance equal the linear RTS smoother's (relative 1e-9)."""
    layout = StateLayout(("pn", "pe", "vn", "ve"), ())
    w = SigmaWeights(4, 0.5, 2.0, 0.0)  # W0c < 0: the downdate branch of the factor update too
    rng = np.random.default_rng(3)
    q = np.array([[0.3, 0.1], [0.1, 0.5]])
    H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.3, 0.0, 0.0, 1.0]])
    R_diag = np.array([4.0, 2.0, 0.5])
    x, P = np.array([5.0, -3.0, 1.0, 2.0]), np.diag([20.0, 20.0, 4.0, 4.0])
    truth = x + rng.normal(size=4) * np.sqrt(np.diag(P))
    Fs, Qs, steps = [], [], []
    for _ in range(60):
        dt = float(rng.uniform(0.2, 1.5))
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        Q = np.kron(np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]), q)
        truth = F @ truth + rng.multivariate_normal(np.zeros(4), Q)
        z = H @ truth + rng.normal(size=3) * np.sqrt(R_diag)
        Fs.append(F)
        Qs.append(Q)
        steps.append((lambda X, F=F: X @ F.T, chol_psd(Q), z))
    rec, xs, Ps = sr_ukf_record(layout, w, x, P, steps, lambda X: X @ H.T, R_diag)
    xo, Po = linear_rts(Fs, Qs, xs, Ps)
    t, xm, Pm, alpha = smoothed_arrays(rec)
    np.testing.assert_array_equal(t, np.arange(len(steps), dtype=float))
    assert np.abs(xm - xo).max() / np.abs(xo).max() <= 1e-9
    assert np.abs(Pm - Po).max() / np.abs(Po).max() <= 1e-9
    np.testing.assert_array_equal(alpha, 1.0)
    # the smoother did something: the first half's covariances shrank a lot
    assert np.mean(np.trace(Pm[:30], axis1=1, axis2=2) / np.trace(Ps[:30], axis1=1, axis2=2)) < 0.8


def test_unscented_rts_equals_filterpy_rts_smoother_on_a_nonlinear_model():
    """The nonlinear model of test_core_sr_ukf (range to a beacon, an angle that wraps): the
    recorded SR-UKF smoothed equals FilterPy's UKF + rts_smoother (relative 1e-9)."""
    n = LAYOUT.dim
    alpha, beta, kappa = 1.0, 2.0, 0.0
    w = SigmaWeights(n, alpha, beta, kappa)
    rng = np.random.default_rng(7)
    x0 = np.array([0.0, 0.0, 6.1, 0.25, 30.0])
    P0 = np.diag([25.0, 25.0, 0.05, 0.01, 4.0])
    dt = 0.3
    f = UnscentedKalmanFilter(dim_x=n, dim_z=3, dt=dt, hx=hx_single, fx=fx_single,
                              points=MerweScaledSigmaPoints(n, alpha=alpha, beta=beta, kappa=kappa),
                              residual_x=residual_x, x_mean_fn=x_mean_fn, state_add=state_add)
    f.x, f.P, f.Q, f.R = x0.copy(), P0.copy(), Q_FULL.copy(), np.diag(R_DIAG)
    truth = x0 + rng.normal(size=n) * [3, 3, 0.1, 0.02, 1]
    steps, fxs, fPs = [], [], []
    for _ in range(50):
        truth = fx_batch(truth[None], dt)[0]
        z = hx_batch(truth[None])[0] + rng.normal(size=3) * np.sqrt(R_DIAG)
        steps.append((lambda X: fx_batch(X, dt), np.linalg.cholesky(Q_FULL), z))
        f.predict()
        f.update(z)
        fxs.append(f.x.copy())
        fPs.append(f.P.copy())
    xo, Po, _ = f.rts_smoother(np.array(fxs), np.array(fPs))
    rec, xs, Ps = sr_ukf_record(LAYOUT, w, x0, P0, steps, hx_batch, R_DIAG)
    np.testing.assert_allclose(Ps, np.array(fPs), rtol=1e-9, atol=1e-9)  # the same forward pass
    _, xm, Pm, _ = smoothed_arrays(rec)
    d = np.array([residual_x(a, b) for a, b in zip(xm, xo, strict=True)])
    assert np.abs(d).max() / np.abs(xo).max() <= 1e-9
    assert np.abs(Pm - Po).max() / np.abs(Po).max() <= 1e-9
    assert np.all((0 <= xm[:, 2]) & (xm[:, 2] < 2 * np.pi))
    # the angle wrapped during the record, and smoothing moved the estimates
    assert np.any(np.abs(np.diff(np.array(fxs)[:, 2])) > np.pi)
    moved = np.array([residual_x(a, b) for a, b in zip(xm, xs, strict=True)])
    assert np.abs(moved[:, :2]).max() > 1.0


# ------------------------------------------------------------------ the estimators, seeded
@pytest.mark.parametrize("method, particles, seed", [("sr_ukf", 0, 0), ("imm_ukf", 0, 1), ("asr_upf", 50, 2),
                                                      ("asr_upf", 50, 3)])
def test_smoothed_covariance_trace_never_larger_than_filtered(short_flight, method, particles, seed):
    from shepf_ros.core.model_file import load_model

    model = load_model("base_turn")
    est = make_estimator(model, method, particles, seed=seed, record_transitions=True)
    flight = short_flight
    ests = run_estimator(est, flight, t_end=flight.t[0] + 80.0)
    rec = smoother.SmoothingRecorder(model.layout, model.mode_names)
    for e in ests:
        rec.add_estimate(e)
    sm = rec.smooth()
    assert len(sm) == len(ests) > 400
    tr_f = np.array([np.trace(e.P) for e in ests])
    tr_s = np.array([np.trace(s.P) for s in sm])
    assert np.all(tr_s <= tr_f * (1 + 1e-5)), (np.max(tr_s / tr_f), int(np.argmax(tr_s / tr_f)))
    assert np.median(tr_s / tr_f) < 0.9  # and it does shrink
    pos_f = np.array([np.trace(e.P[:3, :3]) for e in ests])
    pos_s = np.array([np.trace(s.P[:3, :3]) for s in sm])
    assert np.all(pos_s <= pos_f * (1 + 1e-5))


def test_fixed_lag_smoother_is_the_full_smoother_over_its_window(short_flight):
    """Every step comes out once, in time order, as soon as the newest step is lag_s later; its
    estimate is the whole-record smoother's over the steps up to that newest one (the backward
    pass does not need what came before the step), and a filter restart closes the window."""
    from shepf_ros.core.model_file import load_model

    model = load_model("base_turn")
    est = make_estimator(model, "asr_upf", 30, seed=4, record_transitions=True)
    ests = run_estimator(est, short_flight, t_end=short_flight.t[0] + 40.0)
    trs = [e.transition for e in ests]
    # a restart two thirds in: the rest is a second filter run
    cut = 2 * len(trs) // 3
    trs[cut] = trs[cut]._replace(start=True)
    lag = 2.0
    fl = smoother.FixedLagSmoother(model.layout, model.mode_names, lag)
    out, popped_at = [], []
    for i, (e, tr) in enumerate(zip(ests, trs, strict=True)):
        fl.add(e.t, tr)
        got = fl.pop_due()
        out += got
        popped_at += [i] * len(got)
        assert fl.window <= int(lag / 0.1) + 25
    t_out = np.array([s.t for s in out])
    t_all = np.array([e.t for e in ests])
    assert np.all(np.diff(t_out) > 0)
    # the first run was closed by the restart: all of it out; the second run: all but its last lag_s
    first, second = t_all[:cut], t_all[cut:]
    expected = np.concatenate([first, second[second <= second[-1] - lag]])
    np.testing.assert_array_equal(t_out, expected)
    for k in (0, 37, cut - 1, cut + 5, len(out) - 1):  # a few against the whole-record smoother
        in_first = out[k].t < t_all[cut]
        start, end = (0, min(popped_at[k], cut - 1)) if in_first else (cut, popped_at[k])
        rec = smoother.SmoothingRecorder(model.layout, model.mode_names, dtype=np.float64)
        for e, tr in zip(ests[start:end + 1], trs[start:end + 1], strict=True):
            rec.add(e.t, tr)
        ref = {s.t: s for s in rec.smooth()}[out[k].t]
        np.testing.assert_allclose(out[k].x, ref.x, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(out[k].P, ref.P, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(out[k].mode_probabilities, ref.mode_probabilities, atol=1e-12)
    # the lagged estimates are better than the filtered (their mean position variance is lower)
    filt = {e.t: e for e in ests}
    assert np.mean([np.trace(s.P[:3, :3]) / np.trace(filt[s.t].P[:3, :3]) for s in out]) < 0.9
