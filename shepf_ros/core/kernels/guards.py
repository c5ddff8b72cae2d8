"""The guards' firing probabilities (``guard_probabilities``): ``transitions._fire_probability``
over every guard of a group, with its normal CDFs, compiled.

A guard reads at most two rows of ``L f - mu``. One row: ``Phi(z / sd)``. Two rows: the
bivariate normal CDF by Plackett's identity in the angle form (the first branch of Genz 2004,
"Numerical computation of rectangular bivariate and trivariate normal and t probabilities",
Statistics and Computing 14),

    P(X <= h, Y <= k; rho) = Phi(h) Phi(k)
        + 1 / (2 pi) int_0^{asin rho} exp(-(h^2 + k^2 - 2 h k sin t) / (2 cos^2 t)) dt,

by Gauss-Legendre quadrature on ``GL_POINTS`` nodes; the integrand is smooth while ``|rho| <
RHO_MAX`` (double precision there). A guard with more rows, or a correlation at or beyond
``RHO_MAX``, gets NaN: the caller computes those with the numpy reference
(``transitions.normal_cdf``: Owen's T, scipy's QMC).
"""
from __future__ import annotations

import math

import numpy as np

from .compilation import jit, signature

GL_POINTS = 20
GL_X, GL_W = np.polynomial.legendre.leggauss(GL_POINTS)  # (GL_POINTS,) nodes on [-1, 1], weights
RHO_MAX = 0.925  # |rho| from here on: left to the numpy reference
_SQRT1_2 = 1.0 / math.sqrt(2.0)


@jit
def _ndtr(x):
    return 0.5 * math.erfc(-x * _SQRT1_2)


@jit
def _bvn_cdf(h, k, rho):
    """P(X <= h, Y <= k) of standard normals with correlation |rho| < RHO_MAX."""
    half = 0.5 * math.asin(rho)  # the integral's upper limit / 2
    s = 0.0
    hk, hs = h * k, 0.5 * (h * h + k * k)
    for i in range(GL_POINTS):
        sn = math.sin(half * (1.0 + GL_X[i]))
        s += GL_W[i] * math.exp((sn * hk - hs) / (1.0 - sn * sn))
    p = _ndtr(h) * _ndtr(k) + s * half / (2.0 * math.pi)
    return min(max(p, 0.0), 1.0)


@signature("void(i8[::1], f8[:, ::1], f8[:, :, ::1], i8[::1], i8[::1], f8[:, :, ::1], f8[:, ::1], "
           "f8[:, :, ::1], b1[:, ::1], f8[::1], f8[::1], f8[:, ::1])")
def guard_probabilities(src, f, Cf, g_src, g_rows, g_L, g_mu, g_Sigma, g_angle, g_a, g_b, p):
    """Firing probability per nominal step p (B, G) of the G guards for filters in modes src
    (B,) with features f (B, 6) [FEATURES' units] and their covariance Cf (B, 6, 6):
    ``clip(a + b Phi(L f - mu; Sigma + L Cf L^T), 0, 1)`` where guard g leaves ``src[b]``, 0 where
    it does not, NaN where the numpy reference must decide (see the module).

    A guard g: g_src (G,), g_rows (G,) its rows r <= 2 (more: NaN), g_L (G, 2, 6), g_mu (G, 2),
    g_Sigma (G, 2, 2), g_angle (G, 2) rows wrapped to (-180, 180] deg, g_a, g_b (G,); rows
    beyond r are unread."""
    B, G = p.shape
    z = np.empty(2)
    C = np.empty((2, 2))
    LC = np.empty((2, 6))
    for b in range(B):
        for g in range(G):
            p[b, g] = 0.0
            if g_src[g] != src[b]:
                continue
            r = g_rows[g]
            if r > 2:
                p[b, g] = np.nan
                continue
            for i in range(r):
                zi = -g_mu[g, i]
                for j in range(6):
                    zi += g_L[g, i, j] * f[b, j]
                if g_angle[g, i]:
                    zi = 180.0 - ((180.0 - zi) % 360.0)
                z[i] = zi
                for j in range(6):
                    acc = 0.0
                    for m in range(6):
                        acc += g_L[g, i, m] * Cf[b, m, j]
                    LC[i, j] = acc
            for i in range(r):
                for j in range(r):
                    acc = g_Sigma[g, i, j]
                    for m in range(6):
                        acc += LC[i, m] * g_L[g, j, m]
                    C[i, j] = acc
            if r == 1:
                cdf = _ndtr(z[0] / math.sqrt(C[0, 0]))
            else:
                s0, s1 = math.sqrt(C[0, 0]), math.sqrt(C[1, 1])
                rho = C[0, 1] / (s0 * s1)
                if not abs(rho) < RHO_MAX:
                    p[b, g] = np.nan
                    continue
                cdf = _bvn_cdf(z[0] / s0, z[1] / s1, rho)
            p[b, g] = min(max(g_a[g] + g_b[g] * cdf, 0.0), 1.0)
