"""Scaled sigma points and weights (van der Merwe; paper eqs. A1-A2).

``lambda = alpha^2 (n + kappa) - n``, ``W0m = lambda / (n + lambda)``,
``W0c = W0m + 1 - alpha^2 + beta``, ``Wi = 1 / (2 (n + lambda))`` for i = 1..2n.
``W0c`` may be negative; square-root filters then apply its term by a rank-1 downdate.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SigmaWeights:
    """Weights of the 2n+1 scaled sigma points of an n-dimensional Gaussian."""

    n: int
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0

    def __post_init__(self):
        if self.n < 1:
            raise ValueError(f"sigma points: n must be >= 1, got {self.n}")
        if not self.alpha > 0:
            raise ValueError(f"sigma points: alpha must be > 0, got {self.alpha}")
        if not self.n + self.lam > 0:
            raise ValueError(f"sigma points: n + lambda must be > 0 (alpha={self.alpha}, kappa={self.kappa})")

    @property
    def lam(self) -> float:
        return self.alpha**2 * (self.n + self.kappa) - self.n

    @property
    def gamma(self) -> float:
        """Spread of the points: sqrt(n + lambda)."""
        return float(np.sqrt(self.n + self.lam))

    @property
    def Wm(self) -> np.ndarray:  # (2n+1,)
        w = np.full(2 * self.n + 1, 1.0 / (2.0 * (self.n + self.lam)))
        w[0] = self.lam / (self.n + self.lam)
        return w

    @property
    def Wc(self) -> np.ndarray:  # (2n+1,)
        w = self.Wm
        w[0] += 1.0 - self.alpha**2 + self.beta
        return w


def sigma_points(x: np.ndarray, S: np.ndarray, gamma: float) -> np.ndarray:
    """Sigma points ``x, x + gamma S[:, i], x - gamma S[:, i]``.

    x: (..., n), S: (..., n, n) lower factor  ->  (..., 2n+1, n).
    """
    cols = gamma * np.swapaxes(S, -1, -2)  # (..., n, n), row i = column i of S
    xe = x[..., None, :]
    return np.concatenate([xe, xe + cols, xe - cols], axis=-2)
