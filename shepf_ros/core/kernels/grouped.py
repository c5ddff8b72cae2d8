"""The moments of groups of a bank's filters (``group_moments``, ``cross_moments``): the bank's
mixture (one group, ``bank.mixture_moments``) and the smoother's record of a particle step
(``smoother_forward.group_moments`` / ``smoother_forward.weighted_sum``), with the covariances
taken from the filters' factors, so that no (C, n, n) array of terms is formed.
"""
from __future__ import annotations

from .angles import _wrap_2pi, _wrap_pi
from .compilation import signature


@signature("void(f8[:, ::1], f8[:, :, ::1], f8[::1], i8[::1], i8[::1], i8, f8[:, ::1], f8[:, :, ::1], "
           "f8[:, ::1])")
def group_moments(x, S, wn, group, first, k_psi, mean, cov, dev):
    """Moments of the mixtures ``sum_{c in g} wn_c N(x_c, S_c S_c^T)`` of each group g.

    x (C, n), S (C, n, n) lower factors, wn (C,) the weights normalised within each group,
    group (C,) in [0, G), first (G,) the index of a group's first component (-1: no component)
    -> mean (G, n), cov (G, n, n) (zero for a group without a component) and dev (C, n) each
    component's deviation from its group's mean. The angle ``k_psi`` is averaged as wrapped
    offsets from the group's first component (StateLayout.mean), the mean wrapped to [0, 2 pi),
    the deviations to [-pi, pi)."""
    C, n = x.shape
    G = first.shape[0]
    for g in range(G):
        for j in range(n):
            mean[g, j] = 0.0
            for i in range(n):
                cov[g, i, j] = 0.0
    for c in range(C):  # sum of the weighted offsets from the group's first component
        g = group[c]
        f = first[g]
        for j in range(n):
            d = x[c, j] - x[f, j]
            if j == k_psi:
                d = _wrap_pi(d)
            mean[g, j] += wn[c] * d
    for g in range(G):
        f = first[g]
        if f < 0:
            continue
        for j in range(n):
            mean[g, j] += x[f, j]
        mean[g, k_psi] = _wrap_2pi(mean[g, k_psi])
    for c in range(C):
        g = group[c]
        for j in range(n):
            d = x[c, j] - mean[g, j]
            if j == k_psi:
                d = _wrap_pi(d)
            dev[c, j] = d
        w = wn[c]
        for i in range(n):
            for j in range(i + 1):
                s = dev[c, i] * dev[c, j]
                for k in range(j + 1):  # (S S^T)_ij of a lower factor
                    s += S[c, i, k] * S[c, j, k]
                cov[g, i, j] += w * s
    for g in range(G):
        for i in range(n):
            for j in range(i):
                cov[g, j, i] = cov[g, i, j]


@signature("void(f8[:, :, ::1], f8[:, ::1], f8[:, ::1], f8[::1], i8[::1], f8[:, :, ::1])")
def cross_moments(Cx, a, b, wn, group, out):
    """``sum_{c in g} wn_c (Cx_c + a_c b_c^T)`` (G, n, n) of Cx (C, n, n), a, b (C, n), wn (C,)
    over the groups ``group`` (C,) in [0, G) (smoother_forward.weighted_sum)."""
    C, n = a.shape
    G = out.shape[0]
    for g in range(G):
        for i in range(n):
            for j in range(n):
                out[g, i, j] = 0.0
    for c in range(C):
        g = group[c]
        w = wn[c]
        for i in range(n):
            for j in range(n):
                out[g, i, j] += w * (Cx[c, i, j] + a[c, i] * b[c, j])
