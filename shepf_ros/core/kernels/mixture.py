"""The moments of the bank's Gaussian mixture (``mixture_moments``)."""
from __future__ import annotations

import numpy as np

from .angles import _wrap_2pi, _wrap_pi
from .compilation import jit, signature


@jit
def _angle_mean(X, W, k_psi, m):
    """StateLayout.mean over the points X (P, n) with weights W (P,) -> m (n,)."""
    P, n = X.shape
    for j in range(n):
        m[j] = 0.0
    for i in range(1, P):
        wi = W[i]
        for j in range(n):
            m[j] += wi * (X[i, j] - X[0, j])
    a = 0.0
    for i in range(1, P):
        a += W[i] * _wrap_pi(X[i, k_psi] - X[0, k_psi])
    m[k_psi] = a
    for j in range(n):
        m[j] += X[0, j]
    m[k_psi] = _wrap_2pi(m[k_psi])


@signature("void(f8[:, ::1], f8[:, :, ::1], f8[::1], i8, f8[::1], f8[:, ::1])")
def mixture_moments(x, S, w, k_psi, m, P):
    """bank.mixture_moments: mean m (n,) and covariance P (n, n) of sum_b w_b N(x_b, S_b S_b^T)."""
    B, n = x.shape
    _angle_mean(x, w, k_psi, m)
    dev = np.empty(n)
    for i in range(n):
        for j in range(n):
            P[i, j] = 0.0
    for b in range(B):
        for j in range(n):
            d = x[b, j] - m[j]
            if j == k_psi:
                d = _wrap_pi(d)
            dev[j] = d
        wb = w[b]
        for i in range(n):
            for j in range(i + 1):
                s = dev[i] * dev[j]
                for k in range(j + 1):
                    s += S[b, i, k] * S[b, j, k]
                P[i, j] += wb * s
    for i in range(n):
        for j in range(i):
            P[j, i] = P[i, j]
