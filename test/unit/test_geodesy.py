"""Tests of shepf_ros.core.geodesy; pymap3d (WGS-84 default) is the independent oracle."""
import math

import numpy as np
import pymap3d
import pytest

from shepf_ros.core import geodesy as g

DATUMS = [
    g.Datum(0.0, 0.0, 0.0),
    g.Datum(29.3, 90.9, 3567.5),  # high altitude
    g.Datum(80.0, -45.0, 100.0),  # high latitude
    g.Datum(-33.9, 179.9, 10.0),  # next to the date line
    g.Datum(51.47, -0.45, 25.0),
]
IDS = ["equator", "high_alt", "lat80", "dateline", "mid_lat"]
MAX_RANGE_M = 200e3
TOL_M = 1e-3
R_ROUGH = 6.371e6  # only to express angular errors in metres


def random_ned(seed, count=500):
    """Random NED offsets (count,) each: horizontal range <= 200 km, height -1 km .. +15 km."""
    rng = np.random.default_rng(seed)
    rho = MAX_RANGE_M * np.sqrt(rng.uniform(0.0, 1.0, count))
    az = rng.uniform(-math.pi, math.pi, count)
    d = rng.uniform(-15e3, 1e3, count)
    return rho * np.cos(az), rho * np.sin(az), d


def geodetic_error_m(lat_a, lon_a, h_a, lat_b, lon_b, h_a_b):
    """Max position difference [m] between two geodetic point sets (rough metre scale)."""
    dlat = np.radians(np.asarray(lat_a) - lat_b) * R_ROUGH
    dlon = np.radians(g.wrap_lon_deg(np.asarray(lon_a) - lon_b)) * R_ROUGH * np.cos(np.radians(lat_b))
    return float(np.max(np.abs(np.concatenate([np.ravel(dlat), np.ravel(dlon), np.ravel(h_a - h_a_b)]))))


@pytest.mark.parametrize("datum", DATUMS, ids=IDS)
def test_round_trips(datum):
    n, e, d = random_ned(seed=1)
    lat, lon, h = pymap3d.ned2geodetic(n, e, d, datum.lat_deg, datum.lon_deg, datum.h_m, deg=True)
    lat2, lon2, h2 = g.ecef_to_geodetic(*g.geodetic_to_ecef(lat, lon, h))
    assert geodetic_error_m(lat2, lon2, h2, lat, lon, h) < TOL_M
    n2, e2, d2 = g.geodetic_to_ned(*g.ned_to_geodetic(n, e, d, datum), datum)
    assert np.max(np.abs(np.stack([n2 - n, e2 - e, d2 - d]))) < TOL_M


@pytest.mark.parametrize("datum", DATUMS, ids=IDS)
def test_ecef_matches_pymap3d(datum):
    n, e, d = random_ned(seed=2)
    lat, lon, h = pymap3d.ned2geodetic(n, e, d, datum.lat_deg, datum.lon_deg, datum.h_m, deg=True)
    ours = np.stack(g.geodetic_to_ecef(lat, lon, h))
    ref = np.stack(pymap3d.geodetic2ecef(lat, lon, h, deg=True))
    assert np.max(np.abs(ours - ref)) < TOL_M
    lat2, lon2, h2 = g.ecef_to_geodetic(*ref)
    lat_r, lon_r, h_r = pymap3d.ecef2geodetic(*ref, deg=True)
    assert geodetic_error_m(lat2, lon2, h2, lat_r, lon_r, h_r) < TOL_M


@pytest.mark.parametrize("datum", DATUMS, ids=IDS)
def test_ned_matches_pymap3d(datum):
    n, e, d = random_ned(seed=3)
    lat, lon, h = g.ned_to_geodetic(n, e, d, datum)
    lat_r, lon_r, h_r = pymap3d.ned2geodetic(n, e, d, datum.lat_deg, datum.lon_deg, datum.h_m, deg=True)
    assert geodetic_error_m(lat, lon, h, lat_r, lon_r, h_r) < TOL_M
    ours = np.stack(g.geodetic_to_ned(lat_r, lon_r, h_r, datum))
    ref = np.stack(pymap3d.geodetic2ned(lat_r, lon_r, h_r, datum.lat_deg, datum.lon_deg, datum.h_m, deg=True))
    assert np.max(np.abs(ours - ref)) < TOL_M


def test_known_points():
    np.testing.assert_allclose(g.geodetic_to_ecef(0.0, 0.0, 0.0), (g.WGS84_A, 0.0, 0.0), atol=1e-9)
    np.testing.assert_allclose(g.geodetic_to_ecef(90.0, 0.0, 0.0), (0.0, 0.0, g.WGS84_B), atol=1e-9)
    assert g.WGS84_B == pytest.approx(6356752.314245, abs=1e-6)
    lat, lon, h = g.ecef_to_geodetic(0.0, 0.0, g.WGS84_B + 100.0)
    assert (lat, h) == (pytest.approx(90.0, abs=1e-12), pytest.approx(100.0, abs=1e-6))
    lat, lon, h = g.ecef_to_geodetic(g.WGS84_A, 0.0, 0.0)
    assert (lat, lon, h) == (pytest.approx(0.0, abs=1e-12), 0.0, pytest.approx(0.0, abs=1e-6))


def test_datum_at_origin_and_broadcasting():
    datum = DATUMS[1]
    at_origin = g.geodetic_to_ned(datum.lat_deg, datum.lon_deg, datum.h_m, datum)
    np.testing.assert_allclose(at_origin, 0.0, atol=1e-6)
    lat = np.array([[29.0], [29.5], [30.0], [30.5]])  # (4, 1)
    lon = np.array([[90.0, 91.0, 92.0]])  # (1, 3)
    n, e, d = g.geodetic_to_ned(lat, lon, 4000.0, datum)
    assert n.shape == e.shape == d.shape == (4, 3)
    lat2, lon2, h2 = g.ned_to_geodetic(n, e, d, datum)
    np.testing.assert_allclose(lat2, np.broadcast_to(lat, (4, 3)), atol=1e-10)
    np.testing.assert_allclose(lon2, np.broadcast_to(lon, (4, 3)), atol=1e-10)


def test_great_circle_due_north_and_due_east():
    r = g.MEAN_EARTH_RADIUS
    dist = np.array([0.0, 1.0, 1e3, 150e3])
    datum = g.Datum(40.0, 10.0, 500.0)
    lat, lon, h = g.great_circle_ned_to_geodetic(dist, 0.0, -20.0, datum)
    np.testing.assert_allclose(lat, 40.0 + np.degrees(dist / r), rtol=0, atol=1e-12)
    np.testing.assert_allclose(lon, 10.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(h, 520.0)  # h = h0 - d
    eq = g.Datum(0.0, 179.0, 0.0)
    lat, lon, h = g.great_circle_ned_to_geodetic(0.0, dist, 7.0, eq)
    np.testing.assert_allclose(lat, 0.0, atol=1e-12)
    np.testing.assert_allclose(lon, g.wrap_lon_deg(179.0 + np.degrees(dist / r)), atol=1e-12)
    np.testing.assert_allclose(h, -7.0)
    # Crossing the date line wraps the longitude.
    _, lon, _ = g.great_circle_ned_to_geodetic(0.0, math.radians(2.0) * r, 0.0, eq)
    assert lon == pytest.approx(-179.0, abs=1e-12)


@pytest.mark.parametrize("datum", DATUMS, ids=IDS)
def test_great_circle_round_trip(datum):
    n, e, d = random_ned(seed=4)
    lat, lon, h = g.great_circle_ned_to_geodetic(n, e, d, datum)
    n2, e2, d2 = g.great_circle_geodetic_to_ned(lat, lon, h, datum)
    assert np.max(np.abs(np.stack([n2 - n, e2 - e, d2 - d]))) < 1e-6
    # Distance from the haversine formula on the same sphere.
    p1, p2 = math.radians(datum.lat_deg), np.radians(lat)
    dl = np.radians(lon - datum.lon_deg)
    hav = np.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * np.cos(p2) * np.sin(dl / 2) ** 2
    np.testing.assert_allclose(np.hypot(n, e), 2 * g.MEAN_EARTH_RADIUS * np.arcsin(np.sqrt(hav)), atol=1e-6)
    # Distance 0 is the datum itself, and back to (0, 0, 0).
    lat0, lon0, h0 = g.great_circle_ned_to_geodetic(0.0, 0.0, 0.0, datum)
    assert (lat0, lon0, h0) == (pytest.approx(datum.lat_deg, abs=1e-12),
                                pytest.approx(datum.lon_deg, abs=1e-12), datum.h_m)
    assert np.all(np.abs(g.great_circle_geodetic_to_ned(lat0, lon0, h0, datum)) < 1e-9)


@pytest.mark.parametrize("datum", DATUMS, ids=IDS)
def test_great_circle_distance_is_the_great_circle_maps_range(datum):
    n, e, d = random_ned(seed=5, count=50)
    lat, lon, _ = g.great_circle_ned_to_geodetic(n, e, d, datum)
    dist = [g.great_circle_distance_m(datum.lat_deg, datum.lon_deg, la, lo)
            for la, lo in zip(lat, lon, strict=True)]
    np.testing.assert_allclose(dist, np.hypot(n, e), rtol=0, atol=1e-6)
    assert g.great_circle_distance_m(datum.lat_deg, datum.lon_deg, datum.lat_deg, datum.lon_deg) == 0.0


def test_great_circle_distance_across_the_date_line_and_to_the_antipode():
    quarter = 0.5 * math.pi * g.MEAN_EARTH_RADIUS  # 90 deg of arc
    assert g.great_circle_distance_m(0.0, 179.5, 0.0, -179.5) == pytest.approx(quarter / 90.0, rel=1e-12)
    # the haversine's asin is ill-conditioned at the antipode: rounding of 1e-16 costs ~0.2 m there
    assert g.great_circle_distance_m(10.0, 20.0, -10.0, -160.0) == pytest.approx(2.0 * quarter, abs=1.0)


def test_projections_by_name():
    assert g.PROJECTIONS == ("tangent_plane", "great_circle")
    assert g.projection_to_ned("tangent_plane") is g.geodetic_to_ned
    assert g.projection_from_ned("tangent_plane") is g.ned_to_geodetic
    assert g.projection_to_ned("great_circle") is g.great_circle_geodetic_to_ned
    assert g.projection_from_ned("great_circle") is g.great_circle_ned_to_geodetic
    for name in ("", "mercator", "Tangent_Plane"):
        with pytest.raises(ValueError, match="unknown projection"):
            g.projection_to_ned(name)
        with pytest.raises(ValueError, match="unknown projection"):
            g.projection_from_ned(name)
    from shepf_ros.core.model_file import PROJECTIONS  # the model file's choices, the same tuple

    assert PROJECTIONS is g.PROJECTIONS


def test_radii_of_curvature():
    a, e2 = g.WGS84_A, g.WGS84_E2
    m, n = g.radii_of_curvature(0.0)
    assert m == pytest.approx(a * (1 - e2), rel=1e-14)
    assert n == pytest.approx(a, rel=1e-14)
    m, n = g.radii_of_curvature(np.array([90.0, -90.0]))
    np.testing.assert_allclose(m, a / math.sqrt(1 - e2), rtol=1e-14)
    np.testing.assert_allclose(n, a / math.sqrt(1 - e2), rtol=1e-14)


def test_meridian_convergence_zero_on_the_datum_meridian():
    datum = g.Datum(45.0, 7.0, 300.0)
    assert g.meridian_convergence(45.0, 7.0, datum) == pytest.approx(0.0, abs=1e-15)
    gam = g.meridian_convergence(np.array([43.0, 44.5, 46.0, 47.5]), 7.0, datum)
    np.testing.assert_allclose(gam, 0.0, atol=1e-15)


@pytest.mark.parametrize("datum", [g.Datum(45.0, 7.0, 0.0), g.Datum(80.0, -45.0, 0.0),
                                   g.Datum(-30.0, 179.8, 0.0)], ids=["lat45", "lat80", "south_dateline"])
def test_meridian_convergence_small_offsets(datum):
    rng = np.random.default_rng(5)
    dlon = rng.choice([-1.0, 1.0], 200) * rng.uniform(0.05, 0.5, 200)
    lat = datum.lat_deg + rng.uniform(-0.5, 0.5, 200)
    lon = g.wrap_lon_deg(datum.lon_deg + dlon)
    gam = g.meridian_convergence(lat, lon, datum)
    # East of the datum in the northern hemisphere the local north turns west (gamma < 0).
    approx = -np.radians(dlon) * np.sin(np.radians(lat))
    np.testing.assert_array_equal(np.sign(gam), np.sign(approx))
    np.testing.assert_allclose(gam, approx, rtol=0.01)


def _oracle_local_axes(lat, lon, h, datum, step_deg=1e-5, step_m=1.0):
    """Local N, E, D unit vectors of a point in the datum's NED axes, by central differences of
    pymap3d.geodetic2ned; returns (3, 3) with the local axes as columns."""
    def ned(la, lo, hh):
        return np.array(pymap3d.geodetic2ned(la, lo, hh, datum.lat_deg, datum.lon_deg, datum.h_m, deg=True))
    cols = [ned(lat + step_deg, lon, h) - ned(lat - step_deg, lon, h),
            ned(lat, lon + step_deg, h) - ned(lat, lon - step_deg, h),
            ned(lat, lon, h - step_m) - ned(lat, lon, h + step_m)]
    return np.stack([c / np.linalg.norm(c) for c in cols], axis=1)


@pytest.mark.parametrize("datum", DATUMS, ids=IDS)
def test_rotate_local_ned_to_datum_matches_pymap3d(datum):
    n, e, d = random_ned(seed=6, count=20)
    lat, lon, h = g.ned_to_geodetic(n, e, d, datum)
    ours = g.rotate_local_ned_to_datum(np.eye(3)[:, None, :], lat, lon, datum)  # (3, 20, 3)
    for k in range(lat.size):
        ref = _oracle_local_axes(lat[k], lon[k], h[k], datum)
        np.testing.assert_allclose(ours[:, k, :].T, ref, atol=1e-6)
        north = ref[:, 0]
        gam = g.meridian_convergence(lat[k], lon[k], datum)
        assert gam == pytest.approx(math.atan2(north[1], north[0]), abs=1e-6)
    # A general vector keeps its length.
    v = np.array([3.0, -4.0, 12.0])
    assert np.linalg.norm(g.rotate_local_ned_to_datum(v, lat[0], lon[0], datum)) == pytest.approx(13.0)
    with pytest.raises(ValueError):
        g.rotate_local_ned_to_datum(np.zeros(2), lat[0], lon[0], datum)


def test_residual_scaling():
    lat, h = np.array([0.0, 29.3, 80.0, -45.0]), np.array([0.0, 3567.5, 100.0, 10000.0])
    dlat, dlon = np.array([1e-4, -2e-4, 3e-5, 5e-5]), np.array([-1e-4, 2e-4, 359.9999, -359.9999])
    dn, de = g.geodetic_residual_to_metres(dlat, dlon, lat, h)
    dlat2, dlon2 = g.metres_to_geodetic_residual(dn, de, lat, h)
    np.testing.assert_allclose(dlat2, dlat, rtol=1e-12)
    np.testing.assert_allclose(dlon2, g.wrap_lon_deg(dlon), rtol=1e-9)
    assert abs(dlon2[2] - (-1e-4)) < 1e-9 and abs(dlon2[3] - 1e-4) < 1e-9  # wrapped to (-180, 180]
    # Against the exact tangent plane for ~10 m offsets: agree to 1e-4 relative.
    for la, hh, a, b in zip(lat, h, dlat, g.wrap_lon_deg(dlon), strict=True):
        ref_n, ref_e, _ = pymap3d.geodetic2ned(la + a, la * 0 + b, hh, la, 0.0, hh, deg=True)
        n1, e1 = g.geodetic_residual_to_metres(a, b, la, hh)
        assert n1 == pytest.approx(ref_n, rel=1e-4) and e1 == pytest.approx(ref_e, rel=1e-4)
    assert g.wrap_lon_deg(180.0) == 180.0 and g.wrap_lon_deg(-180.0) == 180.0


@pytest.mark.parametrize("bad", [(math.nan, 0.0, 0.0), (999.0, 0.0, 0.0), (0.0, 181.0, 0.0),
                                 (0.0, 0.0, math.inf), (-90.5, 0.0, 0.0), ("x", 0.0, 0.0)])
def test_datum_validation(bad):
    with pytest.raises(ValueError):
        g.Datum(*bad)


def test_datum_valid_values_are_floats():
    datum = g.Datum(90, -180, 0)
    assert isinstance(datum.lat_deg, float) and datum.lon_deg == -180.0
