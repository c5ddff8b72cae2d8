"""Square-root unscented Kalman filter steps (van der Merwe & Wan 2001; paper Appendix A),
batched: every array has a leading batch shape ``B`` (e.g. modes x particles) and no Python
loop runs over it.

Square-root factors are lower triangular (``P = S S^T``). The measurement update redraws
sigma points from the predicted mean and factor (as FilterPy's UKF does), so a time update
and a measurement update can be applied separately, at unequal intervals.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .linalg import cholupdate, tria
from .process import state_residual, weighted_state_mean
from .sigma_points import SigmaWeights, sigma_points


def _weighted_factor(D: np.ndarray, sqrt_noise: np.ndarray, w: SigmaWeights) -> tuple[np.ndarray, int]:
    """Factor of ``sum_i Wc_i D_i D_i^T + N N^T``.

    D: (B, 2n+1, k) deviations from the mean, sqrt_noise: (B, k, k) -> (B, k, k), fallbacks.
    QR of the points 1..2n with the noise factor, then a rank-1 update (or downdate when
    W0c < 0) with the zeroth point.
    """
    Wc = w.Wc
    A = np.concatenate([np.swapaxes(np.sqrt(Wc[1:])[:, None] * D[..., 1:, :], -1, -2), sqrt_noise], axis=-1)
    S = tria(A)
    return cholupdate(S, np.sqrt(abs(Wc[0])) * D[..., 0, :], np.sign(Wc[0]))


def time_update(x: np.ndarray, S: np.ndarray, sqrtQ: np.ndarray, fx: Callable, w: SigmaWeights):
    """Predict: x (B, n), S (B, n, n), sqrtQ (B, n, n), fx maps (B, 2n+1, n) -> (B, 2n+1, n).

    Returns ``(x_pred (B, n), S_pred (B, n, n), n_fallback)``.
    """
    X = fx(sigma_points(x, S, w.gamma))
    xm = weighted_state_mean(X, w.Wm, axis=-2)
    D = state_residual(X, xm[..., None, :])
    S_pred, n_fb = _weighted_factor(D, sqrtQ, w)
    return xm, S_pred, n_fb


@dataclass
class PredictedMeasurement:
    """Predicted measurement statistics of a batch of filters (B leading dims, m rows).

    zm (B, m) mean, Dz (B, 2n+1, m) measurement deviations, Dx (B, 2n+1, n) state deviations,
    Pzz (B, m) diagonal of the sigma-point spread (without R) used by the adaptive R.
    """

    zm: np.ndarray
    Dz: np.ndarray
    Dx: np.ndarray

    def spread_diag(self, w: SigmaWeights) -> np.ndarray:
        return np.einsum("k,...km->...m", w.Wc, self.Dz * self.Dz)

    def innovation_cov(self, R_diag: np.ndarray, w: SigmaWeights) -> np.ndarray:
        """Full innovation covariance (B, m, m) with diagonal R (B, m)."""
        P = np.einsum("k,...ki,...kj->...ij", w.Wc, self.Dz, self.Dz)
        idx = np.arange(R_diag.shape[-1])
        P[..., idx, idx] += R_diag
        return P


def predict_measurement(x: np.ndarray, S: np.ndarray, hx: Callable, w: SigmaWeights) -> PredictedMeasurement:
    """Sigma points of the prior (x (B, n), S (B, n, n)) through hx: (B, 2n+1, n) -> (B, 2n+1, m)."""
    X = sigma_points(x, S, w.gamma)
    Z = hx(X)
    zm = np.einsum("k,...km->...m", w.Wm, Z)
    return PredictedMeasurement(zm, Z - zm[..., None, :], state_residual(X, x[..., None, :]))


def measurement_update(x: np.ndarray, S: np.ndarray, pm: PredictedMeasurement, y: np.ndarray,
                       sqrtR: np.ndarray, w: SigmaWeights):
    """Correct x (B, n), S (B, n, n) with the measurement y (m,) or (B, m); sqrtR (B, m, m).

    Gain ``K = P_xy (S_y S_y^T)^-1`` by two triangular solves, ``U = K S_y``, the posterior
    factor by successive rank-1 downdates with the columns of U.
    Returns ``(x_post, S_post, U (B, n, m), S_y (B, m, m), n_fallback)``.
    """
    Sy, n_fb = _weighted_factor(pm.Dz, sqrtR, w)
    Pxy = np.einsum("k,...ki,...kj->...ij", w.Wc, pm.Dx, pm.Dz)  # (B, n, m)
    # K^T = Sy^-T Sy^-1 Pxy^T
    KT = np.linalg.solve(np.swapaxes(Sy, -1, -2), np.linalg.solve(Sy, np.swapaxes(Pxy, -1, -2)))
    K = np.swapaxes(KT, -1, -2)
    x_post = x + np.einsum("...nm,...m->...n", K, y - pm.zm)
    x_post[..., 3] = np.mod(x_post[..., 3], 2.0 * np.pi)
    U = K @ Sy
    S_post = S
    for j in range(U.shape[-1]):
        S_post, f = cholupdate(S_post, U[..., :, j], -1.0)
        n_fb += f
    return x_post, S_post, U, Sy, n_fb
