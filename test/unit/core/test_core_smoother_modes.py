"""The smoother (core.smoother) with two modes, against brute-force enumeration.

Two modes, linear (the exactly linear LEVEL / DESC hybrid of core_helpers, run by the real
``imm.step`` / ``rbpf.step`` with ``record=True``): the mode smoother against brute-force
enumeration of the 2^6 mode sequences of a 6-step record, each smoothed exactly by a linear RTS
smoother; the backward step where Kim's assumptions hold; the forward pass's grouped moments
against their per-group loops. The single-mode oracles: test_core_smoother.py.
"""
from __future__ import annotations

import itertools

import numpy as np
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
    smoothed_arrays,
    step_config,
)
from scipy.linalg import expm
from test_core_sr_ukf import LAYOUT

from shepf_ros.core import imm, noise, rbpf, smoother, smoother_forward
from shepf_ros.core.linalg import chol_psd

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
