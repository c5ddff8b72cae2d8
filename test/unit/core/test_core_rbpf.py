"""The hybrid particle step (core.rbpf: particles over mode histories, each with an SR-UKF).

Oracles: (a) the single SR-UKF (the Gaussian bank with one mode) for a one-mode model;
(b) the exact enumeration of all 2^6 mode histories of a linear two-mode model, one FilterPy
``KalmanFilter`` chain per history, weighted by the product of the transition probabilities
(``expm(G dt)``, scipy) and the measurement likelihoods (scipy's multivariate normal): with a
budget above the number of histories the particle step *is* that enumeration; (c) a property:
the weights do not collapse onto one history at the fixes of a base-turn flight.
"""
from __future__ import annotations

import dataclasses
import itertools

import numpy as np
from core_helpers import (
    DT_LIN,
    H_LIN,
    P0_LIN,
    X0_LIN,
    LinearObserver,
    flight,
    kalman_filter,
    linear_context,
    linear_model,
    metric_fix,
    run_estimator,
    step_config,
    switching_truth,
)
from scipy.linalg import expm
from scipy.stats import multivariate_normal

from shepf_ros.core import noise, rbpf
from shepf_ros.core.estimators import make_estimator
from shepf_ros.core.linalg import chol_psd
from shepf_ros.core.model_file import load_model

MODES = ("LEVEL", "DESC")


def one_mode(model, name="HH_DT"):
    q = model.mode_names.index(name)
    return dataclasses.replace(model, modes=(model.modes[q],), initial_mode=0, guards=(), imm_rates=None,
                               terminal_modes=())


def test_one_mode_particle_filter_is_the_single_sr_ukf():
    """No transitions: the particle step keeps one history and equals the adaptive SR-UKF."""
    model = one_mode(load_model())
    fl = flight(0.5, 0)
    a = make_estimator(model, "asr_upf", particles=16, seed=0)
    b = make_estimator(model, "asr_ukf")
    ea = run_estimator(a, fl, t_end=60.0)
    eb = run_estimator(b, fl, t_end=60.0)
    assert len(ea) == len(eb) > 500
    for x, y in zip(ea, eb, strict=True):
        np.testing.assert_allclose(x.x, y.x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(x.P, y.P, rtol=1e-12, atol=1e-15)
        assert x.diagnostics["particles"] == 1 and x.diagnostics["n_eff"] == 1.0


def enumerate_histories(model, steps):
    """Brute force: every mode history (m_1..m_K) after the initial mode, one KF chain each."""
    T = expm(model.imm_rates * DT_LIN)
    hists = []
    for seq in itertools.product(range(len(MODES)), repeat=len(steps)):
        kf = None
        logw, prev = 0.0, model.initial_mode
        x, P = X0_LIN.copy(), np.diag(P0_LIN)
        for (u, z), m in zip(steps, seq, strict=True):
            kf = kalman_filter(MODES[m], x, P)
            kf.predict(u)
            S = H_LIN @ kf.P @ H_LIN.T + kf.R
            logw += np.log(T[prev, m]) + multivariate_normal(H_LIN @ kf.x, S).logpdf(z)
            kf.update(z)
            x, P, prev = kf.x.copy(), kf.P.copy(), m
        hists.append((seq, logw, x, P))
    logw = np.array([h[1] for h in hists])
    w = np.exp(logw - logw.max())
    w /= w.sum()
    X = np.array([h[2] for h in hists])
    Ps = np.array([h[3] for h in hists])
    last = np.array([h[0][-1] for h in hists])
    alpha = np.array([w[last == q].sum() for q in range(len(MODES))])
    mean = w @ X
    dev = X - mean
    P = np.einsum("h,hij->ij", w, Ps + dev[:, :, None] * dev[:, None, :])
    return alpha, mean, P, w


def test_particles_with_room_for_every_history_are_the_exact_enumeration():
    model = linear_model({"LEVEL": {"DESC": 0.8}, "DESC": {"LEVEL": 0.5}})
    observer = LinearObserver(model.layout)
    steps = switching_truth(7, steps=6, descent=(2, 5))
    pb = rbpf.initial(model, X0_LIN, chol_psd(np.diag(P0_LIN)))
    ns = noise.initial_noise(model, model.filter_defaults)
    rng = np.random.default_rng(0)
    for u, z in steps:
        pb, ns, out = rbpf.step(model, observer, step_config(model, particles=64), pb, ns, linear_context(u),
                                metric_fix(z), None, rng)
    assert pb.x.shape[0] == 2 ** 6  # every history is alive: none was pruned or resampled
    alpha, mean, P, w = enumerate_histories(model, steps)
    assert w.min() > 1e-9 and 0.05 < alpha[1] < 0.95  # an informative, unpruned case
    np.testing.assert_allclose(out.alpha, alpha, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(out.x, mean, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(out.P, P, rtol=1e-9, atol=1e-12)
    # the particle weights are the histories' posterior probabilities
    np.testing.assert_allclose(np.sort(np.exp(pb.logw)), np.sort(w), rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(out.n_eff, 1.0 / np.sum(w * w), rtol=1e-8)


def test_weights_do_not_collapse_at_the_fixes_of_a_base_turn(record_property):
    """ESS over time around the first guard (WPT1), where many mode histories are alive.

    A fix must not collapse the weights onto one history: at every fix with >= 10 histories
    alive and an ESS of at least 2 just before it, the ESS stays above half its previous value.
    The ESS over time is printed (pytest -s) and recorded as a property of the test.
    """
    fl = flight(0.5, 0)
    t_switch = fl.switch_times[0]
    est = make_estimator(load_model(), "asr_upf", particles=64, seed=0)
    rows = []

    def on_step(t, e, y):
        rows.append((t, e.diagnostics["n_eff"], e.diagnostics["particles"], y is not None and y.has_fix))

    run_estimator(est, fl, t_start=t_switch - 25.0, t_end=t_switch + 25.0, on_step=on_step)
    ess = np.array([r[1] for r in rows])
    n = np.array([r[2] for r in rows])
    fix = np.array([r[3] for r in rows])
    timeline = [(round(t, 1), round(e, 2), p) for t, e, p, f in rows if f]
    print("ESS at the fixes (t, ESS, histories):", timeline)
    record_property("ess_at_fixes", timeline)
    checked = 0
    for k in range(1, len(rows)):
        if fix[k] and n[k] >= 10 and ess[k - 1] >= 2.0:
            checked += 1
            assert ess[k] >= 0.5 * ess[k - 1], \
                f"ESS collapsed at t={rows[k][0]:.1f}: {ess[k - 1]:.2f} -> {ess[k]:.2f}"
    assert checked >= 10, "too few fixes with many histories alive: the check was vacuous"
    assert n.max() >= 10


def test_selection_survives_candidates_whose_weight_underflows():
    """Budget 2, four candidates of which the two in the descent mode get a likelihood of
    ~exp(-4000) (the vertical input jumps to 3 km/s): their weights are exactly zero, the
    two level ones must survive with all the weight (the selection must not fail)."""
    model = linear_model({"LEVEL": {"DESC": 0.8}, "DESC": {"LEVEL": 0.5}})
    observer = LinearObserver(model.layout)
    pb = rbpf.initial(model, X0_LIN, chol_psd(np.diag(P0_LIN)))
    ns = noise.initial_noise(model, model.filter_defaults)
    rng = np.random.default_rng(0)
    z = H_LIN @ X0_LIN
    for v_d in (1.0, 3000.0):
        u = np.array([0.0, 0.0, v_d, 0.0, 0.0, 0.0])
        pb, ns, out = rbpf.step(model, observer, step_config(model, particles=2), pb, ns, linear_context(u),
                                metric_fix(z), None, rng)
    assert pb.x.shape[0] == 2 and np.all(pb.mode == 0)
    np.testing.assert_allclose(out.alpha, [1.0, 0.0], atol=1e-300)
    assert np.isfinite(out.x).all()


def test_a_prediction_step_selects_before_predicting_and_stays_unbiased():
    """A step without a measurement selects its survivors on the candidates' prior weights and
    predicts only them (rbpf.step's docstring): never more than the budget, each survivor its
    parent's SR-UKF predicted in its own mode (the single-filter prediction as the oracle), and
    the mode probabilities unbiased: over seeded runs their mean is the full candidate mixture's,
    sum_p w_p expm(G dt)[m_p, q] (scipy), within 4 standard errors."""
    from shepf_ros.core import bank

    model = linear_model({"LEVEL": {"DESC": 0.8}, "DESC": {"LEVEL": 0.5}})
    observer = LinearObserver(model.layout)
    cfg = step_config(model, particles=3)
    rng0 = np.random.default_rng(5)
    N = 8  # 16 candidates > 2 x the budget: the prior thinning of a measured step would apply
    x = X0_LIN + rng0.normal(0.0, 1.0, (N, X0_LIN.size)) * np.sqrt(P0_LIN)
    S = np.broadcast_to(chol_psd(np.diag(P0_LIN)), (N, X0_LIN.size, X0_LIN.size)).copy()
    mode = np.array([0, 1] * (N // 2))
    w = rng0.dirichlet(np.ones(N))
    pb = rbpf.ParticleBank(x, S, mode, np.log(w))
    ns = noise.initial_noise(model, model.filter_defaults)
    u = np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
    dt = 1.0  # switches likely (the rates 0.8 and 0.5 per s): a selection that lost them would show
    ctx = linear_context(u, dt)
    T = expm(model.imm_rates * dt)
    full = w @ T[mode]  # (2,) the candidates' mixture over the next mode
    sw = bank.sigma_weights(model, cfg.settings)
    alphas = []
    for seed in range(2000):
        out_pb, _, out = rbpf.step(model, observer, cfg, pb, ns, ctx, None, None, np.random.default_rng(seed))
        assert out_pb.x.shape[0] == 3
        alphas.append(out.alpha)
        if seed < 3:  # every survivor: some parent's filter predicted in the survivor's mode
            for xs, q in zip(out_pb.x, out_pb.mode, strict=True):
                preds = [bank.predict(model, ns, x[p:p + 1], S[p:p + 1], np.array([q]), ctx, sw)[0][0]
                         for p in range(N)]
                assert min(np.abs(xs - pr).max() for pr in preds) < 1e-12
    alphas = np.array(alphas)
    se = alphas.std(axis=0) / np.sqrt(len(alphas))
    assert np.all(np.abs(alphas.mean(axis=0) - full) < 4 * se + 1e-12), (alphas.mean(axis=0), full, se)
    assert se[0] > 1e-3  # the selection does vary the mode probabilities: the test has power


def test_the_record_holds_the_survivors_moments_per_mode_with_and_without_a_measurement():
    """What a recorded step gives the smoother as its filtered moments per mode (Transition x, P)
    is the mixture of the survivors it returns, grouped by mode (smoother_forward.group_moments,
    itself tested against a per-group loop): after a step without a measurement (the survivors
    are then its predicted candidates, whose moments the record reuses) and after one with a
    measurement, with constant rates and with guards. And the prior of each mode entered
    (x0, P0) is the mixture of the parents' (x, S S^T) weighted by w_p gamma_pq, with gamma
    computed here from scipy's expm or the transitions' functions (the step reuses the parents'
    covariances of the guards for it)."""
    from scipy.linalg import expm

    from shepf_ros.core.smoother_forward import covariance, group_moments
    from shepf_ros.core.transitions import guard_features, guard_matrix

    guard = [{"from": "LEVEL", "to": "DESC", "L": [[0, 0, 1, 0]], "mu": [float(X0_LIN[2])],
              "Sigma": [[4.0]], "a": 0.05, "b": 0.3},
             {"from": "DESC", "to": "LEVEL", "L": [[0, 0, 1, 0]], "mu": [float(X0_LIN[2])],
              "Sigma": [[4.0]], "a": 0.05, "b": 0.3}]
    cases = [(linear_model({"LEVEL": {"DESC": 0.8}, "DESC": {"LEVEL": 0.5}}), True),
             (linear_model(transitions=guard), False)]
    rng0 = np.random.default_rng(3)
    dt, u = 1.0, np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
    for model, constant in cases:
        observer = LinearObserver(model.layout)
        cfg = step_config(model, particles=6, constant_rates=constant)  # 12 candidates: all updated
        N, n, M = 6, X0_LIN.size, len(model.modes)
        x = X0_LIN + rng0.normal(0.0, 1.0, (N, n)) * np.sqrt(P0_LIN)
        S = np.array([chol_psd(np.diag(P0_LIN) * rng0.uniform(0.5, 2.0)) for _ in range(N)])
        pb = rbpf.ParticleBank(x, S, np.array([0, 1] * (N // 2)), np.log(rng0.dirichlet(np.ones(N))))
        ns = noise.initial_noise(model, model.filter_defaults)
        ctx = linear_context(u, dt)
        for y in (None, metric_fix(H_LIN @ X0_LIN + 1.0), None):
            prior = pb
            pb, ns, out = rbpf.step(model, observer, cfg, pb, ns, ctx, y, None, rng0, record=True)
            tr = out.transition
            xm, Pm, _ = group_moments(model.layout, pb.x, covariance(pb.S), np.exp(pb.logw), pb.mode, M)
            live = out.alpha > 0
            assert live.sum() == 2, out.alpha  # both modes survive: each mode's row is checked
            np.testing.assert_allclose(tr.x[live], xm[live], rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(tr.P[live], Pm[live], rtol=1e-12, atol=1e-9)
            if y is None:
                continue  # (its candidates were selected at random before the prediction)
            P_par = prior.S @ np.swapaxes(prior.S, 1, 2)
            if constant:
                gamma = expm(model.imm_rates * dt)[prior.mode]
            else:
                f, Cf = guard_features(prior.x, P_par, u, ctx.A_mid, observer, model.guard_features_read)
                gamma = guard_matrix(model, prior.mode, f, Cf, dt)
            assert list(tr.modes) == [0, 1]
            for q in range(M):
                v = np.exp(prior.logw) * gamma[:, q]
                x0, P0, _ = group_moments(model.layout, prior.x, P_par, v, np.zeros(N, int), 1)
                np.testing.assert_allclose(tr.x0[q], x0[0], rtol=1e-12, atol=1e-9)
                np.testing.assert_allclose(tr.P0[q], P0[0], rtol=1e-12, atol=1e-9)
