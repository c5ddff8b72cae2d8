"""WGS-84 geodesy for the estimators: geodetic <-> ECEF <-> NED, the paper's great-circle
projection, radii of curvature, meridian convergence and residual scaling.

Conventions (all functions):

* geodetic: latitude and longitude [deg] (WGS-84, longitude wrapped to (-180, 180]), height
  above the ellipsoid [m];
* ECEF: earth-centred, earth-fixed Cartesian coordinates [m];
* NED: north, east, down [m] in the local tangent plane at a :class:`Datum`.

Inputs are array-like and broadcast against each other (numpy rules); outputs have the
broadcast shape (``...``). Scalars in give numpy float scalars (or 0-d arrays) out.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

# WGS-84 ellipsoid.
WGS84_A = 6378137.0  # semi-major axis [m]
WGS84_F = 1.0 / 298.257223563  # flattening [-]
WGS84_B = WGS84_A * (1.0 - WGS84_F)  # semi-minor axis [m]
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared [-]
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)  # second eccentricity squared [-]

# IUGG mean earth radius R1 = (2a + b) / 3 [m], the sphere of the great-circle projection.
MEAN_EARTH_RADIUS = (2.0 * WGS84_A + WGS84_B) / 3.0


@dataclass(frozen=True)
class Datum:
    """Origin A of the NED frame: geodetic latitude, longitude [deg] and height [m]."""

    lat_deg: float
    lon_deg: float
    h_m: float

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ``ValueError`` unless all values are finite reals, |lat| <= 90, |lon| <= 180."""
        for name in ("lat_deg", "lon_deg", "h_m"):
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"Datum.{name} must be a real number, got {value!r}") from exc
            if not math.isfinite(value):
                raise ValueError(f"Datum.{name} must be finite, got {value!r}")
            object.__setattr__(self, name, value)
        if abs(self.lat_deg) > 90.0:
            raise ValueError(f"Datum.lat_deg must be in [-90, 90] deg, got {self.lat_deg!r}")
        if abs(self.lon_deg) > 180.0:
            raise ValueError(f"Datum.lon_deg must be in [-180, 180] deg, got {self.lon_deg!r}")


def wrap_lon_deg(lon_deg):
    """Wrap a longitude or longitude difference [deg] to (-180, 180]."""
    lon = np.asarray(lon_deg, dtype=float)
    return 180.0 - np.mod(180.0 - lon, 360.0)


def _ned_rotation(lat_rad, lon_rad):
    """ECEF -> NED rotation matrices, shape (..., 3, 3); rows are the N, E, D unit vectors."""
    sl, cl = np.sin(lat_rad), np.cos(lat_rad)
    so, co = np.sin(lon_rad), np.cos(lon_rad)
    sl, cl, so, co = np.broadcast_arrays(sl, cl, so, co)
    r = np.empty(sl.shape + (3, 3))
    r[..., 0, 0], r[..., 0, 1], r[..., 0, 2] = -sl * co, -sl * so, cl
    r[..., 1, 0], r[..., 1, 1], r[..., 1, 2] = -so, co, 0.0
    r[..., 2, 0], r[..., 2, 1], r[..., 2, 2] = -cl * co, -cl * so, -sl
    return r


def geodetic_to_ecef(lat_deg, lon_deg, h_m):
    """Geodetic (lat, lon [deg], h [m]) -> ECEF (x, y, z) [m], WGS-84."""
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    h = np.asarray(h_m, dtype=float)
    sl, cl = np.sin(lat), np.cos(lat)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * sl * sl)  # prime-vertical radius [m]
    x = (n + h) * cl * np.cos(lon)
    y = (n + h) * cl * np.sin(lon)
    z = (n * (1.0 - WGS84_E2) + h) * sl
    return x, y, z


def ecef_to_geodetic(x, y, z):
    """ECEF (x, y, z) [m] -> geodetic (lat, lon [deg], h [m]), WGS-84.

    Bowring's parametric-latitude start followed by three fixed-point refinements of
    ``tan(lat) = (z + e2 N sin(lat)) / p``; far below 0.1 mm for any point near the earth.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    z = np.asarray(z, dtype=float)
    p = np.hypot(x, y)  # distance from the polar axis [m]
    lon = np.arctan2(y, x)
    u = np.arctan2(z * WGS84_A, p * WGS84_B)  # parametric latitude, Bowring's start
    lat = np.arctan2(z + WGS84_EP2 * WGS84_B * np.sin(u) ** 3, p - WGS84_E2 * WGS84_A * np.cos(u) ** 3)
    for _ in range(3):
        sl = np.sin(lat)
        n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * sl * sl)
        lat = np.arctan2(z + WGS84_E2 * n * sl, p)
    sl, cl = np.sin(lat), np.cos(lat)
    # Height along the normal; well conditioned at the equator and at the poles.
    h = p * cl + z * sl - WGS84_A * np.sqrt(1.0 - WGS84_E2 * sl * sl)
    return np.degrees(lat), wrap_lon_deg(np.degrees(lon)), h


@functools.lru_cache(maxsize=16)
def datum_ecef(datum: Datum):
    """The datum's ECEF origin (x0, y0, z0) [m] and ECEF -> NED rotation (3, 3), computed once per
    datum (a third of a scalar conversion's time) for every conversion and the kernels' frame;
    the rotation is read-only, as it is shared."""
    x0 = geodetic_to_ecef(datum.lat_deg, datum.lon_deg, datum.h_m)
    r = _ned_rotation(math.radians(datum.lat_deg), math.radians(datum.lon_deg))
    r.flags.writeable = False
    return x0, r


def geodetic_to_ned(lat_deg, lon_deg, h_m, datum: Datum):
    """Geodetic (lat, lon [deg], h [m]) -> (n, e, d) [m] in the exact WGS-84 tangent plane at ``datum``."""
    x, y, z = geodetic_to_ecef(lat_deg, lon_deg, h_m)
    (x0, y0, z0), r = datum_ecef(datum)  # r (3, 3)
    dx, dy, dz = x - x0, y - y0, z - z0
    n = r[0, 0] * dx + r[0, 1] * dy + r[0, 2] * dz
    e = r[1, 0] * dx + r[1, 1] * dy
    d = r[2, 0] * dx + r[2, 1] * dy + r[2, 2] * dz
    return n, e, d


def ned_to_geodetic(n, e, d, datum: Datum):
    """(n, e, d) [m] in the WGS-84 tangent plane at ``datum`` -> geodetic (lat, lon [deg], h [m])."""
    n = np.asarray(n, dtype=float)
    e = np.asarray(e, dtype=float)
    d = np.asarray(d, dtype=float)
    (x0, y0, z0), r = datum_ecef(datum)  # r (3, 3); ECEF = r.T @ ned
    x = x0 + r[0, 0] * n + r[1, 0] * e + r[2, 0] * d
    y = y0 + r[0, 1] * n + r[1, 1] * e + r[2, 1] * d
    z = z0 + r[0, 2] * n + r[2, 2] * d
    return ecef_to_geodetic(x, y, z)


def great_circle_ned_to_geodetic(n, e, d, datum: Datum, radius_m: float = MEAN_EARTH_RADIUS):
    """The paper's spherical projection (eqs. 29-31), NED [m] -> geodetic (lat, lon [deg], h [m]).

    The point lies at distance ``hypot(n, e)`` along the great circle leaving ``datum`` at the
    bearing ``atan2(e, n)`` (clockwise from north) on a sphere of radius ``radius_m`` [m];
    its height is ``datum.h_m - d``.
    """
    n = np.asarray(n, dtype=float)
    e = np.asarray(e, dtype=float)
    d = np.asarray(d, dtype=float)
    delta = np.hypot(n, e) / radius_m  # angular distance [rad]
    bearing = np.arctan2(e, n)
    lat1, lon1 = math.radians(datum.lat_deg), math.radians(datum.lon_deg)
    s1, c1 = math.sin(lat1), math.cos(lat1)
    sd, cd = np.sin(delta), np.cos(delta)
    sb, cb = np.sin(bearing), np.cos(bearing)
    sin_lat2 = s1 * cd + c1 * sd * cb
    lat2 = np.arctan2(sin_lat2, np.hypot(c1 * cd - s1 * sd * cb, sd * sb))
    lon2 = lon1 + np.arctan2(sb * sd * c1, cd - s1 * sin_lat2)
    return np.degrees(lat2), wrap_lon_deg(np.degrees(lon2)), datum.h_m - d


def great_circle_geodetic_to_ned(lat_deg, lon_deg, h_m, datum: Datum, radius_m: float = MEAN_EARTH_RADIUS):
    """Inverse of :func:`great_circle_ned_to_geodetic`: geodetic -> (n, e, d) [m].

    ``(n, e) = L (cos eta, sin eta)`` with the great-circle distance ``L`` [m] and the initial
    bearing ``eta`` from ``datum`` to the point; ``d = datum.h_m - h``. Distance 0 gives (0, 0).
    """
    lat2 = np.radians(np.asarray(lat_deg, dtype=float))
    dlon = np.radians(wrap_lon_deg(np.asarray(lon_deg, dtype=float) - datum.lon_deg))
    h = np.asarray(h_m, dtype=float)
    lat1 = math.radians(datum.lat_deg)
    s1, c1 = math.sin(lat1), math.cos(lat1)
    s2, c2 = np.sin(lat2), np.cos(lat2)
    y = c2 * np.sin(dlon)  # sin(delta) sin(eta)
    x = c1 * s2 - s1 * c2 * np.cos(dlon)  # sin(delta) cos(eta)
    delta = np.arctan2(np.hypot(x, y), s1 * s2 + c1 * c2 * np.cos(dlon))  # angular distance [rad]
    bearing = np.arctan2(y, x)
    dist = radius_m * delta
    return dist * np.cos(bearing), dist * np.sin(bearing), datum.h_m - h


def great_circle_distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float,
                            radius_m: float = MEAN_EARTH_RADIUS) -> float:
    """Great-circle distance [m] between two points (lat, lon [deg]) on the sphere of radius
    ``radius_m`` [m] (haversine). Plain floats in and out (the per-message checks call it), unlike
    the array functions of this module; on that sphere it is ``hypot(n, e)`` of
    :func:`great_circle_geodetic_to_ned`."""
    p1, p2 = math.radians(lat1_deg), math.radians(lat2_deg)
    dlon = math.radians(lon2_deg - lon1_deg)
    a = math.sin(0.5 * (p2 - p1)) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(0.5 * dlon) ** 2
    return 2.0 * radius_m * math.asin(min(1.0, math.sqrt(a)))


# A model's ``projection`` (model file): its NED frame at the datum is the exact WGS-84 tangent
# plane, or the paper's great-circle map; each name -> (geodetic -> NED, NED -> geodetic).
_PROJECTION_MAPS = {
    "tangent_plane": (geodetic_to_ned, ned_to_geodetic),
    "great_circle": (great_circle_geodetic_to_ned, great_circle_ned_to_geodetic),
}
PROJECTIONS = tuple(_PROJECTION_MAPS)  # ("tangent_plane", "great_circle")


def _projection_maps(projection: str):
    try:
        return _PROJECTION_MAPS[projection]
    except KeyError:
        raise ValueError(f"unknown projection {projection!r}, not one of {PROJECTIONS}") from None


def projection_to_ned(projection: str):
    """The geodetic -> NED map ``f(lat_deg, lon_deg, h_m, datum) -> (n, e, d)`` [deg, m] of the
    projection named ``projection`` (one of :data:`PROJECTIONS`; ``ValueError`` for another name):
    :func:`geodetic_to_ned` or :func:`great_circle_geodetic_to_ned`."""
    return _projection_maps(projection)[0]


def projection_from_ned(projection: str):
    """The NED -> geodetic map ``f(n, e, d, datum) -> (lat_deg, lon_deg, h_m)`` of the projection
    named ``projection`` (``ValueError`` for an unknown name): the inverse of
    :func:`projection_to_ned`'s, :func:`ned_to_geodetic` or :func:`great_circle_ned_to_geodetic`."""
    return _projection_maps(projection)[1]


def model_ned_to_geodetic(n, e, d, datum: Datum, projection: str):
    """(n, e, d) [m] in a model's projection at ``datum`` -> geodetic (lat, lon [deg], h [m])
    (:func:`projection_from_ned`)."""
    return projection_from_ned(projection)(n, e, d, datum)


def radii_of_curvature(lat_deg):
    """Meridian radius M and prime-vertical radius N [m] of WGS-84 at latitude ``lat_deg`` [deg]."""
    sl = np.sin(np.radians(np.asarray(lat_deg, dtype=float)))
    w2 = 1.0 - WGS84_E2 * sl * sl
    n = WGS84_A / np.sqrt(w2)
    m = WGS84_A * (1.0 - WGS84_E2) / (w2 * np.sqrt(w2))
    return m, n


def _local_to_datum_matrix(lat_deg, lon_deg, datum: Datum):
    """Rotation (..., 3, 3) taking a vector in the point's local NED axes to the datum's NED axes."""
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    r_point = _ned_rotation(lat, lon)  # (..., 3, 3) ECEF -> local NED
    r_datum = datum_ecef(datum)[1]  # (3, 3)
    return np.einsum("ij,...kj->...ik", r_datum, r_point)  # r_datum @ r_point.T


def rotate_local_ned_to_datum(vec_ned, lat_deg, lon_deg, datum: Datum):
    """Rotate ``vec_ned`` (..., 3), given in the local NED axes at (lat, lon [deg]), into the
    datum's NED axes (exact, via ECEF); returns (..., 3). Lengths are preserved."""
    vec = np.asarray(vec_ned, dtype=float)
    if vec.shape[-1:] != (3,):
        raise ValueError(f"vec_ned must have shape (..., 3), got {vec.shape}")
    rot = _local_to_datum_matrix(lat_deg, lon_deg, datum)  # (..., 3, 3)
    return np.einsum("...ij,...j->...i", rot, vec)


def meridian_convergence(lat_deg, lon_deg, datum: Datum):
    """Meridian convergence gamma [rad] at (lat, lon [deg]) relative to ``datum``.

    The clockwise angle from the datum's north axis to the local north at the point: an
    azimuth ``az_local`` in the point's NED axes is ``az_local + gamma`` in the datum's axes.
    Exact (local north rotated into the datum's NED frame). For small offsets
    ``gamma ~= -(lon - lon0) * sin(lat)``: east of the datum in the north, local north turns west.
    """
    rot = _local_to_datum_matrix(lat_deg, lon_deg, datum)  # (..., 3, 3); column 0 = local north
    return np.arctan2(rot[..., 1, 0], rot[..., 0, 0])


def geodetic_residual_to_metres(dlat_deg, dlon_deg, lat_deg, h_m):
    """Scale a latitude/longitude residual [deg] at (lat [deg], h [m]) to (north, east) metres.

    ``dn = dlat (M + h)``, ``de = dlon (N + h) cos(lat)`` with angles in rad and the WGS-84
    radii of curvature; ``dlon`` is first wrapped to (-180, 180].
    """
    lat = np.asarray(lat_deg, dtype=float)
    h = np.asarray(h_m, dtype=float)
    m, n = radii_of_curvature(lat)
    dn = np.radians(np.asarray(dlat_deg, dtype=float)) * (m + h)
    de = np.radians(wrap_lon_deg(dlon_deg)) * (n + h) * np.cos(np.radians(lat))
    return dn, de


def metres_to_geodetic_residual(dn_m, de_m, lat_deg, h_m):
    """Inverse of :func:`geodetic_residual_to_metres`: (north, east) [m] -> (dlat, dlon) [deg].

    ``dlon`` is wrapped to (-180, 180]; it is unbounded at the poles (cos(lat) = 0).
    """
    lat = np.asarray(lat_deg, dtype=float)
    h = np.asarray(h_m, dtype=float)
    m, n = radii_of_curvature(lat)
    dlat = np.degrees(np.asarray(dn_m, dtype=float) / (m + h))
    dlon = np.degrees(np.asarray(de_m, dtype=float) / ((n + h) * np.cos(np.radians(lat))))
    return dlat, wrap_lon_deg(dlon)
