"""Pieces of the adaptive square-root unscented particle filter (paper eqs. 5-13, DESIGN.md 4).

Pure functions on batched arrays with leading shape ``B`` (modes x particles). The adaptive
noise estimates are kept diagonal (as the paper's ``diag(diag(.))``) and are computed on the
variances directly: the diagonal of the Sage-Husa update, floored.
"""
from __future__ import annotations

import numpy as np

from .process import state_residual, wrap_pi

LOG_2PI = float(np.log(2.0 * np.pi))


def fading_weight(k: np.ndarray | int, b: float) -> np.ndarray:
    """``d_k = (1 - b) / (1 - b^(k+1))`` (eq. 6); k >= 1 counts the adaptive updates."""
    return (1.0 - b) / (1.0 - b ** (np.asarray(k, float) + 1.0))


def adapt_R(R: np.ndarray, r: np.ndarray, spread: np.ndarray, d: np.ndarray, floor: np.ndarray,
            ceiling: np.ndarray) -> np.ndarray:
    """Measurement noise variances (eq. 5, diagonal): ``(1-d) R + d (r^2 - sum Wc dy^2)``.

    R, r (innovation ``y - yhat^-``), spread (sigma-point spread without R): (B, m);
    d, floor, ceiling: (m,). Returns (B, m), clipped to [floor, ceiling]. The ceiling stops the
    known run-away of joint Q/R adaptation: a slow drift (e.g. a velocity bias) inflates the
    innovations, a larger R shrinks the corrections, the drift grows (seen: baro R to 1e4 m^2).
    """
    return np.clip((1.0 - d) * R + d * (r * r - spread), floor, ceiling)


def adapt_Q(Q: np.ndarray, dx: np.ndarray, d: float, floor: np.ndarray,
            scale: float | np.ndarray) -> np.ndarray:
    """Process noise variances per nominal step: ``(1-d) Q + d scale dx^2`` (diagonal).

    dx = x^+ - x^- (B, n) is the correction ``K r``; ``scale = dt_nominal / (time since the
    component was last corrected)`` (scalar or (n,)) turns the correction accumulated over that
    interval into a per-step variance. Floored.

    This is the innovation-based estimate of Mohamed & Schwarz (1999), ``Q = K C_r K^T``, with
    the paper's exponential weights. The paper's eq. 9 subtracts ``U U^T`` inside the bracket:
    since ``E[dx dx^T] = U U^T`` for a consistent filter, that form decays to the floor whatever
    the true noise (observed: Q at its floor within ten fixes); adding back Q_{k-1} (the
    Sage-Husa form) removes the decay but leaves a random walk with no restoring force, which
    the core tests saw collapse to 3e-4 of the true Q and then drive R to 150x its true value.
    ``K C_r K^T`` is positive, mean-reverting, and equals Q when Q << R (where K^2 R ~ Q);
    when Q >> R it overestimates Q by about R, the safe side.
    """
    return np.maximum((1.0 - d) * Q + d * scale * dx * dx, floor)


def log_normal_diag(r: np.ndarray, var: np.ndarray) -> np.ndarray:
    """log N(r; 0, diag(var)) summed over the last axis: (B, k) -> (B,)."""
    return -0.5 * np.sum(r * r / var + np.log(var) + LOG_2PI, axis=-1)


def draw_from_posterior(x: np.ndarray, S: np.ndarray, rng: np.random.Generator):
    """Importance sampling from N(x, S S^T): x (B, n), S (B, n, n).

    Returns ``(samples (B, n), log q (B,))`` with psi wrapped to [0, 2 pi).
    """
    eps = rng.standard_normal(x.shape)
    xs = x + np.einsum("...ij,...j->...i", S, eps)
    xs[..., 3] = np.mod(xs[..., 3], 2.0 * np.pi)
    log_det = np.sum(np.log(np.abs(np.diagonal(S, axis1=-2, axis2=-1))), axis=-1)
    log_q = -0.5 * np.sum(eps * eps, axis=-1) - log_det - 0.5 * x.shape[-1] * LOG_2PI
    return xs, log_q


def shrink_towards_posterior(xs: np.ndarray, x: np.ndarray, S: np.ndarray, spread_fraction: float):
    """Moment-preserving shrinkage of draws xs ~ N(x, S S^T) (Liu & West 2001).

    Returns ``(x + a (xs - x), sqrt(1 - a^2) S)`` with ``a^2 = spread_fraction`` in (0, 1]:
    over the draws, the Gaussian component N(new mean, new S new S^T) still has the
    distribution N(x, S S^T). xs, x: (B, n), S: (B, n, n).
    """
    a = np.sqrt(spread_fraction)
    shrunk = x + a * state_residual(xs, x)
    shrunk[..., 3] = np.mod(shrunk[..., 3], 2.0 * np.pi)
    return shrunk, np.sqrt(1.0 - spread_fraction) * S


def log_transition(xs: np.ndarray, x_prior: np.ndarray, q: np.ndarray) -> np.ndarray:
    """log N(xs; f(x_prev, u), diag(q)) with the azimuth residual wrapped: (B, n) -> (B,)."""
    r = xs - x_prior
    r[..., 3] = wrap_pi(r[..., 3])
    return log_normal_diag(r, q)


def log_predictive(xs: np.ndarray, x_pred: np.ndarray, S_pred: np.ndarray) -> np.ndarray:
    """log N(xs; x^-, S^- S^-^T), azimuth residual wrapped.

    xs, x_pred: (B, n), S_pred: (B, n, n) -> (B,).
    """
    r = xs - x_pred
    r[..., 3] = wrap_pi(r[..., 3])
    z = np.linalg.solve(S_pred, r[..., None])[..., 0]
    log_det = np.sum(np.log(np.abs(np.diagonal(S_pred, axis1=-2, axis2=-1))), axis=-1)
    return -0.5 * np.sum(z * z, axis=-1) - log_det - 0.5 * xs.shape[-1] * LOG_2PI


def normalise_log_weights(logw: np.ndarray) -> np.ndarray:
    """Normalise log weights along the last axis (log-sum-exp)."""
    m = logw.max(axis=-1, keepdims=True)
    return logw - (m + np.log(np.sum(np.exp(logw - m), axis=-1, keepdims=True)))


def effective_sample_size(logw: np.ndarray) -> np.ndarray:
    """``N_eff = 1 / sum w^2`` (eq. 13) of normalised log weights (..., N) -> (...)."""
    return 1.0 / np.sum(np.exp(2.0 * logw), axis=-1)
