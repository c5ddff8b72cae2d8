"""The measurement step of the filter bank, tile by tile (:mod:`.tiles`): ``predict_meas``,
then ``correct``.

The deviations ``Dz`` pass from ``predict_meas`` to ``correct`` in the tiled layout; ``correct``
redraws the state deviations from S instead of storing them.
"""
from __future__ import annotations

import math

import numpy as np

from .angles import _atan_series, _vwrap_pi, _wrap_2pi, _wrap_pi
from .compilation import signature
from .constants import _BARO, _GNSS_UP, _LOG_2PI, _NORTH, _TRACK, _TURN_RATE, ATAN_SERIES_MAX, TILE
from .factor import _qr_tile, _store_factor
from .geo_modes import GEO_POLY
from .geodetic import _fix_rows_exact
from .tiles import _lanes, _load_sigma


@signature("void(f8[:, ::1], f8[:, :, ::1], f8, f8[::1], f8[::1], i8[::1], i8, f8[::1], i8, i8, i8, i8, "
           "f8[:, ::1], f8[::1], f8[::1], f8[::1], f8[:, ::1], f8[:, :, :, ::1], f8[:, :, ::1], "
           "f8[:, :, ::1])")
def predict_meas(x, S, gamma, Wm, Wc, rows, geo_mode, geo, k_bb, k_bv, k_omega, k_psi, A, v_meas, v_in,
                 a_model, zm, Dz, Pzz, Pxz):
    """sr_ukf.predict_measurement with Observer.predict: x (B, n), S (B, n, n) -> zm (B, m),
    Pzz (B, m, m), Pxz (B, n, m) and the deviations Dz by tiles (ceil(B / TILE), 2n+1, m,
    TILE) for ``correct``. The track angles of the sigma points are the centre's turned by
    a series in the small angle between them (atan2 itself beyond ATAN_SERIES_MAX)."""
    B, n = x.shape
    P = 2 * n + 1
    m = zm.shape[1]
    X = np.empty((P, n, TILE))
    xs = np.empty((n, TILE))
    G = np.empty((P, 3, TILE))
    Dx = np.empty((P, n, TILE))
    Z = np.empty((P, m, TILE))
    zt = np.empty((m, TILE))
    lane = np.empty(TILE, np.int64)
    th0 = np.empty(TILE)
    wr0 = np.empty(TILE)
    wr1 = np.empty(TILE)
    far = np.empty(TILE, np.bool_)
    wi0 = np.empty(TILE)
    wi1 = np.empty(TILE)
    acc = np.empty(TILE)
    xi = np.empty(n)
    need = False
    for ir in range(rows.shape[0]):
        if rows[ir] == _NORTH or rows[ir] == _GNSS_UP or rows[ir] == _BARO:
            need = True
    for b0 in range(0, B, TILE):
        nt = _lanes(b0, B, lane)
        tile = b0 // TILE
        _load_sigma(x, S, lane, gamma, k_psi, xs, X)
        if need and geo_mode == GEO_POLY:  # (north, east, h) of every point
            for i in range(P):
                for t in range(TILE):
                    d0 = X[i, 0, t] - geo[0]
                    d1 = X[i, 1, t] - geo[1]
                    d2 = X[i, 2, t] - geo[2]
                    for o in range(3):
                        g = 6 + 3 * o
                        h = 15 + 9 * o
                        G[i, o, t] = (geo[3 + o] + geo[g] * d0 + geo[g + 1] * d1 + geo[g + 2] * d2
                                      + d0 * (geo[h] * d0 + geo[h + 1] * d1 + geo[h + 2] * d2)
                                      + d1 * (geo[h + 3] * d0 + geo[h + 4] * d1 + geo[h + 5] * d2)
                                      + d2 * (geo[h + 6] * d0 + geo[h + 7] * d1 + geo[h + 8] * d2))
        elif need:
            for i in range(P):
                for t in range(TILE):
                    for j in range(n):
                        xi[j] = X[i, j, t]
                    G[i, 0, t], G[i, 1, t], G[i, 2, t] = _fix_rows_exact(xi, geo_mode, geo)
        c = 0
        for ir in range(rows.shape[0]):
            r = rows[ir]
            if r == _NORTH:
                for i in range(P):
                    for t in range(TILE):
                        Z[i, c, t] = G[i, 0, t]
                        Z[i, c + 1, t] = G[i, 1, t]
                c += 2
            elif r == _GNSS_UP or r == _BARO:
                for i in range(P):
                    for t in range(TILE):
                        Z[i, c, t] = G[i, 2, t] + (X[i, k_bb, t] if (r == _BARO and k_bb >= 0) else 0.0)
                c += 1
            elif r == _TRACK or r == _TURN_RATE:
                v = v_meas if r == _TRACK else v_in
                for i in range(P):
                    for t in range(TILE):
                        v0, v1, v2 = v[0], v[1], v[2]
                        if k_bv >= 0:
                            v0 -= X[i, k_bv, t]
                            v1 -= X[i, k_bv + 1, t]
                            v2 -= X[i, k_bv + 2, t]
                        w0 = A[0, 0] * v0 + A[0, 1] * v1 + A[0, 2] * v2
                        w1 = A[1, 0] * v0 + A[1, 1] * v1 + A[1, 2] * v2
                        if r == _TURN_RATE:
                            rate = (w0 * a_model[1] - w1 * a_model[0]) / (w0 * w0 + w1 * w1)
                            Z[i, c, t] = X[i, k_omega, t] - rate
                        elif i == 0:
                            wr0[t] = w0
                            wr1[t] = w1
                        else:  # the centre's direction turned by a small angle (a series)
                            cr = wr0[t] * w1 - wr1[t] * w0
                            dt_ = wr0[t] * w0 + wr1[t] * w1
                            z = cr / dt_
                            far[t] = not (dt_ > 0.0 and abs(z) <= ATAN_SERIES_MAX)
                            Z[i, c, t] = _atan_series(z)
                            wi0[t] = w0
                            wi1[t] = w1
                    if r == _TRACK and i > 0:
                        for t in range(TILE):
                            if far[t]:  # the direction itself, relative to the centre's
                                ang = math.atan2(wi1[t], wi0[t]) - math.atan2(wr1[t], wr0[t])
                                Z[i, c, t] = _wrap_pi(ang)
                    if r == _TRACK and i == 0:
                        for t in range(TILE):
                            th0[t] = math.atan2(wr1[t], wr0[t])
                if r == _TRACK:
                    for i in range(P):
                        for t in range(TILE):
                            ang = th0[t] + (Z[i, c, t] if i > 0 else 0.0)
                            Z[i, c, t] = _vwrap_pi(X[i, k_psi, t] - ang)
                c += 1
        # moments
        for cc in range(m):
            for t in range(TILE):
                zt[cc, t] = 0.0
            for i in range(P):
                for t in range(TILE):
                    zt[cc, t] += Wm[i] * Z[i, cc, t]
        for i in range(P):
            for cc in range(m):
                for t in range(TILE):
                    Dz[tile, i, cc, t] = Z[i, cc, t] - zt[cc, t]
            for j in range(n):
                for t in range(TILE):
                    Dx[i, j, t] = X[i, j, t] - xs[j, t]
            for t in range(TILE):
                Dx[i, k_psi, t] = _vwrap_pi(X[i, k_psi, t] - xs[k_psi, t])
        for t in range(nt):
            b = b0 + t
            for cc in range(m):
                zm[b, cc] = zt[cc, t]
        for c1 in range(m):
            for c2 in range(c1, m):
                for t in range(TILE):
                    acc[t] = 0.0
                for i in range(P):
                    wi = Wc[i]
                    for t in range(TILE):
                        acc[t] += wi * Dz[tile, i, c1, t] * Dz[tile, i, c2, t]
                for t in range(nt):
                    Pzz[b0 + t, c1, c2] = acc[t]
                    Pzz[b0 + t, c2, c1] = acc[t]
        for j in range(n):
            for cc in range(m):
                for t in range(TILE):
                    acc[t] = 0.0
                for i in range(P):
                    wi = Wc[i]
                    for t in range(TILE):
                        acc[t] += wi * Dx[i, j, t] * Dz[tile, i, cc, t]
                for t in range(nt):
                    Pxz[b0 + t, j, cc] = acc[t]


@signature("void(f8[:, ::1], f8[:, :, ::1], f8, f8[:, ::1], f8[:, :, :, ::1], f8[:, :, ::1], "
           "f8[:, :, ::1], f8[::1], f8[::1], f8[::1], i8, f8[:, ::1], f8[:, :, ::1], f8[::1], b1[::1])")
def correct(x, S, gamma, zm, Dz, Pzz, Pxz, y, R, Wc, k_psi, x_out, S_out, log_lik, ok):
    """sr_ukf.measurement_update + bank.log_normal: y (m,), R (m,) diagonal noise, zm, Dz,
    Pzz, Pxz from predict_meas (the sigma-point deviations of x are redrawn from S)."""
    B, n = x.shape
    P = 2 * n + 1
    m = zm.shape[1]
    first = 0 if Wc[0] >= 0.0 else 1
    nrows = P - first + m
    M = np.empty((nrows, n, TILE))
    X = np.empty((P, n, TILE))
    xs = np.empty((n, TILE))
    Sy = np.empty((m, m, TILE))
    KT = np.empty((m, n, TILE))
    rr = np.empty((m, TILE))
    zz = np.empty((m, TILE))
    ll = np.empty(TILE)
    Dp = np.empty((n, TILE))
    d0 = np.empty((TILE, n))
    good = np.empty(TILE, np.bool_)
    lane = np.empty(TILE, np.int64)
    sw = np.empty(P)
    sR = np.empty(m)
    for i in range(P):
        sw[i] = math.sqrt(abs(Wc[i]))
    for c in range(m):
        sR[c] = math.sqrt(R[c])
    for b0 in range(0, B, TILE):
        nt = _lanes(b0, B, lane)
        tile = b0 // TILE
        _load_sigma(x, S, lane, gamma, k_psi, xs, X)
        # S_y: Cholesky of P_zz + R, lane-wise
        for t in range(TILE):
            good[t] = True
        for i in range(m):
            for j in range(i + 1):
                for t in range(TILE):
                    s = Pzz[lane[t], i, j] + (R[i] if i == j else 0.0)
                    for k in range(j):
                        s -= Sy[i, k, t] * Sy[j, k, t]
                    if i == j:
                        pos = s > 0.0
                        good[t] = good[t] and pos
                        Sy[i, i, t] = math.sqrt(s if pos else 1.0)
                    else:
                        Sy[i, j, t] = s / Sy[j, j, t]
        # K^T = S_y^-T S_y^-1 P_xz^T (m, n)
        for j in range(n):
            for i in range(m):
                for t in range(TILE):
                    s = Pxz[lane[t], j, i]
                    for k in range(i):
                        s -= Sy[i, k, t] * KT[k, j, t]
                    KT[i, j, t] = s / Sy[i, i, t]
            for i in range(m - 1, -1, -1):
                for t in range(TILE):
                    s = KT[i, j, t]
                    for k in range(i + 1, m):
                        s -= Sy[k, i, t] * KT[k, j, t]
                    KT[i, j, t] = s / Sy[i, i, t]
        # residual and likelihood
        for t in range(TILE):
            ll[t] = 0.0
        for i in range(m):
            for t in range(TILE):
                rr[i, t] = y[i] - zm[lane[t], i]
                s = rr[i, t]
                for k in range(i):
                    s -= Sy[i, k, t] * zz[k, t]
                zz[i, t] = s / Sy[i, i, t]
                ll[t] += -0.5 * zz[i, t] * zz[i, t] - math.log(abs(Sy[i, i, t]))
        # posterior points D_post = Dx - Dz K^T, then the columns of K sqrt(R)
        for i in range(P):
            for j in range(n):
                for t in range(TILE):
                    Dp[j, t] = X[i, j, t] - xs[j, t]
            for t in range(TILE):
                Dp[k_psi, t] = _vwrap_pi(X[i, k_psi, t] - xs[k_psi, t])
            for c in range(m):
                for j in range(n):
                    for t in range(TILE):
                        Dp[j, t] -= Dz[tile, i, c, t] * KT[c, j, t]
            if i == 0:
                for j in range(n):
                    for t in range(TILE):
                        d0[t, j] = Dp[j, t]
            if i >= first:
                for j in range(n):
                    for t in range(TILE):
                        M[i - first, j, t] = sw[i] * Dp[j, t]
        r = P - first
        for c in range(m):
            for j in range(n):
                for t in range(TILE):
                    M[r + c, j, t] = KT[c, j, t] * sR[c]
        _qr_tile(M, nrows, n, nrows)
        for t in range(nt):
            b = b0 + t
            log_lik[b] = ll[t] - 0.5 * m * _LOG_2PI
            for j in range(n):
                s = xs[j, t]
                for c in range(m):
                    s += KT[c, j, t] * rr[c, t]
                x_out[b, j] = _wrap_2pi(s) if j == k_psi else s
            ok[b] = _store_factor(M, t, first, d0[t], sw[0], S_out[b]) and good[t]
