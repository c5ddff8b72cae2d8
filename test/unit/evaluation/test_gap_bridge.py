"""A 10 s gap in every input while the aircraft accelerates: the smoothed track in the gap
follows the truth (core/hold_bridge.py bridges the held velocity), where the smoother alone put
the first fix after the gap's correction at the gap's end."""
import math
from dataclasses import replace

import numpy as np

from shepf_ros.core.geodesy import Datum, geodetic_to_ned, ned_to_geodetic
from shepf_ros.estimation.model_and_datum import load_configured_model
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.samples import (
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    AltitudeSample,
    FixSample,
    VelocitySample,
)
from shepf_ros.io.replay.run import FilterPass

DATUM = Datum(47.4, 8.5, 1000.0)
SPEED, ACCEL = 60.0, 2.0  # [m/s] due east; [m/s^2] northwards from T_ACCEL on
T_ACCEL, GAP = 10.0, (15.5, 25.5)  # [s]
FIX_SIGMA = 1.0  # [m]


def truth(t):
    """n, e [m] and vn, ve [m/s] at t [s]."""
    tau = max(t - T_ACCEL, 0.0)
    return np.array([0.5 * ACCEL * tau**2, SPEED * t]), np.array([ACCEL * tau, SPEED])


def samples(seed=0) -> list:
    rng = np.random.default_rng(seed)
    cov = np.diag([FIX_SIGMA**2, FIX_SIGMA**2, 4.0**2])
    out = []
    for k in range(36):
        t = float(k)
        if GAP[0] < t < GAP[1]:
            continue  # nothing at all in the gap
        (n, e), (vn, ve) = truth(t)
        lat, lon, _ = ned_to_geodetic(n + rng.normal(0, FIX_SIGMA), e + rng.normal(0, FIX_SIGMA), 0.0, DATUM)
        out.append(FixSample(t, float(lat), float(lon), math.nan, covariance_enu=cov,
                             covariance_type=COVARIANCE_TYPE_DIAGONAL_KNOWN))
        out.append(AltitudeSample(t, DATUM.h_m + rng.normal(0, 2.0)))
        out.append(VelocitySample(t, np.array([vn, ve, 0.0]) + rng.normal(0, 0.1, 3)))
    return out


def test_the_smoothed_track_follows_an_accelerating_aircraft_through_a_gap():
    # the bridge is downstream of the filter: the single SR-UKF bank, for the suite's time
    params = replace(EstimatorParams.from_yaml(EstimatorParams.default_yaml_path()), method="sr_ukf")
    replay = FilterPass(params, load_configured_model(params), smooth=True)
    list(replay.estimates(samples()))
    track = replay.smoothed()
    datum = replay.pipeline.datum
    inside = (track.t > GAP[0]) & (track.t < GAP[1])
    lat, lon, h = ned_to_geodetic(*track.x[inside, :3].T, datum)
    n, e, _ = geodetic_to_ned(lat, lon, h, DATUM)
    err = np.hypot(*(np.column_stack([n, e]) - np.array([truth(t)[0] for t in track.t[inside]])).T)
    # a cubic reproduces this quadratic path: what is left is the error of the ends' estimates
    # (fixes of 1 m); holding its velocity at 15 s, the track is 0.5 * 2 * 10^2 = 100 m short at
    # the gap's end, and the smoother alone was 7.8 m off (median) in it
    assert err.size > 50 and np.max(err) < 3.0, np.round(err, 1)
