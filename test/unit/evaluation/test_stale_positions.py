"""A receiver's forward fill: the same position repeated for 5 s while the aircraft flies on at
120 m/s. The repeats are no new fixes, so the track must not be dragged back to them."""
import math

import numpy as np
import pytest

from shepf_ros.core.geodesy import Datum, geodetic_to_ned, ned_to_geodetic
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.pipeline import EstimationPipeline
from shepf_ros.estimation.samples import (
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    AltitudeSample,
    FixSample,
    VelocitySample,
)

DATUM = Datum(47.4, 8.5, 1000.0)
SPEED = 120.0  # m/s, due east
STALE = (30.0, 35.0)  # [s]: the position of t = 30 s repeated until 35 s


def _samples(stale: bool, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    cov = np.diag([15.0**2, 15.0**2, 25.0**2])  # ENU, as the OpenSky bags report
    out, held = [], None
    for k in range(61):
        t = float(k)
        lat, lon, _ = ned_to_geodetic(rng.normal(0, 3.0), SPEED * t + rng.normal(0, 3.0), 0.0, DATUM)
        if stale and STALE[0] <= t <= STALE[1]:
            held = held or (lat, lon)  # the receiver repeats the position it had at STALE[0]
            lat, lon = held
        out.append(FixSample(t, float(lat), float(lon), math.nan, covariance_enu=cov,
                             covariance_type=COVARIANCE_TYPE_DIAGONAL_KNOWN))
        out.append(AltitudeSample(t, DATUM.h_m + rng.normal(0, 5.0)))
        out.append(VelocitySample(t, np.array([0.0, SPEED, 0.0]) + rng.normal(0, 0.3, 3)))
    return out


def _east_error(samples) -> tuple[np.ndarray, np.ndarray]:
    params = EstimatorParams()
    params.validate()
    pipeline = EstimationPipeline(params)
    est = pipeline.run(samples)
    t = np.array([e.t for e in est])
    lat, lon, h = ned_to_geodetic(*np.array([e.x[:3] for e in est]).T, pipeline.datum)
    n, e, _ = geodetic_to_ned(lat, lon, h, DATUM)
    return t, e - SPEED * t


def test_a_forward_filled_position_does_not_drag_the_track_back():
    t, err = _east_error(_samples(stale=True))
    _, clean = _east_error(_samples(stale=False))
    during = (t >= STALE[0]) & (t <= STALE[1] + 5.0)
    # dragged back to the stale fixes, the track would trail by up to 5 s x 120 m/s = 600 m
    assert np.max(np.abs(err[during])) < 20.0
    assert np.max(np.abs(err[during] - clean[during])) < 10.0


@pytest.mark.parametrize("seed", [1])
def test_the_same_repeats_taken_as_fixes_would_drag_it(seed):
    """The check above can fail: the stale run with each repeat moved by a few mm (so no longer
    an exact repeat, a new fix) pulls the track back by tens of metres within the 5 s."""
    samples = _samples(stale=True, seed=seed)
    nudged = []
    for s in samples:
        if isinstance(s, FixSample) and STALE[0] < s.stamp <= STALE[1]:
            s = FixSample(s.stamp, s.lat_deg + 1e-8 * s.stamp, s.lon_deg, s.alt_m, s.status,
                          s.covariance_enu, s.covariance_type)
        nudged.append(s)
    t, err = _east_error(nudged)
    during = (t >= STALE[0]) & (t <= STALE[1] + 5.0)
    assert np.max(np.abs(err[during])) > 50.0
