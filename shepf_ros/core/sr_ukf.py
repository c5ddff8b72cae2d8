"""Square-root unscented Kalman filter steps (van der Merwe & Wan 2001; paper Appendix A), batched
and pure: every array has a leading batch shape ``B`` (e.g. modes x particles), no Python loop
runs over it, and nothing is modified in place.

The filter never knows which state component is an angle: ``residual(X, x)`` and
``mean(X, W, axis)`` are injected (``StateLayout.residual`` / ``.mean``), as FilterPy's
``residual_x`` / ``x_mean_fn``. Square-root factors are lower triangular (``P = S S^T``). The
measurement update redraws sigma points from the predicted mean and factor, so time and
measurement updates can be applied separately, at unequal intervals.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from .linalg import cholupdate, tria
from .sigma_points import SigmaWeights, sigma_points

Residual = Callable[[np.ndarray, np.ndarray], np.ndarray]
Mean = Callable[[np.ndarray, np.ndarray, int], np.ndarray]


def weighted_factor(D: np.ndarray, sqrt_noise: np.ndarray, w: SigmaWeights) -> tuple[np.ndarray, int]:
    """Lower factor of ``sum_i Wc_i D_i D_i^T + N N^T`` and the number of PSD fallbacks.

    D: (B, 2n+1, k) deviations from the mean, sqrt_noise: (B, k, j) -> (B, k, k). One QR of the
    weighted points with the noise factor; when W0c < 0, point 0 is left out of the QR and
    applied by a rank-1 downdate (van der Merwe & Wan's form).
    """
    Wc = w.Wc
    first = 0 if Wc[0] >= 0 else 1
    A = np.concatenate([np.swapaxes(np.sqrt(Wc[first:])[:, None] * D[..., first:, :], -1, -2), sqrt_noise],
                       axis=-1)
    if first == 0:
        return tria(A), 0
    return cholupdate(tria(A), np.sqrt(-Wc[0]) * D[..., 0, :], -1.0)


def time_update(x: np.ndarray, S: np.ndarray, sqrtQ: np.ndarray, fx: Callable, w: SigmaWeights,
                residual: Residual, mean: Mean, cross: bool = False):
    """Predict: x (B, n), S (B, n, n), sqrtQ (B, n, n); fx maps (B, 2n+1, n) -> (B, 2n+1, n).

    Returns ``(x_pred (B, n), S_pred (B, n, n), n_fallback)``; with ``cross`` also the
    cross-covariance (B, n, n) of the prior and the predicted state, ``sum_i Wc_i (X_i - x)
    (f(X_i) - x_pred)^T`` (what an unscented RTS smoother needs, Saerkkae 2008).
    """
    X0 = sigma_points(x, S, w.gamma)
    X = fx(X0)
    xm = mean(X, w.Wm, -2)
    D = residual(X, xm[..., None, :])
    S_pred, n_fb = weighted_factor(D, sqrtQ, w)
    if not cross:
        return xm, S_pred, n_fb
    C = np.einsum("k,...ki,...kj->...ij", w.Wc, residual(X0, x[..., None, :]), D)
    return xm, S_pred, n_fb, C


class PredictedMeasurement(NamedTuple):
    """Predicted measurement of a batch of filters: ``zm`` (B, m) mean, ``Dz`` (B, 2n+1, m) and
    ``Dx`` (B, 2n+1, n) sigma-point deviations, ``Pzz`` (B, m, m) their spread (without R),
    ``Pxz`` (B, n, m) the cross-covariance."""

    zm: np.ndarray
    Dz: np.ndarray
    Dx: np.ndarray
    Pzz: np.ndarray
    Pxz: np.ndarray


def predict_measurement(x: np.ndarray, S: np.ndarray, hx: Callable, w: SigmaWeights,
                        residual: Residual) -> PredictedMeasurement:
    """Sigma points of x (B, n), S (B, n, n) through hx: (B, 2n+1, n) -> (B, 2n+1, m)."""
    X = sigma_points(x, S, w.gamma)
    Z = hx(X)
    zm = np.einsum("k,...km->...m", w.Wm, Z)
    Dz = Z - zm[..., None, :]
    Dx = residual(X, x[..., None, :])
    Pzz = np.einsum("k,...ki,...kj->...ij", w.Wc, Dz, Dz)
    Pxz = np.einsum("k,...ki,...kj->...ij", w.Wc, Dx, Dz)
    return PredictedMeasurement(zm, Dz, Dx, Pzz, Pxz)


def innovation_cov(pm: PredictedMeasurement, R_diag: np.ndarray) -> np.ndarray:
    """Innovation covariance (B, m, m) with diagonal noise R_diag (B, m) or (m,)."""
    P = pm.Pzz.copy()
    idx = np.arange(P.shape[-1])
    P[..., idx, idx] += R_diag
    return P


def measurement_update(x: np.ndarray, S: np.ndarray, pm: PredictedMeasurement, y: np.ndarray,
                       R_diag: np.ndarray, w: SigmaWeights, normalize: Callable):
    """Correct x (B, n), S (B, n, n) with y (m,) or (B, m) and diagonal noise R_diag (B, m).

    Gain ``K = P_xz (S_y S_y^T)^-1`` by two triangular solves. The posterior factor comes from
    the sigma points themselves (the unscented Joseph form): ``P+ = sum_i Wc_i (Dx_i - K Dz_i)
    (Dx_i - K Dz_i)^T + K R K^T``, which equals ``P- - K S_y S_y^T K^T`` and needs one QR instead
    of the m rank-1 downdates with ``U = K S_y`` of the paper's eq. A6 (same matrix, better
    conditioned, and no downdate can lose definiteness). ``normalize`` wraps angles.
    Returns ``(x_post, S_post, S_y (B, m, m), n_fallback)``.
    """
    sqrtR = np.sqrt(np.broadcast_to(R_diag, pm.zm.shape))[..., None] * np.eye(pm.zm.shape[-1])
    Sy, n_fb = weighted_factor(pm.Dz, sqrtR, w)
    KT = np.linalg.solve(np.swapaxes(Sy, -1, -2), np.linalg.solve(Sy, np.swapaxes(pm.Pxz, -1, -2)))
    K = np.swapaxes(KT, -1, -2)  # (B, n, m)
    x_post = normalize(x + np.einsum("...nm,...m->...n", K, y - pm.zm))
    D_post = pm.Dx - pm.Dz @ KT  # (B, 2n+1, n)
    S_post, f = weighted_factor(D_post, K @ sqrtR, w)
    return x_post, S_post, Sy, n_fb + f
