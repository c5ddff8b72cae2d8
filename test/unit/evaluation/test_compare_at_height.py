"""Estimates and fixes are compared as latitude / longitude. An airliner climbing away from the
datum, with fixes that carry no height (ADS-B without geometric altitude): its n, e at
its own height are ~h * distance / R off the n, e of the same latitude / longitude at the
datum's height, so comparing those two would score a perfect track tens of metres off."""
import math

import numpy as np

from shepf_ros.core.geodesy import Datum, geodetic_to_ned, ned_to_geodetic, radii_of_curvature
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.samples import (
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    AltitudeSample,
    FixSample,
    VelocitySample,
)
from shepf_ros.evaluation.protocol import run_holdout
from shepf_ros.io.replay.outputs import estimate_horizontal_ne, horizontal_ne

DATUM = Datum(47.4, 8.5, 400.0)
HEIGHT = 10_000.0  # [m] geodetic
SPEED = 220.0  # [m/s] due north
CLIMB = 20.0  # [m/s]


def test_an_estimate_at_height_is_where_its_latitude_longitude_is():
    lat, lon, h = 47.9, 8.5, HEIGHT  # 55 km north of the datum, on its meridian
    n, e, d = geodetic_to_ned(lat, lon, h, DATUM)
    hn, he = estimate_horizontal_ne(n, e, d, DATUM, "tangent_plane")
    fn, fe = horizontal_ne(lat, lon, DATUM, "tangent_plane")
    assert math.hypot(hn - fn, he - fe) < 1e-3
    # closed form: on the datum's meridian at its height, n = rho sin(dlat) (rho = M + h0 at the
    # mid latitude: the meridian arc, less the tangent plane's s^3 / (6 R^2) = 0.7 m)
    m, _ = radii_of_curvature(47.65)
    assert abs(fn - (m + DATUM.h_m) * math.sin(math.radians(0.5))) < 0.1
    # the premise: the estimate's own n is h * s / R = 10 km * 55 km / 6371 km ~ 86 m further out
    assert 70.0 < n - fn < 100.0


def _climb(seconds: int = 200, seed: int = 0) -> list:
    """A climb out from the datum's height at 20 m/s, due north at 220 m/s: 4.4 km up at 44 km."""
    rng = np.random.default_rng(seed)
    cov = np.diag([3.0**2, 3.0**2, 25.0**2])
    out = []
    for k in range(seconds):
        t = float(k)
        lat, lon, h = ned_to_geodetic(SPEED * t + rng.normal(0, 2.0), rng.normal(0, 2.0), -CLIMB * t, DATUM)
        out.append(FixSample(t, float(lat), float(lon), math.nan, covariance_enu=cov,
                             covariance_type=COVARIANCE_TYPE_DIAGONAL_KNOWN))
        out.append(AltitudeSample(t, float(h) + rng.normal(0, 3.0)))
        out.append(VelocitySample(t, np.array([SPEED, 0.0, -CLIMB]) + rng.normal(0, 0.2, 3)))
    return out


def test_the_held_out_score_of_a_high_flight_is_its_noise_not_its_height():
    """Scored in the wrong frame the filter would sit h * s / R off: 0 at the datum (the first
    fix, at the first baro height), 30 m at the end."""
    params = EstimatorParams(method="asr_ukf")
    params.validate()
    from shepf_ros.estimation.model_and_datum import load_configured_model

    r = run_holdout(_climb(), params, load_configured_model(params), "every5", smooth=False)
    s = r.stats()
    assert s["line"]["count"] > 20
    assert s["filter"]["median"] < 6.0, s  # the fixes' noise is 2 m per axis
    assert s["filter"]["median"] < 2.0 * s["line"]["median"], s


def test_the_replay_fix_following_compares_at_the_datum_height():
    """FixFollow with the replay's frame: estimates 5 km up along the datum's meridian, 30-60 km
    out, and height-less fixes at their latitude / longitude follow at 0 m (with the estimates'
    own n, e they would be ~h * s / R = 24-47 m off)."""
    from shepf_ros.io.replay.fix_follow import FixFollow

    follow = FixFollow()
    follow.to_ned = lambda lat, lon, alt: horizontal_ne(lat, lon, DATUM, "tangent_plane")
    follow.estimate_ne = lambda n, e, d: estimate_horizontal_ne(n, e, d, DATUM, "tangent_plane")
    for k in range(31):
        t = float(k)
        n, e, d = geodetic_to_ned(47.4 + 0.27 + 0.009 * k, 8.5, 5_000.0, DATUM)
        follow.add_fix(t, 47.4 + 0.27 + 0.009 * k, 8.5, math.nan)
        follow.add_estimate(t, float(n), float(e), float(d))
    assert follow.result() < 0.05


def test_a_held_out_fix_where_the_filter_restarted_is_left_out_for_every_predictor():
    """The climb with a 100 s hole in every input (longer than the 30 s input timeout: the filter
    restarts after it, and has no estimate in it): the first fix after the hole is the 5th of its
    run, so it is held out; nothing predicts it from a track, so it is counted, not scored, and
    every predictor is scored on the same fixes."""
    params = EstimatorParams(method="asr_ukf")
    params.validate()
    from shepf_ros.estimation.model_and_datum import load_configured_model

    samples = [s for s in _climb(300) if not 100.0 <= s.stamp < 200.0]
    full = run_holdout(samples, params, load_configured_model(params), "every5", smooth=True)
    assert full.restarts.get("input_timeout") == 1, full.restarts
    assert full.untracked >= 1
    assert not np.any((full.t > 99.0) & (full.t < 202.0))  # the fixes in reach of the hole are out
    n = full.t.size
    assert all(p.shape == (n, 2) for p in full.predictions.values()) and full.fixes_ne.shape == (n, 2)
    s = full.stats()
    assert s["line"]["count"] == s["filter"]["count"] == s["smoother"]["count"] == n >= 30
