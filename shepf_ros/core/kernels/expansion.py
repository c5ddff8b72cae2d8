"""``GEO_POLY`` (:mod:`.geo_modes`): the fix rows' second-order expansion around a point
(``fix_expansion``), its value at one state (``_fix_rows_poly``; ``predict_meas`` evaluates it
inline), and the radius of the cloud of sigma points around the point (``cloud_radius``).

A jet is (value, gradient (3), Hessian (3, 3) row-major): 13 floats; the fix rows' exact
geodesy (the same algorithm as geodesy.ned_to_geodetic) evaluated on jets gives their Taylor
expansion to second order at a point.
"""
from __future__ import annotations

import math

import numpy as np

from .compilation import jit, signature
from .constants import _A, _B, _D2R, _E2, _EP2, _R2D
from .geo_modes import GEO_TANGENT
from .geodetic import _fix_rows_exact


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
