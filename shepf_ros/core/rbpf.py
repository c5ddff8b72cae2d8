"""Hybrid particle step (``asr_upf``): particles over the discrete mode history, each carrying an
SR-UKF over the continuous state (a Rao-Blackwellised particle filter; Andrieu & Doucet 2002,
Fearnhead & Clifford 2003). A pure function over a small state record.

Given the inputs and the mode history the continuous posterior is Gaussian to the UKF's
accuracy, so the particles carry only the discrete part (not the paper's sampling of the
continuous state, eq. 12; why: decisions.md C6): *which* mode, and *when* the switch at a guard
happened. Each particle is one mode history, with its own UKF (so its own psi through a turn,
its own position after a late or early switch), and its own switching time at each guard (the
guard probability is evaluated on the particle's own state).

Per step, with particles ``p`` (mode ``m_p``, weight ``w_p``):

1. candidates: every (particle, next mode) pair ``(p, q)`` with prior weight
   ``w_p gamma_{m_p q}(x_p, P_p)`` (guards from the particle's own estimate, or constant rates),
   pruned below ``PRUNE`` of the largest; when more than ``PRESELECT`` times the budget remain
   (models where every mode can always switch, such as aircraft.yaml), they are first thinned
   to that many by the same optimal selection on their prior weights (unbiased, so the
   two-stage selection is too), which bounds the cost of a step; a step without a measurement
   selects its N survivors here (step 4 on the same prior weights: no likelihood would change
   them), so that only the survivors are predicted;
2. each candidate's SR-UKF time update in mode q;
3. with a measurement: each candidate's SR-UKF update and its weight times the likelihood
   ``N(r; 0, S_y S_y^T)`` (the exact marginal likelihood of the mode history's Gaussian), and
   times the velocity's vertical-speed evidence where the model has it (``vertical_speed.py``);
4. selection of at most N candidates by Fearnhead & Clifford's optimal resampling: candidates
   with weight above ``1/c`` are kept as they are, the rest are resampled (stratified) to
   weight ``1/c`` where ``c`` solves ``sum min(c w, 1) = N``. It is unbiased and keeps no
   duplicate: the set holds up to N *distinct* mode histories, and only as many as there are
   (a single particle while one history is all the guards allow).

Mode probabilities are the weights summed per mode; the output is the mixture's moments. With
``record`` the step also summarises its candidates per mode for the smoother
(``smoother_forward.mixture_transition``: which mode each came from and enters, its prior
weight, its prior, prediction and their cross-covariance) and its survivors per mode.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import bank, vertical_speed
from .filter_config import FilterConfig
from .hybrid_model import HybridModel
from .imm import StepOutput
from .noise import NoiseState
from .observation import Observer
from .resampling import SCHEMES, optimal_selection
from .smoother_forward import Transition, covariance
from .transitions import constant_rate_matrix, guard_features, guard_matrix
from .types import Measurement

PRUNE = 1e-12  # candidates with a prior weight below this fraction of the largest are dropped
PRESELECT = 2  # at most this many times the budget of candidates get an SR-UKF update


class ParticleBank(NamedTuple):
    """x (N, n), S (N, n, n), mode (N,) int, logw (N,) normalised log weights; N <= the budget."""

    x: np.ndarray
    S: np.ndarray
    mode: np.ndarray
    logw: np.ndarray


def initial(model: HybridModel, x0: np.ndarray, S0: np.ndarray) -> ParticleBank:
    """One particle in the initial mode: the set grows as mode histories branch."""
    return ParticleBank(x0[None].copy(), S0[None].copy(), np.array([model.initial_mode]), np.zeros(1))


def step(model: HybridModel, observer: Observer, cfg: FilterConfig, pb: ParticleBank, ns: NoiseState,
         ctx: bank.StepContext, y: Measurement | None, gate: float | None, rng: np.random.Generator,
         record: bool = False):
    """One hybrid particle step with at most ``cfg.particles`` mode histories; returns
    ``(bank, noise, StepOutput)`` (``record``: with the step's ``smoother_forward.Transition``)."""
    budget = cfg.particles
    if budget is None:
        raise ValueError(f"{cfg.method}: a particle step needs a particle budget (FilterConfig.particles)")
    P_par = None
    if cfg.constant_rates:
        gamma = constant_rate_matrix(model, pb.mode, ctx.dt)  # (N, M)
    else:
        P_par = covariance(pb.S)  # (N, n, n)
        f, Cf = guard_features(pb.x, P_par, ctx.u, ctx.A_mid, observer, model.guard_features_read)
        gamma = guard_matrix(model, pb.mode, f, Cf, ctx.dt)
    with np.errstate(divide="ignore"):
        logc = pb.logw[:, None] + np.log(gamma)  # (N, M)
    keep = logc > logc.max() + np.log(PRUNE)
    parent, mode = np.nonzero(keep)
    logw = logc[parent, mode]
    logw -= _logsumexp(logw)
    if y is None and logw.size > budget:  # no likelihood to come: select now, predict only the survivors
        idx, logw = _select(cfg.settings.resampling, np.exp(logw), budget, rng)
        parent, mode = parent[idx], mode[idx]
    elif logw.size > PRESELECT * budget:  # many live switches: thin the candidates by their prior first
        idx, w_pre = optimal_selection(np.exp(logw), PRESELECT * budget, rng)
        parent, mode, logw = parent[idx], mode[idx], np.log(w_pre / w_pre.sum())
    x, S = pb.x[parent], pb.S[parent]
    sw = bank.sigma_weights(model, cfg.settings)
    n_fb = 0
    x0, S0, C, w_prior, cand = x, S, None, np.exp(logw) if record else None, mode
    if ctx.dt > 0:
        x, S, n_fb, *cross = bank.predict(model, ns, x, S, mode, ctx, sw, cross=record)
        C = cross[0] if record else None
    xp, Sp, predicted = x, S, logw  # the survivors are these candidates with these weights until they change
    nis, n_rows, rejected = None, 0, False
    refused: tuple[str, ...] = ()
    if y is not None:
        res = bank.update(model, observer, cfg, ns, x, S, np.exp(logw), y, ctx, sw, gate)
        nis, n_rows, rejected, refused, ns = res.nis, res.n_rows, res.rejected, res.refused, res.noise
        n_fb += res.n_fallback
        x, S = res.x, res.S  # the rows the gate kept (all of them, or none)
        logw = logw + res.log_lik
        logw -= _logsumexp(logw)
    evidence = vertical_speed.log_likelihood(model, float(ns.var_v[2]), x, S, mode, y)
    if evidence is not None:
        logw = logw + evidence
        logw -= _logsumexp(logw)
    if logw.size > budget:
        idx, logw = _select(cfg.settings.resampling, np.exp(logw), budget, rng)
        x, S, mode = x[idx], S[idx], mode[idx]
    w = np.exp(logw)
    alpha = np.bincount(mode, weights=w, minlength=len(model.modes)).astype(float)
    alpha /= alpha.sum()
    xf, Pf = bank.mixture_moments(x, S, w, model)
    n_eff = float(1.0 / np.sum(w * w))
    tr = None
    if record:
        assert w_prior is not None  # set with record
        M = len(model.modes)
        summary = bank.transition_summary(model.layout, M, pb.mode[parent], cand, w_prior, x0, S0, xp, Sp, C,
                                          P_par, parent)
        if logw is predicted and x is xp:  # no measurement, evidence or selection since the prediction:
            modes, _, _, mp, Pmp = summary[:5]  # the modes' moments are the predicted ones
            xm, Pm = np.zeros((M, mp.shape[1])), np.zeros((M, *Pmp.shape[1:]))
            xm[modes], Pm[modes] = mp, Pmp
        else:
            xm, Pm, _ = bank.factor_group_moments(model.layout, x, S, w, mode, M)
        tr = Transition._make((*summary, xm, Pm, alpha, False))
    out = StepOutput(xf, Pf, alpha, nis, n_rows, rejected, n_eff, n_fb, tr, refused)
    return ParticleBank(x, S, mode, logw), ns, out


def _select(resampling: str, w: np.ndarray, budget: int, rng: np.random.Generator):
    """Indices and log weights of at most ``budget`` survivors of candidates with weights w,
    selected by ``resampling`` (``filter_config.RESAMPLING``)."""
    if resampling == "optimal":
        idx, w_new = optimal_selection(w, budget, rng)
    else:  # a classical scheme: budget draws, equal weights (duplicates possible)
        idx = SCHEMES[resampling](w / w.sum(), rng, budget)
        w_new = np.full(budget, 1.0 / budget)
    return idx, np.log(w_new / w_new.sum())


def _logsumexp(a: np.ndarray) -> float:
    m = a.max()
    return float(m + np.log(np.sum(np.exp(a - m))))
