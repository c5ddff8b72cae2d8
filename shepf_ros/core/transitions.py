"""Mode transition matrices: state-dependent guards (paper eqs. 14-17) and constant rates (IMM).

``gamma[i, j]`` is the probability of switching from mode i at step k-1 to mode j at step k;
rows sum to one. The guard probabilities are per filter step (as in the paper, whose step is
0.1 s); a guard's probability rises from 0 to ``a + b`` as the state crosses it.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm
from scipy.special import ndtr, owens_t
from scipy.stats import multivariate_normal

from .model_file import HybridModel

DEG_STATE = np.diag([1.0, 1.0, 1.0, 180.0 / np.pi])  # state (n, e, d, psi rad) -> guard units


def wrap_deg(a: np.ndarray) -> np.ndarray:
    """Wrap angles [deg] to (-180, 180]."""
    return 180.0 - np.mod(180.0 - a, 360.0)


def bivariate_normal_cdf(h: float, k: float, rho: float) -> float:
    """P(X <= h, Y <= k) for standard normals with correlation rho (Owen's T form)."""
    if abs(rho) >= 1.0 - 1e-12:
        return float(ndtr(min(h, k)) if rho > 0 else max(0.0, ndtr(h) - ndtr(-k)))
    s = np.sqrt(1.0 - rho * rho)
    if h == 0.0 and k == 0.0:
        return 0.25 + np.arcsin(rho) / (2.0 * np.pi)
    if h == 0.0:
        h = 1e-300 if k > 0 else -1e-300
    if k == 0.0:
        k = 1e-300 if h > 0 else -1e-300
    ah = (k - rho * h) / (h * s)
    ak = (h - rho * k) / (k * s)
    delta = 0.0 if h * k > 0 or (h * k == 0 and h + k >= 0) else 0.5
    return float(0.5 * (ndtr(h) + ndtr(k)) - owens_t(h, ah) - owens_t(k, ak) - delta)


def normal_cdf(z: np.ndarray, C: np.ndarray) -> float:
    """``P(Z <= z)`` for ``Z ~ N(0, C)``; z: (r,), C: (r, r)."""
    sd = np.sqrt(np.diag(C))
    u = z / sd
    if z.size == 1:
        return float(ndtr(u[0]))
    corr = C / np.outer(sd, sd)
    if np.allclose(corr, np.eye(z.size), atol=1e-12):
        return float(np.prod(ndtr(u)))
    if z.size == 2:
        return bivariate_normal_cdf(u[0], u[1], corr[0, 1])
    # scipy integrates by randomised quasi-Monte Carlo: a fixed generator keeps it repeatable
    return float(multivariate_normal(mean=np.zeros(z.size), cov=C).cdf(z, rng=np.random.default_rng(0)))


def guard_matrix(model: HybridModel, x_modes: np.ndarray, P_modes: np.ndarray) -> np.ndarray:
    """State-dependent transition matrix (M, M) from each mode's estimate at k-1.

    x_modes: (M, 4) mode means, P_modes: (M, 4, 4) mode covariances (psi in rad).
    ``gamma_ij = a + b Phi(L x_i - mu; Sigma + L P_i L^T)``; ``gamma_ii = 1 - sum_j gamma_ij``,
    clipped to [0, 1], row renormalised. Modes without guards keep their mode (identity row).
    """
    M = len(model.modes)
    gamma = np.zeros((M, M))
    for g in model.guards:
        xg = DEG_STATE @ x_modes[g.src]
        Pg = DEG_STATE @ P_modes[g.src] @ DEG_STATE
        z = g.L @ xg - g.mu
        z = np.where(g.angle_rows, wrap_deg(z), z)
        gamma[g.src, g.dst] = g.a + g.b * normal_cdf(z, g.Sigma + g.L @ Pg @ g.L.T)
    stay = np.clip(1.0 - gamma.sum(axis=1), 0.0, 1.0)
    gamma[np.diag_indices(M)] = stay
    return gamma / gamma.sum(axis=1, keepdims=True)


def constant_rate_matrix(rates: np.ndarray, dt: float) -> np.ndarray:
    """IMM transition matrix over dt [s] from a generator of rates [1/s]: ``expm(G dt)``."""
    gamma = np.clip(expm(rates * dt), 0.0, 1.0)
    return gamma / gamma.sum(axis=1, keepdims=True)
