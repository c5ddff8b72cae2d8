"""One velocity sample far off the fixes' motion, between right ones (the Toulouse calibration
flight's rows that its source interpolated across a wrapped track byte: 5 s rows, a track 100 deg
off for one row). The velocity check keeps its trust (one disagreement is not a wrong input),
but that one sample is refused: used as the input over the next 5 s it carried the track
hundreds of metres off, the next two fixes were refused and the filter restarted. Where the
fixes are the odd ones (a stale position spoils the velocity derived from them), the right
samples are kept (decisions M16)."""
import math

import numpy as np
import pytest

from shepf_ros.core.geodesy import Datum, ned_to_geodetic
from shepf_ros.core.model_file import load_model
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.pipeline import EstimationPipeline
from shepf_ros.estimation.samples import COVARIANCE_TYPE_DIAGONAL_KNOWN, FixSample, VelocitySample
from shepf_ros.io.replay.outputs import estimate_horizontal_ne

DATUM = Datum(43.6, 1.37, 1500.0)
SPEED = 80.0  # [m/s]
PERIOD = 5.0  # [s] between rows
WRONG_AT = (60.0, 125.0, 200.0, 260.0, 330.0)  # [s] the rows whose track is 104 deg off


def _velocity(track_deg: float, turn_rate_deg_s: float, t: float) -> np.ndarray:
    psi = math.radians(track_deg + turn_rate_deg_s * t)
    return SPEED * np.array([math.cos(psi), math.sin(psi), 0.0])


def _flight(turn_rate_deg_s: float = 0.0, wrong: tuple = WRONG_AT, seed: int = 1, stale_at: float = -1.0):
    """Rows every 5 s: a fix (10 m noise, reported) and the velocity, and a velocity 2.5 s after
    each, for 400 s, flying 31 deg (turning at ``turn_rate_deg_s``); the velocity of the rows at
    ``wrong`` points 104 deg off; the fix at ``stale_at`` repeats the position of 15 s before
    (a receiver's stale position, 1.2 km behind)."""
    rng = np.random.default_rng(seed)
    cov = np.diag([10.0**2, 10.0**2, 25.0**2])
    out, truth = [], []
    ne = np.zeros(2)
    dt = 0.05
    for k in range(int(400.0 / dt) + 1):
        t = k * dt
        if k % int(PERIOD / dt) == 0:
            truth.append((t, *ne))
            at = truth[-4][1:] if abs(t - stale_at) < 1e-6 else ne
            lat, lon, h = ned_to_geodetic(*(at + rng.normal(0.0, 10.0, 2)), -DATUM.h_m + 1500.0, DATUM)
            out.append(FixSample(t, float(lat), float(lon), float(h), covariance_enu=cov,
                                 covariance_type=COVARIANCE_TYPE_DIAGONAL_KNOWN))
            track = 31.0 + (104.0 if any(abs(t - w) < 1e-6 for w in wrong) else 0.0)
            out.append(VelocitySample(t, _velocity(track, turn_rate_deg_s, t)))
        elif k % int(PERIOD / dt) == int(PERIOD / dt) // 2:  # and one between the rows, never compared
            out.append(VelocitySample(t, _velocity(31.0, turn_rate_deg_s, t)))
        ne = ne + _velocity(31.0, turn_rate_deg_s, t + dt / 2)[:2] * dt
    return out, np.array(truth)


def _run(samples, truth):
    pipeline = EstimationPipeline(EstimatorParams(), model=load_model("aircraft"))
    est = pipeline.run(samples)
    t = np.array([e.t for e in est])
    n, e = estimate_horizontal_ne(*np.array([e.x[:3] for e in est]).T, pipeline.datum, "tangent_plane")
    err = np.hypot(np.interp(truth[:, 0], t, n) - truth[:, 1], np.interp(truth[:, 0], t, e) - truth[:, 2])
    return pipeline, err


def test_one_velocity_sample_far_off_the_fixes_is_refused_and_the_track_kept():
    pipeline, err = _run(*_flight())
    assert pipeline.stats["velocity_disagrees_with_fixes"] == len(WRONG_AT)
    # the input stays trusted: the fixes' velocity stands in for those samples only
    assert pipeline.stats["velocity_from_fixes_distrusted"] == len(WRONG_AT)
    assert sum(pipeline.restarts.values()) == 0, dict(pipeline.restarts)
    assert pipeline.stats["fix_gated"] == 0
    assert np.max(err[1:]) < 40.0, np.max(err[1:])  # used, each wrong sample took it 300+ m off


@pytest.mark.parametrize("turn_rate_deg_s", [3.0, -3.0])
def test_a_right_velocity_in_a_rate_one_turn_is_not_refused(turn_rate_deg_s):
    """The velocity derived from 5 s fixes lags the turn by half their interval; the right
    velocity must still agree with it."""
    pipeline, err = _run(*_flight(turn_rate_deg_s, wrong=()))
    assert pipeline.stats["velocity_disagrees_with_fixes"] == 0
    assert sum(pipeline.restarts.values()) == 0, dict(pipeline.restarts)
    assert np.median(err) < 15.0, np.median(err)


def test_a_stale_fix_that_spoils_the_derived_velocity_refuses_no_right_sample():
    """The stale fix 1.2 km behind makes the velocity derived at it ~240 m/s backwards; the
    row's own velocity is far from that but agrees with the sample before it: kept."""
    pipeline, _ = _run(*_flight(wrong=(), stale_at=200.0))
    assert pipeline.stats["velocity_disagrees_with_fixes"] == 0
    assert pipeline.stats["fix_gated"] >= 1  # the stale fix itself is refused
