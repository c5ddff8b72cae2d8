"""Hybrid estimation step (paper eqs. 18-25, DESIGN.md section 4), batched over (modes, particles).

One engine serves every method; the method only sets three switches:

============  =========  ========  ==========  ===========
method        particles  adaptive  sampling    transitions
============  =========  ========  ==========  ===========
``sr_ukf``    1          no        no          guards
``asr_ukf``   1          yes       no          guards
``asr_upf``   N          yes       yes         guards
``imm_ukf``   1          no        no          constant rates
============  =========  ========  ==========  ===========

Choices where the paper and DESIGN.md are silent (stated once, here):

* Inactive modes (predicted probability below ``mode_epsilon``) are skipped: not propagated,
  not updated, left out of the fused output (whose weights are renormalised over the active
  modes) and keep their prior probability. A mode that was inactive at k-1 does not mix in
  its own stale state when it becomes active: it starts from the other modes' mixture.
* Process noise Q is per ``dt_nominal`` step and scaled by ``dt / dt_nominal``; a step of
  dt = 0 (two measurements at one stamp) does no time update.
* The prior density in the importance weight (eq. 12), ``importance_prior`` in the model file:
  ``predictive`` (default) is the particle's own SR-UKF prediction ``N(x; x^-, S^- S^-^T)``;
  ``transition`` is eq. 12 as printed, ``N(x; f(x_prev, u), Q)``, with the particle's state
  propagated since its last measurement and the Q accumulated over that interval. Each
  particle carries a covariance S (the mode estimate of eq. 20 adds ``S S^T``), so its prior
  is N(x^-, P^-), not a point moved by f: with ``transition`` the proposal N(x^+, P^+) is far
  wider than a prior of spread Q whenever Q << P, the weights collapse onto one particle at
  every fix and the track degrades (base turn, matched noise: north RMSE 10.6 m against 2.1 m
  for the SR-UKF over the first 60 s, 3.6 m with ``predictive``). On a linear-Gaussian model
  ``predictive`` makes the weight exactly the particle's marginal likelihood N(y; y^-, P_yy)
  (a Gaussian-sum particle filter); ``transition`` is kept for the ablation.
  With ``predictive`` each particle is a Gaussian component, so replacing its mean by a draw
  from N(x^+, P^+) while keeping P^+ would double its covariance (measured: the estimate then
  settles 6 % of a posterior sd away from the Kalman filter on a linear-Gaussian model instead
  of converging). The draw is therefore shrunk towards x^+ and the factor scaled so that each
  component still has the distribution N(x^+, P^+) (Liu & West's moment-preserving kernel):
  ``x = x^+ + a (x_s - x^+)``, ``S = sqrt(1 - a^2) S^+``, ``a^2 = spread_fraction``.
* Non-adaptive methods use the measurement's own variances when it carries them (e.g. a
  NavSatFix covariance), else the model's R0; adaptive ones use their own estimates, never
  below the reported variances (a receiver that says 2 m is not trusted to 0.5 m). Without
  that floor, a real GNSS height wandering by 20 m (robot_localization test1.bag) had the
  ASR-UPF gate its fixes before R could grow, and it never recovered (851 of 989 gated).
* GNSS height and barometric altitude have separate noise variances (and adaptive estimates).
* The adaptive Q and R are estimated per mode, from the mode's mixture (the prior-weighted
  innovation against the spread of all its particles' predictions; the weighted mean
  correction), and shared by its particles. DESIGN.md gives each particle its own: we ran that
  and it diverged on the base turn (R of one axis to 1e6 m^2 within 100 s), because a
  particle's own innovation also contains its offset within the cloud, so its R estimate grows
  with the cloud's spread, a larger R spreads the cloud further, and the importance weights
  favour the particles whose large R explains their errors away. With one particle per mode
  the two forms are the same.
* Only R adapts by default (``adapt_q: false`` in the model file); ``adapt_q: true`` adapts Q
  too, as the paper does. Estimating both from the same innovations is ill-posed: a slow
  drift (a velocity bias) fits either a larger Q or a larger R. Measured on the simulated base
  turn (seed 0, paper's Q0/R0): with Q adapted the adaptive SR-UKF's horizontal and azimuth
  errors drop (3.0 / 2.2 m, 0.95 deg against 5.4 / 3.6 m, 3.2 deg with R only) but its height
  error grows (3.7 m against 1.3 m), and the ASR-UPF-100 loses the track: Q falls to its floor,
  R rises to its ceiling, the particles agree with each other to 0.2 m while 50-90 m off
  (RMSE 10 / 26 / 40 m). The core tests see the same on a random walk (R 100-1500x, Q 1e-4x
  the truth). With R only, R is recovered (test_asr_upf) and nothing diverges.
* Q and R start adapting after ``adapt_after`` measurement updates (per noise row; model file,
  default 10 = the forgetting window 1 / (1 - b)). Before that the state error is still that
  of P0, larger than the noise, and eqs. 5 and 9 subtract that large predicted spread from one
  or two samples: both estimates hit their floors at the first fix and Q never recovered
  (found by the adaptive-R recovery test: R at 160 x its true value after 2000 fixes).
* Q adapts on the state components a measurement corrects (a fix: all; a height: d), scaled
  by the time since each was last corrected.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import asr_upf
from .linalg import chol_psd, tria
from .measurement import MeasurementModel
from .model_file import HybridModel
from .process import propagate, state_residual, weighted_state_mean
from .resampling import SCHEMES
from .sigma_points import SigmaWeights
from .sr_ukf import measurement_update, predict_measurement, time_update
from .transitions import constant_rate_matrix, guard_matrix
from .types import STATE_DIM, Measurement

MIX_TOL = 1e-12  # mixing weights below this are treated as zero


@dataclass(frozen=True)
class FilterConfig:
    particles: int = 1
    adaptive: bool = False
    sampling: bool = False
    constant_transitions: bool = False
    forgetting_factor: float = 0.9
    resample_threshold: float = 0.5
    resampling: str = "systematic"
    importance_prior: str = "predictive"  # or "transition" (the paper's eq. 12 as printed)
    adapt_after: int = 10  # measurement updates (per noise row) before Q and R adapt
    spread_fraction: float = 0.5  # share of a particle's posterior covariance moved into the cloud
    adapt_q: bool = False  # adapt Q as well as R (the paper adapts both)


@dataclass
class StepResult:
    """Per-step outputs of the engine (the estimator wraps them in an ``Estimate``)."""

    x: np.ndarray  # (4,)
    P: np.ndarray  # (4, 4)
    alpha: np.ndarray  # (M,)
    nis: float | None
    rejected: bool
    n_eff: np.ndarray  # (M,)
    resampled: tuple[int, ...]


class HybridFilter:
    """Bank of M modes x N particles, each an SR-UKF with its own noise estimates.

    Arrays: x (M, N, 4), S (M, N, 4, 4), logw (M, N) normalised log weights;
    Qm (M, 4) process variances per nominal step, Rm (M, 4) measurement variances (north,
    east, GNSS up, baro up) [m^2], shared by a mode's particles;
    alpha (M,), xq (M, 4), Pq (M, 4, 4) per-mode estimates.
    """

    def __init__(self, model: HybridModel, meas: MeasurementModel, config: FilterConfig,
                 rng: np.random.Generator, Q0: np.ndarray | None = None, R0: np.ndarray | None = None):
        self.model = model
        self.meas = meas
        self.cfg = config
        self.rng = rng
        self.w = SigmaWeights(STATE_DIM, model.alpha, model.beta, model.kappa)
        self.Q0 = model.Q0 if Q0 is None else np.asarray(Q0, float)
        self.R0 = model.R0 if R0 is None else np.asarray(R0, float)
        self.M = len(model.modes)
        self.N = config.particles
        self.n_fallback = 0
        self._resample = SCHEMES[config.resampling]
        # only the "transition" importance prior reads x_prior / q_acc: keep them off the hot path otherwise
        self._track_prior = config.sampling and config.importance_prior == "transition"

    # ------------------------------------------------------------------ state
    def initialize(self, x0: np.ndarray, P0: np.ndarray) -> None:
        """Start every mode at N(x0, P0); particles sampled from it (paper section 2.1)."""
        M, N = self.M, self.N
        S0 = chol_psd(P0)
        if N > 1:
            x, _ = asr_upf.draw_from_posterior(np.broadcast_to(x0, (M, N, 4)).copy(),
                                               np.broadcast_to(S0, (M, N, 4, 4)), self.rng)
        else:
            x = np.broadcast_to(x0, (M, N, 4)).copy()
        self.x = x
        self.S = np.broadcast_to(S0, (M, N, 4, 4)).copy()
        self.Qm = np.broadcast_to(self.Q0, (M, 4)).copy()
        self.Rm = np.broadcast_to(self.R0, (M, 4)).copy()
        self.logw = np.full((M, N), -np.log(N))
        self.x_prior = self.x.copy()  # particle states propagated since their last measurement
        self.q_acc = np.zeros((M, N, 4))
        self.t_unobserved = np.zeros(4)  # s since each state component was last corrected
        self.k_R = np.zeros(4)  # adaptive updates done per noise row
        self.k_Q = 0
        self.n_meas = np.zeros(4)  # measurement updates done per noise row
        self.alpha = np.zeros(M)
        self.alpha[self.model.initial_mode] = 1.0
        self.was_active = self.alpha > 0
        self.xq = np.broadcast_to(x0, (M, 4)).copy()
        self.Pq = np.broadcast_to(P0, (M, 4, 4)).copy()

    # ------------------------------------------------------------------ step
    def step(self, u: np.ndarray, dt: float, y: Measurement | None, gate: float | None) -> StepResult:
        """One hybrid step: transitions, mixing, ASR-UPF per active mode, mode update, fusion.

        u (6,) inputs in the datum's NED axes, dt [s] >= 0, y optional measurement,
        gate optional chi-square threshold on the fused NIS.
        """
        gamma = (constant_rate_matrix(self.model.imm_rates, dt) if self.cfg.constant_transitions
                 else guard_matrix(self.model, self.xq, self.Pq))
        prior = np.maximum(gamma.T @ self.alpha, 0.0)  # (M,) eq. 22
        active = prior > self.model.mode_epsilon
        if not active.any():
            active = prior == prior.max()
        ia = np.flatnonzero(active)
        self._mix(gamma, prior, ia)
        if dt > 0:
            self._time_update(u, dt, ia)
        nis, rejected, log_lik, resampled = None, False, None, ()
        if y is not None:
            nis, rejected, log_lik, resampled = self._measurement_update(y, ia, prior, gate)
        alpha = prior.copy()
        if log_lik is not None:
            lp = np.log(np.maximum(prior[ia], 1e-300)) + log_lik
            lp = np.exp(lp - lp.max())
            alpha[ia] = (1.0 - prior[~active].sum()) * lp / lp.sum()
        self.alpha = alpha / alpha.sum()
        self.was_active = active
        self._mode_estimates(ia)
        x, P = self._fuse(ia)
        n_eff = asr_upf.effective_sample_size(self.logw)
        return StepResult(x, P, self.alpha.copy(), nis, rejected, n_eff, resampled)

    # ------------------------------------------------------------------ pieces
    def _mix(self, gamma: np.ndarray, prior: np.ndarray, ia: np.ndarray) -> None:
        """Eq. 19: particle p of mode q starts from the mixture of particle p of every mode j.

        Every mode mixes the posteriors at k-1: the loop reads a snapshot, never a mode it has
        already mixed.
        """
        mu = gamma * self.alpha[:, None]  # (M_j, M_q), unnormalised
        x_prev, S_prev, xp_prev = self.x, self.S, self.x_prior
        snapshot = False
        for q in ia:
            w = mu[:, q] * self.was_active  # modes inactive at k-1 hold stale states
            total = w.sum()
            if total <= 0:
                continue
            w /= total
            if w[q] >= 1.0 - MIX_TOL:
                continue
            if not snapshot:
                x_prev, S_prev = self.x.copy(), self.S.copy()
                xp_prev = self.x_prior.copy() if self._track_prior else None
                snapshot = True
            src = np.flatnonzero(w > MIX_TOL)
            wj = w[src] / w[src].sum()  # (J,)
            X = x_prev[src]  # (J, N, 4)
            ref = X[np.argmax(wj)]
            x0 = ref + np.einsum("j,jnk->nk", wj, state_residual(X, ref[None]))
            x0[..., 3] = np.mod(x0[..., 3], 2.0 * np.pi)
            dev = state_residual(X, x0[None]) * np.sqrt(wj)[:, None, None]  # (J, N, 4)
            Sw = S_prev[src] * np.sqrt(wj)[:, None, None, None]  # (J, N, 4, 4)
            A = np.concatenate([np.moveaxis(Sw, 0, -2).reshape(self.N, 4, -1),
                                np.moveaxis(dev, 0, -1)], axis=-1)  # (N, 4, 5 J)
            self.x[q] = x0
            self.S[q] = tria(A)
            if self._track_prior:
                xp = xp_prev[src]
                ref_p = xp[np.argmax(wj)]
                self.x_prior[q] = ref_p + np.einsum("j,jnk->nk", wj, state_residual(xp, ref_p[None]))

    def _time_update(self, u: np.ndarray, dt: float, ia: np.ndarray) -> None:
        scale = dt / self.model.dt_nominal
        turning, descending = self.model.turning[ia], self.model.descending[ia]
        qd = np.broadcast_to((self.Qm[ia] * scale)[:, None, :], self.x[ia].shape)  # (Ma, N, 4)
        sqrtQ = np.sqrt(qd)[..., None] * np.eye(4)

        def fx(X):  # (Ma, N, 9, 4)
            return propagate(X, u, dt, turning, descending)

        x, S, fb = time_update(self.x[ia], self.S[ia], sqrtQ, fx, self.w)
        self.n_fallback += fb
        self.x[ia], self.S[ia] = x, S
        if self._track_prior:
            self.x_prior[ia] = propagate(self.x_prior[ia], u, dt, turning, descending)
            self.q_acc[ia] += qd
        self.t_unobserved += dt

    def _measurement_update(self, y: Measurement, ia: np.ndarray, prior: np.ndarray, gate: float | None):
        rows = y.noise_rows  # (m,) into the 4 noise variances
        yv = self.meas.metric_value(y)  # (m,)

        def hx(X):
            return self.meas.metric(X, y)

        x_pr, S_pr = self.x[ia], self.S[ia]
        pm = predict_measurement(x_pr, S_pr, hx, self.w)
        reported = np.zeros(len(rows))  # variances the measurement itself states (0: none)
        if y.R is not None:
            given = np.asarray(y.R, float)[np.flatnonzero(y.present)]
            reported = np.where(np.isfinite(given) & (given > 0), given, 0.0)
        if self.cfg.adaptive:
            R_floor = np.maximum(self.model.r_min[rows], reported)
            R = np.broadcast_to(np.maximum(self.Rm[ia][:, None, rows], R_floor), pm.zm.shape)  # (Ma, N, m)
        else:
            R = np.broadcast_to(np.where(reported > 0, reported, self.R0[rows]), pm.zm.shape)
        wprev = np.exp(self.logw[ia])  # (Ma, N)
        nis = self._fused_nis(yv, pm, R, wprev, prior[ia])
        if gate is not None and nis > gate:
            return nis, True, None, ()
        r = yv - pm.zm  # (Ma, N, m)
        self.n_meas[rows] += 1
        warm = bool((self.n_meas[rows] > self.cfg.adapt_after).all())
        if self.cfg.adaptive and warm:
            # eq. 5 on the mode's mixture prediction: innovation of the weighted mean and the
            # spread of all particles' predictions (their own and the cloud's)
            zbar = np.einsum("qn,qnm->qm", wprev, pm.zm)
            spread = np.einsum("qn,qnm->qm", wprev, pm.spread_diag(self.w) + (pm.zm - zbar[:, None]) ** 2)
            d = asr_upf.fading_weight(self.k_R[rows] + 1, self.cfg.forgetting_factor)
            Rm = self.Rm[ia]
            Rm[:, rows] = asr_upf.adapt_R(Rm[:, rows], yv - zbar, spread, d, R_floor,
                                            np.maximum(self.model.r_max[rows], R_floor))
            self.Rm[ia] = Rm
            self.k_R[rows] += 1
            R = np.broadcast_to(Rm[:, None, rows], pm.zm.shape)
        sqrtR = np.sqrt(R)[..., None] * np.eye(len(rows))
        x_post, S_post, U, Sy, fb = measurement_update(x_pr, S_pr, pm, yv, sqrtR, self.w)
        self.n_fallback += fb
        log_lik = self._mode_log_likelihood(r, Sy, wprev)
        # A fix corrects every component (psi through its correlation with position), a height
        # only d; Q adapts on the components corrected, scaled by the time since their last fix.
        observed = np.ones(4, bool) if y.present[0] else np.array([False, False, True, False])
        observed &= self.t_unobserved > 0
        if self.cfg.adaptive and self.cfg.adapt_q and warm and observed.any():
            self.k_Q += 1
            d = float(asr_upf.fading_weight(self.k_Q, self.cfg.forgetting_factor))
            # eq. 9 (innovation-based form) on the mode's weighted mean correction
            dx = np.einsum("qn,qnk->qk", wprev, state_residual(x_post, x_pr))  # (Ma, 4)
            scale = self.model.dt_nominal / np.where(observed, self.t_unobserved, 1.0)
            Qm = self.Qm[ia]
            Q_new = asr_upf.adapt_Q(Qm, dx, d, self.model.q_min, scale)
            Qm[:, observed] = Q_new[:, observed]
            self.Qm[ia] = Qm
        self.t_unobserved[observed] = 0.0
        resampled = ()
        if self.cfg.sampling:
            xs, log_q = asr_upf.draw_from_posterior(x_post, S_post, self.rng)
            log_y = asr_upf.log_normal_diag(yv - hx(xs), R)
            if self.cfg.importance_prior == "transition":
                log_f = asr_upf.log_transition(xs, self.x_prior[ia], np.maximum(self.q_acc[ia], 1e-12))
            else:
                log_f = asr_upf.log_predictive(xs, x_pr, S_pr)
            self.logw[ia] = asr_upf.normalise_log_weights(self.logw[ia] + log_y + log_f - log_q)
            if self.cfg.importance_prior == "transition":
                x_post = xs  # the particle becomes its sample (a point, the textbook UPF)
            else:
                x_post, S_post = asr_upf.shrink_towards_posterior(xs, x_post, S_post,
                                                                  self.cfg.spread_fraction)
        self.x[ia], self.S[ia] = x_post, S_post
        if self._track_prior:
            self.x_prior[ia] = x_post
            self.q_acc[ia] = 0.0
        if self.cfg.sampling:
            resampled = self._maybe_resample(ia)
        return nis, False, log_lik, resampled

    def _fused_nis(self, yv, pm, R, wprev, prior_active) -> float:
        """NIS of the measurement against the mixture of all particles' predictions.

        Uses the noise before this step's adaptation, so an outlier cannot open its own gate.
        """
        wt = wprev * (prior_active / prior_active.sum())[:, None]  # (Ma, N), sums to 1
        r = yv - pm.zm  # (Ma, N, m)
        rbar = np.einsum("qn,qnm->m", wt, r)
        dr = r - rbar
        Pyy = np.einsum("qn,qnij->ij", wt, pm.innovation_cov(R, self.w) + dr[..., :, None] * dr[..., None, :])
        return float(rbar @ np.linalg.solve(Pyy, rbar))

    def _mode_log_likelihood(self, r: np.ndarray, Sy: np.ndarray, wprev: np.ndarray) -> np.ndarray:
        """Eqs. 21-23: Lambda_q = N(rbar_q; 0, P_y,q) over the particles' prior weights: (Ma,)."""
        rbar = np.einsum("qn,qnm->qm", wprev, r)
        dr = r - rbar[:, None, :]
        Pyy = np.einsum("qn,qnij->qij", wprev, Sy @ np.swapaxes(Sy, -1, -2)
                        + dr[..., :, None] * dr[..., None, :])
        sign, logdet = np.linalg.slogdet(Pyy)
        maha = np.einsum("qi,qi->q", rbar, np.linalg.solve(Pyy, rbar[..., None])[..., 0])
        return -0.5 * (maha + logdet + r.shape[-1] * asr_upf.LOG_2PI)

    def _maybe_resample(self, ia: np.ndarray) -> tuple[int, ...]:
        n_eff = asr_upf.effective_sample_size(self.logw[ia])
        done = []
        for q, ne in zip(ia, n_eff, strict=True):
            if ne >= self.cfg.resample_threshold * self.N:
                continue
            idx = self._resample(np.exp(self.logw[q]), self.rng)
            for arr in (self.x, self.S, self.x_prior, self.q_acc) if self._track_prior else (self.x, self.S):
                arr[q] = arr[q][idx]
            self.logw[q] = -np.log(self.N)
            done.append(int(q))
        return tuple(done)

    def _mode_estimates(self, ia: np.ndarray) -> None:
        """Eq. 20: xhat_q = sum w x, P_q = sum w ((x - xhat)(x - xhat)^T + S S^T)."""
        w = np.exp(self.logw[ia])  # (Ma, N)
        x = self.x[ia]
        xq = weighted_state_mean(x, w, axis=1)
        dev = state_residual(x, xq[:, None, :])
        SS = self.S[ia] @ np.swapaxes(self.S[ia], -1, -2)
        self.xq[ia] = xq
        self.Pq[ia] = np.einsum("qn,qnij->qij", w, SS + dev[..., :, None] * dev[..., None, :])

    def _fuse(self, ia: np.ndarray):
        """Eq. 25 over the active modes (weights renormalised)."""
        a = self.alpha[ia] / self.alpha[ia].sum()
        xq = self.xq[ia]
        ref = xq[np.argmax(a)]
        x = ref + a @ state_residual(xq, ref[None])
        x[3] = np.mod(x[3], 2.0 * np.pi)
        dev = state_residual(xq, x[None])
        P = np.einsum("q,qij->ij", a, self.Pq[ia] + dev[:, :, None] * dev[:, None, :])
        return x, 0.5 * (P + P.T)
