"""EstimationPipeline, sample by sample: validity, lateness, noise, rate limits, restarts, datum.

With the recording estimator of pipeline_helpers.py (it only logs the calls); the schedule and
the inputs are test_pipeline.py's.
"""
import math
from dataclasses import replace

import numpy as np
import pytest
from pipeline_helpers import (
    ALT,
    LAT,
    Factory,
    fix,
    make,
    steps,
    velocities,
)

from shepf_ros.core.geodesy import Datum
from shepf_ros.core.model_file import load_model
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.pipeline import EstimationPipeline
from shepf_ros.estimation.samples import (
    COVARIANCE_TYPE_APPROXIMATED,
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    COVARIANCE_TYPE_KNOWN,
    COVARIANCE_TYPE_UNKNOWN,
    STATUS_NO_FIX,
    AltitudeSample,
    ImuSample,
    VelocitySample,
)


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_late_future_and_bad_stamps_are_counted(model):
    pl, _ = make(model, latency_s=0.2, future_tolerance_s=1.0)
    pl.tick(5.0)  # horizon 4.8
    assert pl.push(VelocitySample(4.7, np.zeros(3))) == "late"
    assert pl.push(VelocitySample(4.8, np.zeros(3))) == "late"
    assert pl.push(VelocitySample(4.9, np.zeros(3))) is None
    assert pl.push(fix(6.5)) == "future_stamp"
    assert pl.push(fix(5.9)) is None
    assert pl.push(fix(8.0, ), now=7.5) is None
    assert pl.push(fix(math.nan)) == "bad_stamp"
    assert pl.stats["late"] == 2 and pl.stats["future_stamp"] == 1 and pl.stats["bad_stamp"] == 1


@pytest.mark.parametrize("sample, reason", [
    (fix(1.0, status=STATUS_NO_FIX), "fix_no_fix"),
    (fix(1.0, status=-2), "fix_no_fix"),  # Jazzy's default-constructed NavSatStatus
    (fix(1.0, lat=math.nan), "fix_not_finite"),
    (fix(1.0, lon=math.inf), "fix_not_finite"),
    (fix(1.0, alt=-math.inf), "fix_not_finite"),  # (a NaN altitude is "none": accepted)
    (fix(1.0, lat=999.0), "fix_out_of_range"),
    (fix(1.0, lon=-180.5), "fix_out_of_range"),
    (AltitudeSample(1.0, math.nan), "altitude_not_finite"),
    (VelocitySample(1.0, np.array([1.0, math.nan, 0.0])), "velocity_not_finite"),
    (ImuSample(1.0, np.array([math.inf, 0.0, 0.0])), "imu_not_finite"),
])
def test_invalid_samples_rejected(model, sample, reason):
    pl, _ = make(model)
    assert pl.push(sample) == reason
    assert pl.stats[reason] == 1 and pl.buffered == 0


def test_edge_fix_accepted(model):
    pl, _ = make(model)
    assert pl.push(fix(1.0, lat=-90.0, lon=180.0)) is None
    assert pl.push(fix(1.5, alt=math.nan)) is None  # REP 145: no altitude, a horizontal fix


def fix_variances(model, sample, **params):
    pl, f = make(model, latency_s=0.0, **params)
    pl.push(VelocitySample(0.0, np.array([100.0, 0.0, 0.0])))
    pl.push(sample)
    pl.tick(2.0)
    return f.calls[0][2].fix_var, pl


def test_fix_noise_by_covariance_type(model):
    cov = np.array([[1.0, 0.5, 0.1], [0.5, 4.0, 0.2], [0.1, 0.2, 9.0]])  # ENU m^2
    r, _ = fix_variances(model, fix(1.0, covariance_enu=cov, covariance_type=COVARIANCE_TYPE_UNKNOWN))
    assert r is None  # not reported: the model file's R0 serves
    r, _ = fix_variances(model, fix(1.0))
    assert r is None
    known = (COVARIANCE_TYPE_APPROXIMATED, COVARIANCE_TYPE_DIAGONAL_KNOWN, COVARIANCE_TYPE_KNOWN, None)
    for cov_type in known:
        r, _ = fix_variances(model, fix(1.0, covariance_enu=cov, covariance_type=cov_type))
        np.testing.assert_array_equal(r, [4.0, 1.0, 9.0])  # north = ENU y, east = ENU x, up
    r, pl = fix_variances(model, fix(1.0, covariance_enu=np.diag([math.nan, 1.0, 1.0])))
    np.testing.assert_array_equal(r, [1.0, math.nan, 1.0])  # the bad east entry is "not reported"
    assert pl.stats["fix_covariance_invalid"] == 1
    r, _ = fix_variances(model, fix(1.0, covariance_enu=np.diag([-1.0, 0.0, math.inf])))
    assert r is None


def test_altitude_noise_and_gate(model):
    f = Factory(reject_above=7100.0)
    pl, _ = make(model, f, latency_s=0.0, rejection_probability=0.001)
    for s in velocities(0.0, 3.0, 0.1):
        pl.push(s)
    pl.push(fix(0.5))
    pl.push(AltitudeSample(1.05, 7000.0))
    pl.push(AltitudeSample(1.25, 7000.0, var_m2=0.25))
    pl.push(fix(2.05, alt=7200.0))  # "gated" by the recorder
    pl.tick(3.0)
    meas = [c for c in steps(f) if c[2] is not None and c[2].velocity is None]
    assert meas[0][2].baro_var is None and meas[0][4] == 0.001  # PointStamped: no variance reported
    assert meas[1][2].baro_var == 0.25
    assert meas[2][2].has_fix and meas[2][4] == 0.001
    assert pl.stats["fix_gated"] == 1 and pl.stats["altitude_gated"] == 0
    pl2, f2 = make(model, latency_s=0.0, rejection_probability=0.0)
    for s in velocities(0.0, 1.0, 0.1):
        pl2.push(s)
    pl2.push(fix(0.5))
    pl2.tick(1.0)
    assert all(c[4] is None for c in steps(f2))  # 0 = fuse everything


def test_repeated_fix_dropped_when_moving_kept_when_standing_still(model):
    """ADS-B forward-fill: the same position again while the velocity says 13 m/s is stale."""
    pl, f = make(model, latency_s=0.0)
    for s in velocities(0.0, 4.0, 0.1):
        pl.push(s)
    assert pl.push(fix(1.0)) is None
    assert pl.push(fix(2.0, lat=LAT + 1e-5)) == "fix_repeated"  # the 1.0 position, 1 s and 10 m later
    assert pl.push(fix(3.0)) is None
    assert pl.stats["fix_repeated"] == 1
    still, _ = make(model, latency_s=0.0)
    for t in np.arange(0.0, 4.0, 0.1):
        still.push(VelocitySample(t, np.array([0.1, 0.0, 0.0])))  # 0.1 m/s: 0.1 m in a second
    assert [still.push(fix(t, lat=LAT)) for t in (1.0, 2.0, 3.0)] == [None, None, None]


def test_burst_rate_limited(model):
    pl, f = make(model, latency_s=0.0, max_measurement_rate_hz=25.0)
    for s in velocities(0.0, 4.0, 0.1):
        pl.push(s)
    pl.push(fix(1.0))
    burst = [fix(3.0 + 1e-4 * k) for k in range(1000)]
    for s in burst:
        assert pl.push(s) is None
    pl.tick(4.0)
    fused = [c[1] for c in steps(f) if c[2] is not None and c[2].has_fix]
    np.testing.assert_allclose(fused, [3.0, 3.04, 3.08], atol=1e-9)
    assert pl.stats["fix_rate_limited"] == 997


def test_buffer_limit(model):
    pl, _ = make(model, buffer_limit=10)
    reasons = [pl.push(VelocitySample(1.0 + k, np.zeros(3))) for k in range(12)]
    assert reasons == [None] * 10 + ["buffer_full"] * 2


def test_waits_for_velocity_then_restarts_after_input_timeout(model):
    pl, f = make(model, latency_s=0.0, input_timeout_s=0.95)
    pl.push(fix(0.5))  # no velocity yet
    for s in velocities(0.8, 2.0, 0.1):
        pl.push(s)
    pl.push(fix(1.0))
    pl.tick(3.5)  # velocity ends at 2.0: steps up to 2.9, stale at 3.0
    assert pl.stats["fix_waiting_for_velocity"] == 1
    assert pl.stats["input_timeout"] == 1 and not pl.initialized
    assert max(c[1] for c in steps(f)) == pytest.approx(2.9)
    assert pl.tick(5.0) == []
    for s in velocities(6.0, 8.0, 0.1):
        pl.push(s, now=s.stamp)
    pl.push(fix(6.5), now=6.5)
    pl.tick(7.0)
    assert pl.initialized and pl.stats["initializations"] == 2


def test_a_restarted_filter_adopts_the_stopped_ones_source_noise_a_new_recording_does_not(model):
    """The input timeout stops the filter; the next start takes its noise estimates of the
    sources (the stopped estimator's ``source_noise``), the first start none; after the clock
    jumped back (a new recording) there is nothing to adopt."""
    pl, f = make(model, latency_s=0.0, input_timeout_s=0.95)
    for s in velocities(0.0, 2.0, 0.1):
        pl.push(s)
    pl.push(fix(0.5))
    pl.tick(3.5)
    assert pl.stats["input_timeout"] == 1 and not pl.initialized
    for s in velocities(6.0, 8.0, 0.1):
        pl.push(s, now=s.stamp)
    pl.push(fix(6.5), now=6.5)
    pl.tick(7.0)
    first, second = f.made
    assert not [c for c in first.calls if c[0] == "adopt"]
    assert [c for c in second.calls if c[0] == "adopt"] == [("adopt", first.source_noise)]
    pl.tick(-100.0)  # the clock jumped back: a new recording
    for s in velocities(-99.0, -97.0, 0.1):
        pl.push(s, now=s.stamp)
    pl.push(fix(-98.5), now=-98.5)
    pl.tick(-98.0)
    assert len(f.made) == 3 and not [c for c in f.made[2].calls if c[0] == "adopt"]


def test_altitude_before_initialization_counted(model):
    pl, _ = make(model, latency_s=0.0)
    pl.push(AltitudeSample(0.5, ALT))
    pl.tick(1.0)
    assert pl.stats["altitude_before_init"] == 1


def test_estimator_error_restarts_without_returning_it(model):
    pl, f = make(model, Factory(fail_at=1.5), latency_s=0.0)
    for s in velocities(0.0, 3.0, 0.1):
        pl.push(s)
    pl.push(fix(1.0))
    out = pl.tick(3.0)
    assert [round(e.t, 6) for e in out] == [1.1, 1.2, 1.3, 1.4]
    assert pl.stats["estimator_error"] == 1 and pl.last_error == "boom" and not pl.initialized


def test_datum_priority_parameter_model_first_fix(model):
    pl, f = make(model, datum=[10.0, 20.0, 30.0], latency_s=0.0)
    assert pl.datum == Datum(10.0, 20.0, 30.0)
    pl2, f2 = make(model, latency_s=0.0)
    assert pl2.datum == model.datum
    pl3 = EstimationPipeline(EstimatorParams(latency_s=0.0), model=replace(model, datum=None),
                             estimator_factory=Factory())
    assert pl3.datum is None
    pl3.push(VelocitySample(0.9, np.array([1.0, 0.0, 0.0])))
    pl3.push(fix(1.0, lat=1.5, lon=2.5, alt=3.5))
    pl3.tick(2.0)
    assert pl3.datum == Datum(1.5, 2.5, 3.5)
    assert pl3._factory.made[0].kwargs["datum"] == Datum(1.5, 2.5, 3.5)
    pl3.set_datum([4.0, 5.0, 6.0])
    assert pl3.datum == Datum(4.0, 5.0, 6.0) and not pl3.initialized
    pl3.set_datum([])
    assert pl3.datum is None
    pl.reset(keep_datum=True)
    assert pl.datum == Datum(10.0, 20.0, 30.0) and pl.stats["resets"] == 1


def test_factory_receives_the_parameters(model):
    pl, f = make(model, method="sr_ukf", particles=77, seed=5, forgetting_factor=0.8, resampling="residual",
                 latency_s=0.0)
    pl.push(VelocitySample(0.9, np.array([1.0, 0.0, 0.0])))
    pl.push(fix(1.0))
    pl.tick(1.0)
    kw = f.made[0].kwargs
    assert (kw["method"], kw["particles"], kw["seed"], kw["forgetting_factor"], kw["resampling"]) == (
        "sr_ukf", 77, 5, 0.8, "residual")
    pl, f = make(model, latency_s=0.0)  # defaults: the model file's
    pl.push(VelocitySample(0.9, np.array([1.0, 0.0, 0.0])))
    pl.push(fix(1.0))
    pl.tick(1.0)
    assert f.made[0].kwargs["forgetting_factor"] is None and f.made[0].kwargs["resampling"] is None
