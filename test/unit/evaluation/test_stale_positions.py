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


def test_holding_out_a_forward_filled_fix_holds_out_its_repeats():
    """The held-out protocol on the same run: the fix at 30 s is held out (every 5th measured
    fix), so its repeats at 31-35 s are removed with it. Kept, the first of them would reach the
    replay as a new fix 1 s stale (120 m behind: the buffer refuses a repeat only of a fix it was
    given), and the smoother, pulled back to it, misses the held-out fix by ~47 m."""
    from shepf_ros.estimation.model_and_datum import load_configured_model
    from shepf_ros.evaluation.protocol import held_out_mask, measured_fixes, run_holdout

    samples = sorted(_samples(stale=True), key=lambda s: s.stamp)
    removed, held = held_out_mask(samples, "every5", measured_fixes(samples))
    fix_t = {s.stamp: r for s, r in zip(samples, removed, strict=True) if isinstance(s, FixSample)}
    removed_in_run = [t for t, r in fix_t.items() if r and STALE[0] <= t <= STALE[1]]
    assert removed_in_run == [30.0, 31.0, 32.0, 33.0, 34.0, 35.0]
    assert not fix_t[36.0] and not fix_t[29.0]  # the fixes around it stay
    held_t = [s.stamp for s, h in zip(samples, held, strict=True) if h and STALE[0] <= s.stamp <= 40]
    assert held_t == [30.0, 40.0]
    params = EstimatorParams()
    params.validate()
    r = run_holdout(samples, params, load_configured_model(params), "every5")
    i = int(np.argmin(np.abs(r.t - STALE[0])))
    assert r.t[i] == STALE[0]
    assert np.hypot(*(r.predictions["smoother"][i] - r.fixes_ne[i])) < 10.0
