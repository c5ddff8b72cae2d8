"""Square-root factors in the kernels: Householder QR of a tile, the lower factor of a lane
and its rank-1 update / downdate (also batched: ``cholupdate``).

A filter whose factor cannot be formed (a downdate or Cholesky that loses definiteness, a
non-finite result) is flagged in ``ok``; the caller recomputes those filters with the numpy
reference, so fallbacks (``linalg.chol_psd``) and their counts are the reference's own.
"""
from __future__ import annotations

import math

import numpy as np

from .compilation import jit, signature
from .constants import TILE


@jit
def _qr_tile(M, nrows, n, ndense):
    """Householder QR of the tile M (rows, n, TILE) over its first nrows rows, in place.

    Rows from ``ndense`` on are diagonal (row ndense + i nonzero in column i only, as the
    rows of a diagonal noise factor): the sweep skips the zeros they still hold. Afterwards
    row k of M holds row k of R (upper, columns >= k), with ``R^T R = A^T A`` for each
    lane's A = M[:nrows, :, lane]."""
    nrm2 = np.empty(TILE)
    tau = np.empty(TILE)
    sc = np.empty(TILE)
    beta = np.empty(TILE)
    w = np.empty(TILE)
    for k in range(n):
        hi = min(nrows, ndense + k + 1)  # diagonal rows ndense .. ndense + k are filled by now
        for t in range(TILE):
            nrm2[t] = 0.0
        for r in range(k, ndense):
            for t in range(TILE):
                nrm2[t] += M[r, k, t] * M[r, k, t]
        for r in range(ndense, hi):
            for t in range(TILE):
                nrm2[t] += M[r, k, t] * M[r, k, t]
        for t in range(TILE):
            a = M[k, k, t]
            nr = math.sqrt(nrm2[t])
            be = -nr if a >= 0.0 else nr
            if nrm2[t] == 0.0:
                sc[t] = 0.0
                tau[t] = 0.0
            else:
                sc[t] = 1.0 / (a - be)
                tau[t] = (be - a) / be
            beta[t] = be
        for r in range(k + 1, ndense):
            for t in range(TILE):
                M[r, k, t] *= sc[t]
        for r in range(ndense, hi):
            for t in range(TILE):
                M[r, k, t] *= sc[t]
        for j in range(k + 1, n):
            for t in range(TILE):
                w[t] = M[k, j, t]
            for r in range(k + 1, ndense):
                for t in range(TILE):
                    w[t] += M[r, k, t] * M[r, j, t]
            for r in range(ndense, hi):
                for t in range(TILE):
                    w[t] += M[r, k, t] * M[r, j, t]
            for t in range(TILE):
                w[t] *= tau[t]
                M[k, j, t] -= w[t]
            for r in range(k + 1, ndense):
                for t in range(TILE):
                    M[r, j, t] -= w[t] * M[r, k, t]
            for r in range(ndense, hi):
                for t in range(TILE):
                    M[r, j, t] -= w[t] * M[r, k, t]
        for t in range(TILE):
            M[k, k, t] = beta[t]


@jit
def _lower_from_tile(M, t, n, S):
    """Lower factor S (n, n) with positive diagonal from the R of lane t (linalg.tria's signs)."""
    for k in range(n):
        sg = 1.0 if M[k, k, t] >= 0.0 else -1.0
        if M[k, k, t] == 0.0:
            sg = 1.0
        for j in range(n):
            S[j, k] = M[k, j, t] * sg if j >= k else 0.0


@jit
def _cholupdate1(S, v, sign):
    """linalg.cholupdate for one lower factor S (n, n) in place; v (n,) is overwritten.
    Returns False when the factor lost definiteness or is not finite."""
    n = S.shape[0]
    good = True
    for k in range(n):
        skk = S[k, k]
        r2 = skk * skk + sign * v[k] * v[k]
        if not (r2 > 0.0) or not (skk != 0.0):
            good = False
            r2 = 1.0
            skk = 1.0
        r = math.sqrt(r2)
        c = r / skk
        s = v[k] / skk
        S[k, k] = r
        for i in range(k + 1, n):
            col = (S[i, k] + sign * s * v[i]) / c
            v[i] = c * v[i] - s * col
            S[i, k] = col
    if good:
        for i in range(n):
            for j in range(n):
                if not math.isfinite(S[i, j]):
                    return False
    return good


@jit
def _store_factor(M, t, first, d0, sw0, S):
    """S (n, n): the lower factor of tile lane t, then (first == 1: W0c < 0) the downdate by
    sqrt(-W0c) d0. False when it is not positive definite or not finite."""
    n = S.shape[0]
    _lower_from_tile(M, t, n, S)
    if first == 1:
        v = d0 * sw0
        return _cholupdate1(S, v, -1.0)
    for i in range(n):
        for j in range(n):
            if not math.isfinite(S[i, j]):
                return False
    return True


@signature("void(f8[:, :, ::1], f8[:, ::1], f8[::1], b1[::1])")
def cholupdate(S, v, sign, ok):
    """linalg.cholupdate in place: S (B, n, n), v (B, n) (overwritten), sign (B,)."""
    for b in range(S.shape[0]):
        ok[b] = _cholupdate1(S[b], v[b], sign[b])
