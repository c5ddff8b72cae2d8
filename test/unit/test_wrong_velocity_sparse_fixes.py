"""A flight of the Swiss day: fixes every 10 s, and a velocity that is wrong for minutes (the
ground speed and track frozen: 165 deg while the aircraft flies 310 deg). The velocity check
must distrust it although the filter that used it loses the track and restarts, and the height
must not run away behind the outlier gate (a wrong vertical rate, then every baro refused)."""
import math

import numpy as np

from shepf_ros.core.geodesy import Datum, model_ned_to_geodetic, ned_to_geodetic
from shepf_ros.core.model_file import load_model
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.pipeline import EstimationPipeline
from shepf_ros.estimation.samples import (
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    AltitudeSample,
    FixSample,
    VelocitySample,
)
from shepf_ros.io.replay.outputs import estimate_horizontal_ne, horizontal_ne

DATUM = Datum(46.0, 7.2, 10_000.0)
TRUE_V = 250.0 * np.array([math.cos(math.radians(310.0)), math.sin(math.radians(310.0)), 0.0])
WRONG_V = 257.0 * np.array([math.cos(math.radians(165.0)), math.sin(math.radians(165.0)), 0.0])


def _flight(seconds: int = 400, wrong_vertical: float = 0.0, seed: int = 0, velocity=WRONG_V,
            baro_step=(math.inf, 0.0)) -> list:
    """Fixes, baro and velocity every 10 s; ``baro_step`` (t [s], dh [m]): the baro off by dh from t."""
    rng = np.random.default_rng(seed)
    cov = np.diag([10.0**2, 10.0**2, 25.0**2])
    out = []
    for t in np.arange(0.0, seconds, 10.0):
        n, e = TRUE_V[:2] * t + rng.normal(0.0, 5.0, 2)
        lat, lon, _ = ned_to_geodetic(n, e, 0.0, DATUM)
        out.append(FixSample(float(t), float(lat), float(lon), math.nan, covariance_enu=cov,
                             covariance_type=COVARIANCE_TYPE_DIAGONAL_KNOWN))
        step = baro_step[1] if t >= baro_step[0] else 0.0
        out.append(AltitudeSample(float(t), DATUM.h_m + step + rng.normal(0.0, 3.0)))
        out.append(VelocitySample(float(t), velocity + np.array([0.0, 0.0, wrong_vertical])))
    return out


def _run(samples):
    pipeline = EstimationPipeline(EstimatorParams(method="asr_ukf"), model=load_model("aircraft"))
    est = pipeline.run(samples)
    fixes = [s for s in samples if isinstance(s, FixSample)]
    t = np.array([e.t for e in est])
    x = np.array([e.x[:3] for e in est])
    hn, he = estimate_horizontal_ne(*x.T, pipeline.datum, "tangent_plane")
    fn, fe = horizontal_ne([f.lat_deg for f in fixes], [f.lon_deg for f in fixes], pipeline.datum,
                           "tangent_plane")
    tf = np.array([f.stamp for f in fixes])
    late = (tf > 120.0) & (tf <= t[-1])
    err = np.hypot(np.interp(tf[late], t, hn) - fn[late], np.interp(tf[late], t, he) - fe[late])
    _, _, h = model_ned_to_geodetic(*x.T, pipeline.datum, "tangent_plane")
    return pipeline, err, t, h


def test_a_frozen_velocity_is_distrusted_on_sparse_fixes():
    pipeline, err, _, _ = _run(_flight())
    assert pipeline.stats["velocity_disagrees_with_fixes"] > 30  # most of the 40 samples
    # each refused sample's step has the velocity from the fixes instead, counted as distrusted
    distrusted = pipeline.stats["velocity_from_fixes_distrusted"]
    assert distrusted >= pipeline.stats["velocity_disagrees_with_fixes"] - 1
    assert distrusted <= pipeline.stats["velocity_from_fixes"]
    assert np.median(err) < 50.0, np.median(err)  # the wrong velocity: kilometres
    # trusted for its first 40 s (3 disagreements over 15 s; none is refused alone: each agrees
    # with the wrong sample before it, decisions M16), it loses the track a few times then
    assert sum(pipeline.restarts.values()) <= 5, dict(pipeline.restarts)


def test_the_height_comes_back_to_the_baro():
    """The frozen velocity also says -84 m/s vertical (-16512 ft/min, as in the recording)."""
    pipeline, _, t, h = _run(_flight(wrong_vertical=84.0))
    late = t > 200.0
    assert late.any()
    assert np.median(np.abs(h[late] - DATUM.h_m)) < 60.0, np.median(np.abs(h[late] - DATUM.h_m))


def test_a_baro_the_gate_refuses_for_as_long_as_a_lost_track_restarts_the_height():
    """The baro steps up 500 m and stays there (what the gate sees when the height ran away):
    refused as many times in a row as fixes that lose the track, it restarts the filter on the
    baro height, instead of being kept out for good."""
    pipeline, _, t, h = _run(_flight(velocity=TRUE_V, baro_step=(200.0, 500.0)))
    assert pipeline.restarts["height_lost"] == 1, dict(pipeline.restarts)
    late = t > 300.0
    assert np.median(np.abs(h[late] - (DATUM.h_m + 500.0))) < 30.0
