"""Compiled kernels (numba, float64, ``cache=True``) of the hybrid step's hot path.

Each kernel is a fused version of numpy code that stays in the package as the reference
implementation (the oracle of the tests, and the fallback):

=====================  ====================================================================
kernel                 numpy reference
=====================  ====================================================================
``time_update``        ``sr_ukf.time_update`` with ``dynamics.propagate`` as the process
                       model (sigma points, propagation, angle-aware mean, factor by QR, and
                       the rank-1 downdate of the centre point when W0c < 0)
``predict_meas``       ``sr_ukf.predict_measurement`` with ``Observer.predict`` (every row
                       kind: fix north / east, GNSS height, baro, track, turn rate)
``correct``            ``sr_ukf.measurement_update`` + ``bank.log_normal`` (S_y by Cholesky
                       of ``P_zz + R``, the gain by two triangular solves, the unscented
                       Joseph-form posterior factor by QR)
``cholupdate``         ``linalg.cholupdate`` (rank-1 update / downdate, batched)
``mixture_moments``    ``bank.mixture_moments``
``fix_expansion``      the fix rows' geodesy to second order (``GEO_POLY``, :mod:`.geo_modes`)
``input_maps``         ``estimators.step_context``'s input maps (tangent plane)
=====================  ====================================================================

The filter kernels work on tiles of ``TILE`` filters laid out with the filter index innermost
(each ``for t in range(TILE)`` loop is the same operation on every filter of the tile); a tile
is padded by repeating its last filter (the padded lanes are computed and discarded). The
deviations ``Dz`` pass from ``predict_meas`` to ``correct`` in that tiled layout; ``correct``
redraws the state deviations from S instead of storing them.

Transcendental calls are replaced where a series is exact to rounding: ``sin(y) / y`` of the
turn (``|y| <= SINC_SERIES_MAX``), the heading of each sigma point as the centre point's
heading rotated by the small difference (``|d| <= ROT_SERIES_MAX``, cos / sin series), the
track angle of each sigma point as the centre's turned by ``atan`` of the small angle between
them (``|tan| <= ATAN_SERIES_MAX``); beyond those bounds the functions themselves are called.

A filter whose factor cannot be formed (a downdate or Cholesky that loses definiteness, a
non-finite result) is flagged in ``ok``; the caller recomputes those filters with the numpy
reference, so fallbacks (``linalg.chol_psd``) and their counts are the reference's own.

The geodesy of the fix rows (``GEO_POLY`` and the other modes): :mod:`.geo_modes`; the switch
(``SHEPF_KERNELS=numpy``): :mod:`.switch`; how the kernels are compiled (at import, for one
signature each) and cached: :mod:`.compilation`.
"""
from __future__ import annotations

import math
import time

import numpy as np

from .constants import (
    _A,
    _B,
    _BARO,
    _CRUISE_SPEED,
    _D2R,
    _E2,
    _EP2,
    _GNSS_UP,
    _LOG_2PI,
    _NORTH,
    _PI,
    _R2D,
    _SLOW_SPEED,
    _TRACK,
    _TURN_RATE,
    _TWO_PI,
    _V_MIN,
    ATAN_SERIES_MAX,
    ROT_SERIES_MAX,
    SINC_SERIES_MAX,
    TILE,
)
from .geo_modes import GEO_GREAT_CIRCLE, GEO_POLY, GEO_TANGENT, POLY_SIZE, poly_error_bound
from .switch import HAVE_NUMBA, backend, enabled, set_backend, using

COMPILE_SECONDS = 0.0  # time the import spent compiling or loading the kernels
__all__ = ["COMPILE_SECONDS", "GEO_GREAT_CIRCLE", "GEO_POLY", "GEO_TANGENT", "HAVE_NUMBA", "POLY_SIZE",
           "TILE", "backend", "enabled", "poly_error_bound", "set_backend", "using"]


# ================================================================== kernels (numba only)
if HAVE_NUMBA:
    from .compilation import jit, signature

    _t0 = time.perf_counter()

    # ------------------------------------------------------------ small scalar helpers
    @jit
    def _wrap_pi(a):
        """frames.wrap_pi: [-pi, pi) (an angle already there is returned as it is, where numpy
        rounds it through a + pi - pi)."""
        if a >= -_PI and a < _PI:
            return a
        return (a + _PI) % _TWO_PI - _PI

    @jit
    def _wrap_2pi(a):
        """np.mod(a, 2 pi), exactly."""
        if a >= 0.0 and a < _TWO_PI:
            return a
        return a % _TWO_PI

    @jit
    def _wrap_lon(a):
        return 180.0 - (180.0 - a) % 360.0

    # ------------------------------------------------------------ QR of a tile (SoA)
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

    # ------------------------------------------------------------ lane-wise (SIMD) helpers
    # The kernels below hold a tile of TILE filters with the filter index innermost, so that
    # each loop ``for t in range(TILE)`` is one vector operation. Transcendental functions are
    # called per lane only where a series cannot replace them exactly (to rounding).
    @jit
    def _vwrap_pi(a):
        """_wrap_pi without a call: branch-free for vectorisation (np.mod to an ulp)."""
        b = a + _PI
        return a if (a >= -_PI and a < _PI) else b - _TWO_PI * math.floor(b / _TWO_PI) - _PI

    @jit
    def _vwrap_2pi(a):
        return a if (a >= 0.0 and a < _TWO_PI) else a - _TWO_PI * math.floor(a / _TWO_PI)

    @jit
    def _sinc_series(y):
        """sin(y) / y for |y| <= SINC_SERIES_MAX (truncation below 2e-22)."""
        y2 = y * y
        return 1.0 - y2 / 6.0 * (1.0 - y2 / 20.0 * (1.0 - y2 / 42.0 * (1.0 - y2 / 72.0 * (1.0 - y2 / 110.0))))

    @jit
    def _cos_sin_series(d):
        """(cos d, sin d) for |d| <= ROT_SERIES_MAX (truncation below 3e-21)."""
        d2 = d * d
        c = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0 * (1.0 - d2 / 90.0))))
        s = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0 * (1.0 - d2 / 72.0 * (
            1.0 - d2 / 110.0)))))
        return c, s

    @jit
    def _atan_series(z):
        """atan(z) for |z| <= ATAN_SERIES_MAX (truncation below 1e-19 relative)."""
        z2 = z * z
        return z * (1.0 - z2 * (1.0 / 3.0 - z2 * (1.0 / 5.0 - z2 * (1.0 / 7.0 - z2 * (
            1.0 / 9.0 - z2 * (1.0 / 11.0 - z2 * (1.0 / 13.0 - z2 / 15.0)))))))

    @jit
    def _lanes(b0, B, lane):
        """Filter index of each lane of the tile at b0 (the last filter repeated); returns the
        number of real lanes."""
        nt = min(TILE, B - b0)
        for t in range(TILE):
            lane[t] = b0 + min(t, nt - 1)
        return nt

    @jit
    def _load_sigma(x, S, lane, gamma, k_psi, xs, X):
        """xs (n, TILE) means and X (2n+1, n, TILE) sigma points of the tile's filters."""
        n = xs.shape[0]
        for j in range(n):
            for t in range(TILE):
                xs[j, t] = x[lane[t], j]
                X[0, j, t] = xs[j, t]
        for i in range(n):
            for j in range(n):
                for t in range(TILE):
                    c = gamma * S[lane[t], j, i]
                    X[1 + i, j, t] = xs[j, t] + c
                    X[1 + n + i, j, t] = xs[j, t] - c


    # ------------------------------------------------------------ time update
    @signature("void(f8[:, ::1], f8[:, :, ::1], f8[:, ::1], f8[::1], f8, f8[:, ::1], b1[::1], b1[::1], "
               "i8, i8, i8, f8, f8[::1], f8[::1], f8[:, ::1], f8[:, :, ::1], b1[::1])")
    def time_update(x, S, q, u, dt, A, turning, level, k_omega, k_bv, k_psi, gamma, Wm, Wc, x_out, S_out, ok):
        """Fused SR-UKF time update of B filters in their modes (sr_ukf.time_update with
        dynamics.propagate): x (B, n), S (B, n, n), q (B, n) process noise variances ->
        x_out, S_out; ok (B,) False where the numpy reference must redo the filter."""
        B, n = x.shape
        P = 2 * n + 1
        first = 0 if Wc[0] >= 0.0 else 1
        nrows = P - first + n
        M = np.empty((nrows, n, TILE))
        X = np.empty((P, n, TILE))
        xs = np.empty((n, TILE))
        xm = np.empty((n, TILE))
        d0 = np.empty((TILE, n))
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
                turn[t] = turning[lane[t]]
                lev[t] = level[lane[t]]
            _load_sigma(x, S, lane, gamma, k_psi, xs, X)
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

    # ------------------------------------------------------------ geodesy (exact ports)
    @jit
    def _ecef_to_geodetic(x, y, z):
        p = math.sqrt(x * x + y * y)
        lon = math.atan2(y, x)
        uu = math.atan2(z * _A, p * _B)
        su = math.sin(uu)
        cu = math.cos(uu)
        lat = math.atan2(z + _EP2 * _B * su * su * su, p - _E2 * _A * cu * cu * cu)
        for _ in range(3):
            sl = math.sin(lat)
            nn = _A / math.sqrt(1.0 - _E2 * sl * sl)
            lat = math.atan2(z + _E2 * nn * sl, p)
        sl = math.sin(lat)
        cl = math.cos(lat)
        h = p * cl + z * sl - _A * math.sqrt(1.0 - _E2 * sl * sl)
        return lat * _R2D, _wrap_lon(lon * _R2D), h

    @jit
    def _fix_rows_exact(X, geo_mode, geo):
        """(north, east, h) of one state: Observer's rows through the exact geodesy."""
        if geo_mode == GEO_TANGENT:
            # geo: x0, y0, z0, r (9, row-major ECEF -> NED), lat_y, lon_y, kn, ke
            n, e, d = X[0], X[1], X[2]
            xx = geo[0] + geo[3] * n + geo[6] * e + geo[9] * d
            yy = geo[1] + geo[4] * n + geo[7] * e + geo[10] * d
            zz = geo[2] + geo[5] * n + geo[11] * d
            lat, lon, h = _ecef_to_geodetic(xx, yy, zz)
            o = 12
        else:
            # geo: lat1, lon1 [rad], s1, c1, radius, h0, lat_y, lon_y, kn, ke
            n, e, d = X[0], X[1], X[2]
            delta = math.sqrt(n * n + e * e) / geo[4]
            bearing = math.atan2(e, n)
            s1, c1 = geo[2], geo[3]
            sd, cd = math.sin(delta), math.cos(delta)
            sb, cb = math.sin(bearing), math.cos(bearing)
            sin_lat2 = s1 * cd + c1 * sd * cb
            hx = c1 * cd - s1 * sd * cb
            hy = sd * sb
            lat2 = math.atan2(sin_lat2, math.sqrt(hx * hx + hy * hy))
            lon2 = geo[1] + math.atan2(sb * sd * c1, cd - s1 * sin_lat2)
            lat, lon, h = lat2 * _R2D, _wrap_lon(lon2 * _R2D), geo[5] - d
            o = 6
        dn = (lat - geo[o]) * _D2R * geo[o + 2]
        de = _wrap_lon(lon - geo[o + 1]) * _D2R * geo[o + 3]
        return dn, de, h

    @jit
    def _fix_rows_poly(X, geo):
        """(north, east, h) from the second-order expansion; geo: p0 (3), c (3), G (9), H (27)."""
        d0 = X[0] - geo[0]
        d1 = X[1] - geo[1]
        d2 = X[2] - geo[2]
        out0 = 0.0
        out1 = 0.0
        out2 = 0.0
        for o in range(3):
            g = 6 + 3 * o
            h = 15 + 9 * o
            val = (geo[3 + o] + geo[g] * d0 + geo[g + 1] * d1 + geo[g + 2] * d2
                   + d0 * (geo[h] * d0 + geo[h + 1] * d1 + geo[h + 2] * d2)
                   + d1 * (geo[h + 3] * d0 + geo[h + 4] * d1 + geo[h + 5] * d2)
                   + d2 * (geo[h + 6] * d0 + geo[h + 7] * d1 + geo[h + 8] * d2))
            if o == 0:
                out0 = val
            elif o == 1:
                out1 = val
            else:
                out2 = val
        return out0, out1, out2

    # ------------------------------------------------------------ measurement prediction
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

    # ------------------------------------------------------------ measurement update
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

    # ------------------------------------------------------------ rank-1 updates, mixture
    @signature("void(f8[:, :, ::1], f8[:, ::1], f8[::1], b1[::1])")
    def cholupdate(S, v, sign, ok):
        """linalg.cholupdate in place: S (B, n, n), v (B, n) (overwritten), sign (B,)."""
        for b in range(S.shape[0]):
            ok[b] = _cholupdate1(S[b], v[b], sign[b])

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

    # ------------------------------------------------------------ second-order jets
    # A jet is (value, gradient (3), Hessian (3, 3) row-major): 13 floats; the fix rows'
    # exact geodesy (the same algorithm as geodesy.ned_to_geodetic) evaluated on jets gives
    # their Taylor expansion to second order at a point.
    @jit
    def _junary(a, f0, f1, f2):
        out = np.empty(13)
        out[0] = f0
        for i in range(3):
            out[1 + i] = f1 * a[1 + i]
            for j in range(3):
                out[4 + 3 * i + j] = f1 * a[4 + 3 * i + j] + f2 * a[1 + i] * a[1 + j]
        return out

    @jit
    def _jlin(a, s, b, t, c):
        """s a + t b + c."""
        out = s * a + t * b
        out[0] += c
        return out

    @jit
    def _jmul(a, b):
        out = np.empty(13)
        out[0] = a[0] * b[0]
        for i in range(3):
            out[1 + i] = a[0] * b[1 + i] + b[0] * a[1 + i]
            for j in range(3):
                out[4 + 3 * i + j] = (a[0] * b[4 + 3 * i + j] + b[0] * a[4 + 3 * i + j]
                                      + a[1 + i] * b[1 + j] + b[1 + i] * a[1 + j])
        return out

    @jit
    def _jsqrt(a):
        r = math.sqrt(a[0])
        return _junary(a, r, 0.5 / r, -0.25 / (a[0] * r))

    @jit
    def _jsin(a):
        return _junary(a, math.sin(a[0]), math.cos(a[0]), -math.sin(a[0]))

    @jit
    def _jcos(a):
        return _junary(a, math.cos(a[0]), -math.sin(a[0]), -math.cos(a[0]))

    @jit
    def _jinv(a):
        return _junary(a, 1.0 / a[0], -1.0 / (a[0] * a[0]), 2.0 / (a[0] * a[0] * a[0]))

    @jit
    def _jatan2(y, x):
        y0, x0 = y[0], x[0]
        r2 = x0 * x0 + y0 * y0
        fy, fx = x0 / r2, -y0 / r2
        fyy, fxx, fxy = -2.0 * x0 * y0 / (r2 * r2), 2.0 * x0 * y0 / (r2 * r2), (y0 * y0 - x0 * x0) / (r2 * r2)
        out = np.empty(13)
        out[0] = math.atan2(y0, x0)
        for i in range(3):
            out[1 + i] = fy * y[1 + i] + fx * x[1 + i]
            for j in range(3):
                out[4 + 3 * i + j] = (fy * y[4 + 3 * i + j] + fx * x[4 + 3 * i + j]
                                      + fyy * y[1 + i] * y[1 + j] + fxx * x[1 + i] * x[1 + j]
                                      + fxy * (y[1 + i] * x[1 + j] + x[1 + i] * y[1 + j]))
        return out

    @signature("void(f8[::1], f8[::1], f8[::1])")
    def fix_expansion(p0, geo, out):
        """Second-order expansion of the fix rows (north, east, h) around p0 (3,) [NED, m].

        geo: the GEO_TANGENT parameters (kernels' layout); out (42,): p0 (3), values c (3),
        gradients G (3, 3), half Hessians (3, 3, 3): the GEO_POLY parameters."""
        jn = np.zeros(13)
        je = np.zeros(13)
        jd = np.zeros(13)
        jn[0], je[0], jd[0] = p0[0], p0[1], p0[2]
        jn[1] = je[2] = jd[3] = 1.0
        zero = np.zeros(13)
        x = _jlin(_jlin(jn, geo[3], je, geo[6], geo[0]), 1.0, jd, geo[9], 0.0)
        y = _jlin(_jlin(jn, geo[4], je, geo[7], geo[1]), 1.0, jd, geo[10], 0.0)
        z = _jlin(jn, geo[5], jd, geo[11], geo[2])
        p = _jsqrt(_jlin(_jmul(x, x), 1.0, _jmul(y, y), 1.0, 0.0))
        lon = _jatan2(y, x)
        uu = _jatan2(z * _A, p * _B)
        su, cu = _jsin(uu), _jcos(uu)
        lat = _jatan2(_jlin(z, 1.0, _jmul(_jmul(su, su), su), _EP2 * _B, 0.0),
                      _jlin(p, 1.0, _jmul(_jmul(cu, cu), cu), -_E2 * _A, 0.0))
        for _ in range(3):
            sl = _jsin(lat)
            nn = _jinv(_jsqrt(_jlin(zero, 0.0, _jmul(sl, sl), -_E2, 1.0))) * _A
            lat = _jatan2(_jlin(z, 1.0, _jmul(nn, sl), _E2, 0.0), p)
        sl, cl = _jsin(lat), _jcos(lat)
        h = _jlin(_jlin(_jmul(p, cl), 1.0, _jmul(z, sl), 1.0, 0.0), 1.0,
                  _jsqrt(_jlin(zero, 0.0, _jmul(sl, sl), -_E2, 1.0)), -_A, 0.0)
        # values exactly as the exact rows compute them
        X = np.zeros(3)
        X[0], X[1], X[2] = p0[0], p0[1], p0[2]
        c0, c1, c2 = _fix_rows_exact(X, GEO_TANGENT, geo)
        out[0], out[1], out[2] = p0[0], p0[1], p0[2]
        out[3], out[4], out[5] = c0, c1, c2
        kn = _R2D * _D2R * geo[14]
        ke = _R2D * _D2R * geo[15]
        for k in range(3):
            out[6 + k] = kn * lat[1 + k]
            out[9 + k] = ke * lon[1 + k]
            out[12 + k] = h[1 + k]
            for j in range(3):
                out[15 + 3 * k + j] = 0.5 * kn * lat[4 + 3 * k + j]
                out[24 + 3 * k + j] = 0.5 * ke * lon[4 + 3 * k + j]
                out[33 + 3 * k + j] = 0.5 * h[4 + 3 * k + j]

    @signature("f8(f8[:, ::1], f8[:, :, ::1], f8, f8[::1])")
    def cloud_radius(x, S, gamma, p0):
        """Centre p0 (3,) of the filters' positions x (B, n) and the radius [m] of the ball
        around it that holds every sigma point (|x_b - p0| + gamma |S_b[:3, i]|)."""
        B = x.shape[0]
        for k in range(3):
            s = 0.0
            for b in range(B):
                s += x[b, k]
            p0[k] = s / B
        far = 0.0
        col = 0.0
        for b in range(B):
            d = 0.0
            for k in range(3):
                d += (x[b, k] - p0[k]) ** 2
            far = max(far, math.sqrt(d))
            for i in range(S.shape[2]):
                c = S[b, 0, i] ** 2 + S[b, 1, i] ** 2 + S[b, 2, i] ** 2
                col = max(col, c)
        return far + gamma * math.sqrt(col)

    @signature("void(f8[::1], f8[::1], f8, f8[::1], f8[:, :, ::1])")
    def input_maps(p, v, dt, frame, out):
        """estimators.step_context's input maps in the tangent plane: out[0] at the position p
        (3,), out[1], out[2] at p moved by the input v (3,) [local NED] over dt / 2 and dt
        (dynamics.input_map: the rotation local NED -> datum NED). frame: bank.datum_frame."""
        q = np.empty(3)
        w = np.zeros(3)
        for s in range(3):
            frac = 0.5 * s
            for k in range(3):
                q[k] = p[k] + frac * dt * w[k]
            xx = frame[0] + frame[3] * q[0] + frame[6] * q[1] + frame[9] * q[2]
            yy = frame[1] + frame[4] * q[0] + frame[7] * q[1] + frame[10] * q[2]
            zz = frame[2] + frame[5] * q[0] + frame[11] * q[2]
            lat, lon, _ = _ecef_to_geodetic(xx, yy, zz)
            sl, cl = math.sin(lat * _D2R), math.cos(lat * _D2R)
            so, co = math.sin(lon * _D2R), math.cos(lon * _D2R)
            # rows of the point's ECEF -> NED rotation (geodesy._ned_rotation)
            rp = ((-sl * co, -sl * so, cl), (-so, co, 0.0), (-cl * co, -cl * so, -sl))
            for i in range(3):
                for j in range(3):
                    a = 0.0
                    for k in range(3):
                        a += frame[3 + 3 * i + k] * rp[j][k]
                    out[s, i, j] = a
            if s == 0:
                for i in range(3):
                    w[i] = out[0, i, 0] * v[0] + out[0, i, 1] * v[1] + out[0, i, 2] * v[2]

    COMPILE_SECONDS = time.perf_counter() - _t0
    __all__ += ["_fix_rows_poly", "cholupdate", "cloud_radius", "correct", "fix_expansion", "input_maps",
                "mixture_moments", "predict_meas", "time_update"]
