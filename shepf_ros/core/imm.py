"""Gaussian hybrid step (paper eqs. 18-25 with one SR-UKF per mode): ``sr_ukf``, ``asr_ukf``,
``imm_ukf``. A pure function over a small state record.

Per step: transition rows from each mode's estimate at k-1 (guards, or constant rates for the
IMM), predicted mode probabilities (eq. 22), mixing (eq. 19: each mode starts from the
moment-matched mixture of the modes that lead into it), time update of each *active* mode
(predicted probability above ``FilterSettings.mode_epsilon``; the others are skipped and keep their prior
probability), then with a measurement: the mixture's NIS for gating, the VB noise update on the
mixture (adaptive methods), each mode's SR-UKF update, its likelihood ``N(r; 0, S_y S_y^T)``
(eq. 23), times the velocity's vertical-speed evidence where the model has it
(``vertical_speed.py``; also when the gate refused the position rows), and the posterior mode
probabilities (eq. 24). Output: the fused mixture (eq. 25).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import bank, vertical_speed
from .filter_config import FilterConfig
from .hybrid_model import HybridModel
from .linalg import tria
from .noise import NoiseState
from .observation import Observer
from .smoother_forward import Transition, covariance, gaussian_transition
from .transitions import constant_rate_matrix, guard_features, guard_matrix
from .types import Measurement

MIX_TOL = 1e-12  # mixing weights below this are treated as zero


class GaussianBank(NamedTuple):
    """One SR-UKF per mode: x (M, n), S (M, n, n), alpha (M,) mode probabilities, active (M,)
    bool (propagated at the last step; an inactive mode's x, S are stale)."""

    x: np.ndarray
    S: np.ndarray
    alpha: np.ndarray
    active: np.ndarray


class StepOutput(NamedTuple):
    x: np.ndarray  # (n,) fused
    P: np.ndarray  # (n, n)
    alpha: np.ndarray  # (M,)
    nis: float | None
    n_rows: int  # measurement rows behind nis (0 without a measurement)
    rejected: bool
    n_eff: float
    n_fallback: int
    transition: Transition | None = None  # with record=True: what the smoother needs
    refused: tuple[str, ...] = ()  # the sensors the outlier gate refused (bank.GATE_GROUPS)


def initial(model: HybridModel, x0: np.ndarray, S0: np.ndarray) -> GaussianBank:
    M = len(model.modes)
    alpha = np.zeros(M)
    alpha[model.initial_mode] = 1.0
    return GaussianBank(np.broadcast_to(x0, (M, x0.size)).copy(), np.broadcast_to(S0, (M,) + S0.shape).copy(),
                        alpha, alpha > 0)


def step(model: HybridModel, observer: Observer, cfg: FilterConfig, gb: GaussianBank, ns: NoiseState,
         ctx: bank.StepContext, y: Measurement | None, gate: float | None, record: bool = False):
    """One Gaussian hybrid step; returns ``(bank, noise, StepOutput)``. ``record``: also the
    step's :class:`smoother_forward.Transition` in ``StepOutput.transition``."""
    M = len(model.modes)
    modes = np.arange(M)
    P_prev = gb.S @ np.swapaxes(gb.S, -1, -2)
    if cfg.constant_rates:
        gamma = constant_rate_matrix(model, modes, ctx.dt)
    else:
        f, Cf = guard_features(gb.x, P_prev, ctx.u, ctx.A_mid, observer, model.guard_features_read)
        gamma = guard_matrix(model, modes, f, Cf, ctx.dt)
    gamma = np.where(gb.active[:, None], gamma, 0.0)  # stale modes lead nowhere
    prior = gamma.T @ gb.alpha  # (M,) eq. 22
    active = prior > cfg.settings.mode_epsilon
    if not active.any():
        active = prior == prior.max()
    ia = np.flatnonzero(active)
    x, S = _mix(model, gb, gamma, ia)
    sw = bank.sigma_weights(model, cfg.settings)
    n_fb = 0
    x0, S0, C = x[ia], S[ia], None
    if ctx.dt > 0:
        xa, Sa, n_fb, *cross = bank.predict(model, ns, x[ia], S[ia], ia, ctx, sw, cross=record)
        x[ia], S[ia] = xa, Sa
        C = cross[0] if record else None
    alpha = prior.copy()
    nis, n_rows, rejected = None, 0, False
    refused: tuple[str, ...] = ()
    if y is not None:
        w_prior = prior[ia] / prior[ia].sum()
        res = bank.update(model, observer, cfg, ns, x[ia], S[ia], w_prior, y, ctx, sw, gate)
        nis, n_rows, rejected, refused, ns = res.nis, res.n_rows, res.rejected, res.refused, res.noise
        n_fb += res.n_fallback
        x[ia], S[ia] = res.x, res.S  # the rows the gate kept (all of them, or none)
        log_lik = res.log_lik
        evidence = vertical_speed.log_likelihood(model, float(ns.var_v[2]), x[ia], S[ia], ia, y)
        if evidence is not None:
            log_lik = log_lik + evidence
        lp = np.log(np.maximum(prior[ia], 1e-300)) + log_lik  # eq. 24
        lp = np.exp(lp - lp.max())
        alpha[ia] = prior[ia].sum() * lp / lp.sum()
    alpha = alpha / alpha.sum()
    a = alpha[ia] / alpha[ia].sum()
    xf, Pf = bank.mixture_moments(x[ia], S[ia], a, model)
    tr = None
    if record:
        P0, alpha_f = covariance(S0), np.zeros(M)
        alpha_f[ia] = a
        xp, Pp = (x0, P0) if C is None else (xa, covariance(Sa))
        tr = gaussian_transition(model.layout, gamma * gb.alpha[:, None], gb.x, ia, x0, P0, xp, Pp,
                                 P0 if C is None else C, x, covariance(S), alpha_f, MIX_TOL)
    out = StepOutput(xf, Pf, alpha, nis, n_rows, rejected, 1.0, n_fb, tr, refused)
    return GaussianBank(x, S, alpha, active), ns, out


def _mix(model: HybridModel, gb: GaussianBank, gamma: np.ndarray, ia: np.ndarray):
    """Eq. 19: each active mode q starts from the mixture of the modes j with weight gamma_jq alpha_j."""
    layout = model.layout
    x, S = gb.x.copy(), gb.S.copy()
    mu = gamma * gb.alpha[:, None]  # (M_j, M_q)
    for q in ia:
        wq = mu[:, q]
        total = wq.sum()
        if total <= 0:
            continue
        wq = wq / total
        if wq[q] >= 1.0 - MIX_TOL:
            continue
        src = np.flatnonzero(wq > MIX_TOL)
        wj = wq[src] / wq[src].sum()
        X = gb.x[src]  # (J, n)
        x0 = layout.mean(X, wj, axis=0)
        dev = layout.residual(X, x0[None]) * np.sqrt(wj)[:, None]  # (J, n)
        Sw = gb.S[src] * np.sqrt(wj)[:, None, None]  # (J, n, n)
        A = np.concatenate([np.moveaxis(Sw, 0, -2).reshape(layout.dim, -1), dev.T], axis=-1)
        x[q], S[q] = x0, tria(A)
    return x, S
