"""Batched square-root linear algebra: ``tria`` and Cholesky rank-1 update / downdate.

Convention: square-root factors are lower triangular, ``P = S S^T``. Every function works on
stacks of matrices (any leading batch shape ``...``) with no Python loop over the batch.
"""
from __future__ import annotations

import numpy as np

from . import kernels

JITTER = 1e-9  # relative jitter of the fallback factorisation


def tria(A: np.ndarray) -> np.ndarray:
    """Lower-triangular ``S`` with positive diagonal such that ``S S^T = A A^T``.

    A: (..., n, m) with m >= n  ->  S: (..., n, n). Computed by a QR decomposition of A^T.
    """
    n, m = A.shape[-2:]
    if m < n:
        A = np.concatenate([A, np.zeros(A.shape[:-1] + (n - m,))], axis=-1)
    R = np.linalg.qr(np.swapaxes(A, -1, -2), mode="r")  # (..., n, n) upper, A A^T = R^T R
    S = np.swapaxes(R, -1, -2)
    sign = np.sign(np.diagonal(S, axis1=-2, axis2=-1))  # (..., n)
    sign[sign == 0] = 1.0
    return S * sign[..., None, :]


def chol_psd(P: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of a symmetric matrix that may be only semi-definite.

    Symmetrises, clips eigenvalues below a relative jitter and factorises; used as the
    fallback of a failed downdate and for mixed covariances. P: (..., n, n) -> (..., n, n).
    """
    P = 0.5 * (P + np.swapaxes(P, -1, -2))
    w, V = np.linalg.eigh(P)
    scale = np.maximum(np.abs(w).max(axis=-1, keepdims=True), 1e-300)
    w = np.maximum(w, JITTER * scale)
    return tria(V * np.sqrt(w)[..., None, :])


def cholupdate(S: np.ndarray, v: np.ndarray, sign: float | np.ndarray = 1.0) -> tuple[np.ndarray, int]:
    """Rank-1 update (sign +1) or downdate (sign -1) of lower factors: ``S' S'^T = S S^T + sign v v^T``.

    S: (..., n, n) lower, v: (..., n), sign: scalar or (...) of +-1.
    Returns ``(S', n_fallback)``. A downdate that would lose positive definiteness is not
    returned as NaN: that matrix is refactorised from the full covariance with a small jitter
    (``chol_psd``) and counted in ``n_fallback``.
    """
    S0 = np.asarray(S, float)
    v0 = np.asarray(v, float)
    S = S0.copy()
    v = np.broadcast_to(v0, S.shape[:-1]).copy()
    sign = np.broadcast_to(np.asarray(sign, float), S.shape[:-2])
    n = S.shape[-1]
    failed = np.zeros(S.shape[:-2], bool)
    if kernels.enabled() and S.ndim >= 3:  # the compiled loop over the batch
        ok = np.empty(failed.size, bool)
        kernels.cholupdate(S.reshape(-1, n, n), v.reshape(-1, n), np.array(sign, float).reshape(-1), ok)
        failed = ~ok.reshape(failed.shape)
        return _fallback(S, S0, v0, sign, failed)
    for k in range(n):
        skk = S[..., k, k]
        r2 = skk * skk + sign * v[..., k] ** 2
        bad = ~(r2 > 0) | ~(skk != 0)
        failed |= bad
        r = np.sqrt(np.where(bad, 1.0, r2))
        skk_safe = np.where(bad, 1.0, skk)
        c = r / skk_safe
        s = v[..., k] / skk_safe
        S[..., k, k] = r
        if k + 1 < n:
            col = (S[..., k + 1 :, k] + (sign * s)[..., None] * v[..., k + 1 :]) / c[..., None]
            v[..., k + 1 :] = c[..., None] * v[..., k + 1 :] - s[..., None] * col
            S[..., k + 1 :, k] = col
    failed |= ~np.isfinite(S).all(axis=(-2, -1))
    return _fallback(S, S0, v0, sign, failed)


def _fallback(S, S0, v0, sign, failed):
    """Refactorise the failed factors of a rank-1 update from the full covariance."""
    n_fallback = int(failed.sum())
    if n_fallback:
        Sf = S0[failed]  # (F, n, n)
        vf = np.broadcast_to(v0, S.shape[:-1])[failed]  # (F, n)
        Pf = Sf @ np.swapaxes(Sf, -1, -2) + sign[failed][:, None, None] * vf[:, :, None] * vf[:, None, :]
        S[failed] = chol_psd(Pf)
    return S, n_fallback
