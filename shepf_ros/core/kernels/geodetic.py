"""Exact ports of ``geodesy.py`` for the kernels: ECEF -> geodetic, the fix rows through the
exact geodesy (``GEO_TANGENT``, ``GEO_GREAT_CIRCLE``: :mod:`.geo_modes`), the tangent-plane
input maps.
"""
from __future__ import annotations

import math

import numpy as np

from .compilation import jit, signature
from .constants import _A, _B, _D2R, _E2, _EP2, _R2D
from .geo_modes import GEO_TANGENT


@jit
def _wrap_lon(a):
    return 180.0 - (180.0 - a) % 360.0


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
