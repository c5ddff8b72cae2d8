"""The smoother (core.smoother) against oracles written here or taken from FilterPy.

* single mode, linear model: the unscented RTS smoother over the SR-UKF's recorded steps is the
  linear RTS smoother (written below from the textbook recursion) to rounding;
* single mode, nonlinear model with an angle state: FilterPy's
  ``UnscentedKalmanFilter.rts_smoother`` over FilterPy's own forward pass;
* two modes, linear (the exactly linear LEVEL / DESC hybrid of core_helpers, run by the real
  ``imm.step`` with ``record=True``): the mode smoother against brute-force enumeration of the
  2^6 mode sequences of a 6-step record, each smoothed exactly by a linear RTS smoother;
* the estimators on a simulated flight: the smoothed covariance's trace is never larger than the
  filtered one's.
"""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from core_helpers import (
    H_LIN,
    P0_LIN,
    Q_LIN,
    R_LIN,
    X0_LIN,
    LinearObserver,
    linear_context,
    linear_model,
    metric_fix,
    mode_noise,
    run_estimator,
    step_config,
)
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from scipy.linalg import expm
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

from shepf_ros.core import imm, noise, rbpf, smoother, smoother_forward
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


def smoothed_arrays(rec):
    out = rec.smooth()
    return (np.array([s.t for s in out]), np.array([s.x for s in out]), np.array([s.P for s in out]),
            np.array([s.mode_probabilities for s in out]))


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


# ------------------------------------------------------------------ two modes, brute force
DT_BF = 1.0
RATES = {"LEVEL": {"DESC": 0.4}, "DESC": {"LEVEL": 0.3}}  # 1/s
G_BF = np.array([[-0.4, 0.4], [0.3, -0.3]])
V_D = 6.0
MODES_BF = ("LEVEL", "DESC")


def _mode_F_b(mode):
    """x_k = x_{k-1} + b (the linear hybrid's step: the descent mode adds the vertical input)."""
    b = np.zeros(4)
    if mode == "DESC":
        b[2] = V_D * DT_BF
    return np.eye(4), b


def brute_force(zs, alpha0, noise_of=mode_noise):
    """Exact smoothed mode probabilities (T, 2), means (T, 4) and covariances of the linear
    hybrid over the record ``zs``: every mode sequence filtered and RTS-smoothed by a Kalman
    filter, weighted by its prior times its likelihood."""
    T = len(zs)
    Pi = expm(G_BF * DT_BF)
    R = np.diag(R_LIN)
    logw, means, covs, seqs = [], [], [], []
    for seq in itertools.product(range(2), repeat=T):
        lw = np.log(alpha0 @ Pi[:, seq[0]]) + sum(np.log(Pi[a, b]) for a, b in itertools.pairwise(seq))
        x, P = X0_LIN.copy(), np.diag(P0_LIN)
        xf, Pf, Qk = [], [], []
        for k, m in enumerate(seq):
            F, b = _mode_F_b(MODES_BF[m])
            Q = noise_of(MODES_BF[m], DT_BF)
            x, P = F @ x + b, F @ P @ F.T + Q
            Sy = H_LIN @ P @ H_LIN.T + R
            r = zs[k] - H_LIN @ x
            lw += -0.5 * (r @ np.linalg.solve(Sy, r) + np.linalg.slogdet(2 * np.pi * Sy)[1])
            K = P @ H_LIN.T @ np.linalg.inv(Sy)
            x, P = x + K @ r, (np.eye(4) - K @ H_LIN) @ P
            xf.append(x)
            Pf.append(P)
            Qk.append(Q)
        # RTS with the mode's offset b (x_pred = F x + b)
        xs, Ps = np.array(xf), np.array(Pf)
        for k in range(T - 2, -1, -1):
            F, b = _mode_F_b(MODES_BF[seq[k + 1]])
            P_pred = F @ Pf[k] @ F.T + Qk[k + 1]
            Gk = Pf[k] @ F.T @ np.linalg.inv(P_pred)
            xs[k] = xf[k] + Gk @ (xs[k + 1] - (F @ xf[k] + b))
            Ps[k] = Pf[k] + Gk @ (Ps[k + 1] - P_pred) @ Gk.T
        logw.append(lw)
        means.append(xs)
        covs.append(Ps)
        seqs.append(seq)
    w = np.exp(np.array(logw) - max(logw))
    w /= w.sum()
    seqs, means, covs = np.array(seqs), np.array(means), np.array(covs)
    probs = np.stack([(w[:, None] * (seqs == j)).sum(axis=0) for j in range(2)], axis=1)  # (T, 2)
    mean = np.einsum("s,ski->ki", w, means)
    dev = means - mean[None]
    cov = np.einsum("s,skij->kij", w, covs + dev[..., :, None] * dev[..., None, :])
    return probs, mean, cov


def imm_record(zs, process=None, last_alpha=None):
    """The real Gaussian bank (imm.step, constant rates) over the record, with step records
    (``last_alpha``: the last step's mode probabilities replaced by these)."""
    model = linear_model(RATES, process=process)
    observer = LinearObserver(model.layout)
    gb = imm.initial(model, X0_LIN, chol_psd(np.diag(P0_LIN)))
    ns = noise.initial_noise(model, model.filter_defaults)
    rec = smoother.SmoothingRecorder(model.layout, model.mode_names, dtype=np.float64)
    u = np.array([0.0, 0.0, V_D, 0.0, 0.0, 0.0])
    filtered = []
    for k, z in enumerate(zs):
        gb, ns, out = imm.step(model, observer, step_config(model), gb, ns, linear_context(u, DT_BF),
                               metric_fix(z), None, record=True)
        tr = out.transition._replace(start=k == 0)
        if last_alpha is not None and k == len(zs) - 1:
            tr = tr._replace(alpha=np.asarray(last_alpha, float))
        rec.add(float(k), tr)
        filtered.append(out.alpha.copy())
    return rec, np.array(filtered), gb


def test_mode_smoother_against_brute_force_enumeration():
    """Twelve seeded 6-step records (random true mode sequences). Kim's smoother over the IMM's
    per-mode summaries is an approximation of the exact posterior (the IMM merges the mode
    histories forward; the backward pass merges them again), so the bounds are tolerances, set
    about 1.5x above the errors seen: smoothed mode probabilities within 0.08 of the exact ones
    (0.03 on average, against 0.3 - 0.5 for the filtered ones), the smoothed vertical mean within
    0.15 exact standard deviations, its variance within 25 %, the horizontal (which the modes
    share) exact."""
    errs = []
    for seed in range(1, 13):
        zs = simulate_bf(np.random.default_rng(seed), 6)
        probs, mean, cov = brute_force(zs, np.array([1.0, 0.0]))
        rec, filtered, _ = imm_record(zs)
        _, xm, Pm, alpha = smoothed_arrays(rec)
        err_s, err_f = np.abs(alpha - probs).max(), np.abs(filtered - probs).max()
        errs.append(err_s)
        assert err_f > 0.2, (seed, err_f)  # a record where the later data matter
        assert err_s <= 0.08 and err_s <= 0.2 * err_f, (seed, err_s, err_f)
        sd = np.sqrt(cov[:, 2, 2])
        assert np.abs(xm[:, 2] - mean[:, 2]).max() <= 0.15 * sd.min(), (seed, xm[:, 2] - mean[:, 2], sd)
        np.testing.assert_allclose(Pm[:, 2, 2], cov[:, 2, 2], rtol=0.25)
        np.testing.assert_allclose(xm[:, :2], mean[:, :2], rtol=0, atol=1e-9 * np.abs(mean[:, :2]).max())
        np.testing.assert_allclose(alpha.sum(axis=1), 1.0, rtol=1e-12)
    assert np.mean(errs) <= 0.03, errs


def rbpf_record(zs, budget=64):
    """The particle bank (rbpf.step, constant rates) with room for every mode history (its
    forward pass is then the exact enumeration, test_core_rbpf), with step records; returns the
    recorder, the filtered mode probabilities and the number of histories alive at the end."""
    model = linear_model(RATES)
    observer = LinearObserver(model.layout)
    pb = rbpf.initial(model, X0_LIN, chol_psd(np.diag(P0_LIN)))
    ns = noise.initial_noise(model, model.filter_defaults)
    rng = np.random.default_rng(0)
    rec = smoother.SmoothingRecorder(model.layout, model.mode_names, dtype=np.float64)
    u = np.array([0.0, 0.0, V_D, 0.0, 0.0, 0.0])
    filtered = []
    for k, z in enumerate(zs):
        pb, ns, out = rbpf.step(model, observer, step_config(model, particles=budget), pb, ns,
                                linear_context(u, DT_BF), metric_fix(z), None, rng, record=True)
        rec.add(float(k), out.transition._replace(start=k == 0))
        filtered.append(out.alpha.copy())
    return rec, np.array(filtered), pb.x.shape[0]


def simulate_bf(rng, steps, noise_of=mode_noise):
    x = X0_LIN.copy()
    zs = []
    for m in rng.integers(0, 2, steps):
        F, b = _mode_F_b(MODES_BF[m])
        x = F @ x + b + np.sqrt(np.diag(noise_of(MODES_BF[m], DT_BF))) * rng.standard_normal(4)
        zs.append(H_LIN @ x + np.sqrt(R_LIN) * rng.standard_normal(3))
    return zs


def test_particle_smoother_against_brute_force_enumeration():
    """The ASR-UPF's backward pass (over the per-mode summaries of its candidates) on the same
    twelve records, the particle set with room for every history (its forward pass exact): the
    summaries merge the histories per mode, so again tolerances about 1.5x above the errors seen
    (mode probabilities within 0.055, 0.03 on average; vertical mean within 0.2 standard
    deviations, variance within 45 %)."""
    errs = []
    for seed in range(1, 13):
        zs = simulate_bf(np.random.default_rng(seed), 6)
        probs, mean, cov = brute_force(zs, np.array([1.0, 0.0]))
        rec, filtered, alive = rbpf_record(zs)
        assert alive >= 56, alive
        _, xm, Pm, alpha = smoothed_arrays(rec)
        err_s, err_f = np.abs(alpha - probs).max(), np.abs(filtered - probs).max()
        errs.append(err_s)
        assert err_s <= 0.055 and err_s <= 0.2 * err_f, (seed, err_s, err_f)
        sd = np.sqrt(cov[:, 2, 2])
        assert np.abs(xm[:, 2] - mean[:, 2]).max() <= 0.2 * sd.min(), (seed, xm[:, 2] - mean[:, 2], sd)
        np.testing.assert_allclose(Pm[:, 2, 2], cov[:, 2, 2], rtol=0.45)
        np.testing.assert_allclose(xm[:, :2], mean[:, :2], rtol=0, atol=1e-8 * np.abs(mean[:, :2]).max())
    assert np.mean(errs) <= 0.03, errs


def test_backward_step_exact_where_kims_assumptions_hold():
    """Two steps, both modes with the same noise: the modes' filtered covariances are equal at
    step 0, the backward message of step 1 is the measurement's likelihood and each pair's
    prediction is exactly Gaussian. Given the exact mode probabilities at step 1 (the IMM's own
    are not: it scores each mode's merged prediction), the smoothed step 0 (its mode
    probabilities, mean and covariance: the mixture over the pairs) is the exact posterior, to
    rounding. Every part of the backward step enters: the pairs' weights and offsets, the
    evidence of the later data about the earlier mode, the within-pair gain."""
    same = {**Q_LIN, "level": Q_LIN["vertical"]}

    def noise_of(mode, dt):
        return mode_noise("DESC", dt)

    for seed in range(4):
        zs = simulate_bf(np.random.default_rng(seed), 2, noise_of)
        probs, mean, cov = brute_force(zs, np.array([1.0, 0.0]), noise_of)
        rec, filtered, _ = imm_record(zs, same, last_alpha=probs[1])
        _, xm, Pm, alpha = smoothed_arrays(rec)
        assert np.abs(filtered[0] - probs[0]).max() > 0.02  # the second measurement matters
        np.testing.assert_allclose(alpha[0], probs[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(xm[0], mean[0], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(Pm[0], cov[0], rtol=1e-9, atol=1e-12)


def test_group_moments_and_mixture_transition_equal_their_per_group_loops():
    """The record's mixture moments (matrix products over all groups at once) against the per
    group / per pair sums they stand for, with StateLayout.mean for the means: angles on both
    sides of 0 / 2 pi, a group without components, a group whose weights are all zero."""
    rng = np.random.default_rng(3)
    n_c, n = 60, LAYOUT.dim
    x = rng.normal(0, 5, (n_c, n))
    dst = rng.choice([0, 2, 3], n_c)  # mode 1 entered by no candidate
    # the angle: across 0 / 2 pi (the wrapped offsets), around pi in mode 2 (offsets from a member)
    x[:, LAYOUT.angles[0]] = (np.where(dst == 2, np.pi, 0.0) + rng.uniform(-0.3, 0.3, n_c)) % (2 * np.pi)
    P = chol_psd(np.eye(n) + 0.1 * rng.normal(size=(n_c, n, n)) @ rng.normal(size=(n_c, n, n)).swapaxes(1, 2))
    src = rng.integers(0, 4, n_c)
    w = np.where(dst == 3, 0.0, rng.random(n_c))
    xp, Pp, C = x[::-1] + 1.0, P[::-1], rng.normal(size=(n_c, n, n))

    def normalised(sel):  # the weights of the components sel, normalised (uniform if all zero)
        return w[sel] / w[sel].sum() if w[sel].sum() > 0 else np.full(sel.sum(), 1.0 / sel.sum())

    def loop(x, P, group, G):  # the oracle: group by group
        mean, cov, dev = np.zeros((G, n)), np.zeros((G, n, n)), np.zeros_like(x)
        for g in np.unique(group):
            sel = group == g
            wg = normalised(sel)
            mean[g] = LAYOUT.mean(x[sel], wg, axis=0)
            dev[sel] = LAYOUT.residual(x[sel], mean[g][None])
            cov[g] = sum(wc * (Pc + np.outer(d, d)) for wc, Pc, d in zip(wg, P[sel], dev[sel], strict=True))
        return mean, cov, dev

    for got, want in zip(smoother_forward.group_moments(LAYOUT, x, P, w, dst, 4), loop(x, P, dst, 4),
                         strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    modes, m0, c0, mp, cp, Cq, pair_src, pair_dst, weight, eps, delta = smoother_forward.mixture_transition(
        LAYOUT, 4, src, dst, w, x, P, xp, Pp, C)
    col = np.searchsorted(modes, dst)
    (m0_, c0_, d0), (mp_, cp_, dp) = loop(x, P, col, 3), loop(xp, Pp, col, 3)
    assert list(modes) == [0, 2, 3]
    for got, want in ((m0, m0_), (c0, c0_), (mp, mp_), (cp, cp_)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    for q in range(3):
        sel = col == q
        terms = zip(normalised(sel), C[sel], d0[sel], dp[sel], strict=True)
        want = sum(wc * (Cc + np.outer(a, b)) for wc, Cc, a, b in terms)
        np.testing.assert_allclose(Cq[q], want, rtol=1e-12, atol=1e-12)
    pairs = sorted(set(zip(src, col, strict=True)))
    assert list(zip(pair_src, pair_dst, strict=True)) == pairs
    for i, (j, q) in enumerate(pairs):
        sel = (src == j) & (col == q)
        np.testing.assert_allclose(weight[i], w[sel].sum(), rtol=1e-12)
        wi = normalised(sel)
        np.testing.assert_allclose(eps[i], wi @ d0[sel], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(delta[i], wi @ dp[sel], rtol=1e-12, atol=1e-12)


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
