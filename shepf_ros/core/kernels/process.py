"""The time update of the filter bank (``time_update``), tile by tile (:mod:`.tiles`)."""
from __future__ import annotations

import math

import numpy as np

from .. import mode_kind
from .angles import _cos_sin_series, _sinc_series, _vwrap_2pi, _vwrap_pi
from .compilation import jit, signature
from .constants import _CRUISE_SPEED, _PI, _SLOW_SPEED, _TWO_PI, _V_MIN, ROT_SERIES_MAX, SINC_SERIES_MAX, TILE
from .factor import _qr_tile, _store_factor
from .tiles import _lanes, _load_sigma

_turning = jit(mode_kind.turning)  # the kind's decoding, the numpy path's own functions compiled
_level = jit(mode_kind.level)


@jit
def _load_offsets(S, lane, gamma, G):
    """G (n, n, TILE): gamma S of the tile's filters (column i: sigma point 1 + i's offset)."""
    n = G.shape[0]
    for j in range(n):
        for i in range(n):
            for t in range(TILE):
                G[j, i, t] = gamma * S[lane[t], j, i]


@jit
def _cross_tile(X, xm, G, Wc, k_psi, C):
    """C (n, n, TILE): sum_i Wc_i (X0_i - x) (X_i - xm)^T over the sigma points of the tile.

    X (2n+1, n, TILE) propagated points, xm (n, TILE) their mean, G the prior's offsets
    (``_load_offsets``): point 1 + i is at x + G[:, i], point 1 + n + i at x - G[:, i], the centre
    (no offset) adds nothing. psi's differences are wrapped to [-pi, pi), as the residual's; the
    other rows of the pair's offsets are opposite, so they take one product with
    ``Wc_p d_p - Wc_m d_m``."""
    n = xm.shape[0]
    dp = np.empty((n, TILE))  # deviations of the pair's propagated points from the mean
    dm = np.empty((n, TILE))
    e = np.empty((n, TILE))
    ap = np.empty(TILE)
    am = np.empty(TILE)
    for j in range(n):
        for k in range(n):
            for t in range(TILE):
                C[j, k, t] = 0.0
    for i in range(n):
        p = 1 + i
        m = 1 + n + i
        wp = Wc[p]
        wm = Wc[m]
        for k in range(n):
            for t in range(TILE):
                dp[k, t] = X[p, k, t] - xm[k, t]
                dm[k, t] = X[m, k, t] - xm[k, t]
        for t in range(TILE):
            dp[k_psi, t] = _vwrap_pi(X[p, k_psi, t] - xm[k_psi, t])
            dm[k_psi, t] = _vwrap_pi(X[m, k_psi, t] - xm[k_psi, t])
        for k in range(n):
            for t in range(TILE):
                e[k, t] = wp * dp[k, t] - wm * dm[k, t]
        for j in range(n):
            if j == k_psi:
                for t in range(TILE):
                    ap[t] = wp * _vwrap_pi(G[j, i, t])
                    am[t] = wm * _vwrap_pi(-G[j, i, t])
                for k in range(n):
                    for t in range(TILE):
                        C[j, k, t] += ap[t] * dp[k, t] + am[t] * dm[k, t]
            else:
                for k in range(n):
                    for t in range(TILE):
                        C[j, k, t] += G[j, i, t] * e[k, t]


@signature("void(f8[:, ::1], f8[:, :, ::1], f8[:, ::1], f8[::1], f8, f8[:, ::1], i8[::1], "
           "i8, i8, i8, f8, f8[::1], f8[::1], f8[:, ::1], f8[:, :, ::1], f8[:, :, ::1], b1[::1])")
def time_update(x, S, q, u, dt, A, kind, k_omega, k_bv, k_psi, gamma, Wm, Wc, x_out, S_out, C_out, ok):
    """Fused SR-UKF time update of B filters in their modes (sr_ukf.time_update with
    dynamics.propagate): x (B, n), S (B, n, n), q (B, n) process noise variances, kind (B,)
    the modes' ModeKind codes (decoded by mode_kind's functions, compiled) ->
    x_out, S_out; ok (B,) False where the numpy reference must redo the filter.

    C_out (B, n, n): the cross-covariances of the prior and the predicted state (sr_ukf's
    ``cross``: ``sum_i Wc_i (X_i - x) (f(X_i) - x_pred)^T``, psi's differences wrapped), or
    (0, n, n) to skip them."""
    B, n = x.shape
    P = 2 * n + 1
    cross = C_out.shape[0] > 0
    first = 0 if Wc[0] >= 0.0 else 1
    nrows = P - first + n
    M = np.empty((nrows, n, TILE))
    X = np.empty((P, n, TILE))
    xs = np.empty((n, TILE))
    xm = np.empty((n, TILE))
    d0 = np.empty((TILE, n))
    G = np.empty((n, n, TILE))  # gamma S of the tile's filters: the prior's sigma-point offsets
    C = np.empty((n, n, TILE))
    sw = np.empty(P)
    for i in range(P):
        sw[i] = math.sqrt(abs(Wc[i]))
    lane = np.empty(TILE, np.int64)
    turn = np.empty(TILE, np.bool_)
    lev = np.empty(TILE, np.bool_)
    h0 = np.empty(TILE)
    c0 = np.empty(TILE)
    s0 = np.empty(TILE)
    chord = np.empty(TILE)
    head = np.empty(TILE)
    far = np.empty(TILE, np.bool_)
    sy = np.empty(TILE)
    step = np.empty(TILE)
    ch = np.empty(TILE)
    sh = np.empty(TILE)
    beta = np.empty(TILE)  # 0 slow .. 1 moving (dynamics.propagate)
    lin0 = np.empty(TILE)  # the slow step along the velocity vector, north and east [m]
    lin1 = np.empty(TILE)
    # the acceleration input in the model frame, with and without its vertical (level modes)
    af = np.empty(3)
    al = np.empty(3)
    for r in range(3):
        af[r] = A[r, 0] * u[3] + A[r, 1] * u[4] + A[r, 2] * u[5]
        al[r] = A[r, 0] * u[3] + A[r, 1] * u[4]
    dt2 = 0.5 * dt * dt
    for b0 in range(0, B, TILE):
        nt = _lanes(b0, B, lane)
        for t in range(TILE):
            turn[t] = _turning(kind[lane[t]])
            lev[t] = _level(kind[lane[t]])
        _load_sigma(x, S, lane, gamma, k_psi, xs, X)
        if cross:
            _load_offsets(S, lane, gamma, G)
        # dynamics.propagate, point by point, lane-wise
        for i in range(P):
            for t in range(TILE):
                v0, v1, v2 = u[0], u[1], u[2]
                if k_bv >= 0:
                    v0 -= X[i, k_bv, t]
                    v1 -= X[i, k_bv + 1, t]
                    v2 -= X[i, k_bv + 2, t]
                if lev[t]:
                    v2 = 0.0
                w0 = A[0, 0] * v0 + A[0, 1] * v1 + A[0, 2] * v2
                w1 = A[1, 0] * v0 + A[1, 1] * v1 + A[1, 2] * v2
                w2 = A[2, 0] * v0 + A[2, 1] * v1 + A[2, 2] * v2
                a0 = al[0] if lev[t] else af[0]
                a1 = al[1] if lev[t] else af[1]
                a2 = al[2] if lev[t] else af[2]
                V = math.sqrt(w0 * w0 + w1 * w1)
                moving = V >= _V_MIN
                Vs = V if moving else 1.0
                a_t = (w0 * a0 + w1 * a1) / Vs if moving else 0.0
                omega = (w0 * a1 - w1 * a0) / (Vs * Vs) if moving else 0.0
                if k_omega >= 0:
                    omega = X[i, k_omega, t]
                theta = omega * dt if turn[t] else 0.0
                xx = theta / _TWO_PI  # np.sinc(theta / 2 pi)
                y = _PI * (xx if xx != 0.0 else 1.0e-20)
                far[t] = abs(y) > SINC_SERIES_MAX
                sy[t] = y
                step[t] = V * dt + 0.5 * a_t * dt * dt
                beta[t] = min(max((V - _SLOW_SPEED) / (_CRUISE_SPEED - _SLOW_SPEED), 0.0), 1.0)
                lin0[t] = w0 * dt + a0 * dt2
                lin1[t] = w1 * dt + a1 * dt2
                chord[t] = step[t] * _sinc_series(y)
                psi = X[i, k_psi, t]
                head[t] = psi + 0.5 * theta
                X[i, 2, t] += w2 * dt + a2 * dt2
                X[i, k_psi, t] = _vwrap_2pi(psi + theta)
            for t in range(TILE):
                if far[t]:
                    chord[t] = step[t] * (math.sin(sy[t]) / sy[t])
            if i == 0:  # the centre's heading exactly; the others rotate it by a series
                for t in range(TILE):
                    h0[t] = head[t]
                    c0[t] = math.cos(head[t])
                    s0[t] = math.sin(head[t])
            for t in range(TILE):
                d = head[t] - h0[t]
                cd, sd = _cos_sin_series(d)
                ch[t] = c0[t] * cd - s0[t] * sd
                sh[t] = s0[t] * cd + c0[t] * sd
                far[t] = abs(d) > ROT_SERIES_MAX
            for t in range(TILE):
                if far[t]:
                    ch[t] = math.cos(head[t])
                    sh[t] = math.sin(head[t])
            for t in range(TILE):
                X[i, 0, t] += beta[t] * chord[t] * ch[t] + (1.0 - beta[t]) * lin0[t]
                X[i, 1, t] += beta[t] * chord[t] * sh[t] + (1.0 - beta[t]) * lin1[t]
        # mean (StateLayout.mean) and the weighted deviations
        for j in range(n):
            for t in range(TILE):
                xm[j, t] = 0.0
        for i in range(1, P):
            wi = Wm[i]
            for j in range(n):
                for t in range(TILE):
                    xm[j, t] += wi * (X[i, j, t] - X[0, j, t])
        for t in range(TILE):
            a = 0.0
            for i in range(1, P):
                a += Wm[i] * _vwrap_pi(X[i, k_psi, t] - X[0, k_psi, t])
            xm[k_psi, t] = a
        for j in range(n):
            for t in range(TILE):
                xm[j, t] += X[0, j, t]
        for t in range(TILE):
            xm[k_psi, t] = _vwrap_2pi(xm[k_psi, t])
        for i in range(first, P):
            r = i - first
            for j in range(n):
                for t in range(TILE):
                    M[r, j, t] = sw[i] * (X[i, j, t] - xm[j, t])
            for t in range(TILE):
                M[r, k_psi, t] = sw[i] * _vwrap_pi(X[i, k_psi, t] - xm[k_psi, t])
        if cross:
            _cross_tile(X, xm, G, Wc, k_psi, C)
        for j in range(n):
            for t in range(TILE):
                d0[t, j] = X[0, j, t] - xm[j, t]
        for t in range(TILE):
            d0[t, k_psi] = _vwrap_pi(X[0, k_psi, t] - xm[k_psi, t])
        r = P - first
        for i in range(n):
            for j in range(n):
                for t in range(TILE):
                    M[r + i, j, t] = math.sqrt(q[lane[t], j]) if i == j else 0.0
        _qr_tile(M, nrows, n, P - first)  # the noise rows are diagonal
        for t in range(nt):
            b = b0 + t
            for j in range(n):
                x_out[b, j] = xm[j, t]
            ok[b] = _store_factor(M, t, first, d0[t], sw[0], S_out[b])
            if cross:
                for j in range(n):
                    for k in range(n):
                        C_out[b, j, k] = C[j, k, t]

