"""EstimationPipeline: scheduling, input interpolation, validity, lateness, noise, datum.

The tests drive the pipeline with a recording estimator (it only logs the calls), so the
schedule and the inputs handed to the estimator can be checked against hand-computed values;
test_pipeline_core.py runs the real core through it.
"""
import math
from dataclasses import replace

import numpy as np
import pytest

from shepf_ros.core.geodesy import Datum
from shepf_ros.core.model_file import load_model
from shepf_ros.core.types import Estimate
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.pipeline import EstimationPipeline
from shepf_ros.estimation.samples import (
    COVARIANCE_TYPE_APPROXIMATED,
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    COVARIANCE_TYPE_KNOWN,
    COVARIANCE_TYPE_UNKNOWN,
    STATUS_NO_FIX,
    AltitudeSample,
    FixSample,
    ImuSample,
    VelocitySample,
)

LAT, LON, ALT = 29.3, 90.9, 7000.0


class Recorder:
    """Stands in for a core estimator: records every call, returns a finite estimate."""

    def __init__(self, model, reject_above=None, fail_at=None, x=None, **kwargs):
        self.kwargs = kwargs
        self.x = x  # fixed state to return (default: n = t)
        self.calls = []
        self.mode_names = model.mode_names
        self.reject_above = reject_above  # measurement altitudes above this are "gated"
        self.fail_at = fail_at

    def initialize_from_fix(self, t, y, u):
        self.calls.append(("init", t, y, np.array(u)))

    def step(self, t, u, y=None, gate=None, held_s=0.0, span_s=0.0):
        self.calls.append(("step", t, y, np.array(u), gate))
        if self.fail_at is not None and t >= self.fail_at:
            raise ValueError("boom")
        rejected = y is not None and self.reject_above is not None and y.h_m > self.reject_above
        m = len(self.mode_names)
        x = np.array([t, 0.0, 0.0, 0.0]) if self.x is None else np.array(self.x, dtype=float)
        return Estimate(t=t, x=x, P=np.eye(4), mode_probabilities=np.ones(m) / m,
                        map_mode=0, mode_names=self.mode_names,
                        diagnostics={"rejected": rejected, "refused": ("fix",) if rejected else ()})


def kinds_of(y):
    """The rows of a Measurement as the pipeline's kinds, for schedule checks."""
    if y is None:
        return None
    return "+".join(k for k, present in (("fix", y.has_fix), ("alt", not math.isnan(y.baro_m)),
                                          ("vel", y.velocity is not None)) if present)


def same_measurement(a, b) -> bool:
    if a is None or b is None:
        return a is b
    arrays = ("fix_var", "velocity", "acceleration")
    scalars = ("lat_deg", "lon_deg", "h_m", "baro_m", "baro_var")
    def eq(u, v):
        return np.array_equal(np.asarray(u, float), np.asarray(v, float), equal_nan=True)
    return (all(eq(getattr(a, k), getattr(b, k)) for k in scalars)
            and all((getattr(a, k) is None) == (getattr(b, k) is None)
                    and (getattr(a, k) is None or eq(getattr(a, k), getattr(b, k))) for k in arrays))


class Factory:
    def __init__(self, **options):
        self.options = options
        self.made = []

    def __call__(self, model, **kwargs):
        est = Recorder(model, **self.options, **kwargs)
        self.made.append(est)
        return est

    @property
    def calls(self):
        return [c for est in self.made for c in est.calls]


@pytest.fixture(scope="module")
def model():
    return load_model()


def make(model, factory=None, **params):
    p = EstimatorParams(**params)
    p.validate()
    factory = factory or Factory()
    return EstimationPipeline(p, model=model, estimator_factory=factory), factory


def fix(t, **kw):
    """A fix at ``t``; by default a little further north each time (a repeated position is stale)."""
    lat, lon, alt = kw.pop("lat", LAT + 1e-5 * t), kw.pop("lon", LON), kw.pop("alt", ALT)
    return FixSample(stamp=t, lat_deg=lat, lon_deg=lon, alt_m=alt, **kw)


def linear_velocity(t):
    """v(t) = (10 + t, 2 t, -1) m/s: linear, so interpolation is exact and the slope is (1, 2, 0)."""
    return np.array([10.0 + t, 2.0 * t, -1.0])


def velocities(t0, t1, dt):
    return [VelocitySample(t, linear_velocity(t)) for t in np.arange(t0, t1 + 1e-9, dt)]


def steps(factory):
    return [c for c in factory.calls if c[0] == "step"]


def test_schedule_grid_and_measurement_steps(model):
    """One step per measurement stamp (fix, altitude, velocity sample), every row of a stamp in
    one step, and the 10 Hz grid in between."""
    pl, f = make(model, rate_hz=10.0, latency_s=0.0)
    for s in velocities(0.0, 3.0, 0.25):
        pl.push(s)
    for s in (fix(1.0), AltitudeSample(1.53, 7001.0), fix(2.0), AltitudeSample(2.0, 7002.0)):
        pl.push(s)
    out = pl.tick(2.25)
    assert f.calls[0][0] == "init" and f.calls[0][1] == 1.0
    times = [c[1] for c in steps(f)]
    expected = [1.1, 1.2, 1.25, 1.3, 1.4, 1.5, 1.53, 1.6, 1.7, 1.75, 1.8, 1.9, 2.0, 2.1, 2.2, 2.25]
    np.testing.assert_allclose(times, expected, atol=1e-9)
    kinds = [kinds_of(c[2]) for c in steps(f)]
    assert kinds == [None, None, "vel", None, None, "vel", "alt", None, None, "vel", None, None,
                     "fix+alt+vel", None, None, "vel"]
    assert [e.diagnostics["source"] for e in out][6] == "altitude"
    assert [e.diagnostics["source"] for e in out][12] == "fix+altitude+velocity"
    assert len(out) == len(expected) and [e.t for e in out] == times


def test_no_time_update_steps_between_measurements_denser_than_the_grid(model):
    """10 Hz velocity off the 10 Hz grid: a step per sample only; a 0.5 s hole is filled on the
    grid, so no two estimates are more than a period apart."""
    pl, f = make(model, rate_hz=10.0, latency_s=0.0)
    stamps = [t for t in np.arange(0.05, 3.0, 0.1) if not 1.3 < t < 1.8]
    for t in stamps:
        pl.push(VelocitySample(t, linear_velocity(t)))
    pl.push(fix(0.05))
    pl.tick(2.95)
    times = [c[1] for c in steps(f)]
    expected = [t for t in stamps if t > 0.05] + [1.3, 1.4, 1.5, 1.6, 1.7, 1.8]
    np.testing.assert_allclose(times, sorted(expected), atol=1e-9)


def test_inputs_interpolated_at_interval_start_from_samples_up_to_its_end(model):
    pl, f = make(model, latency_s=0.0, use_imu=False)
    for s in velocities(0.0, 1.5, 0.25):  # 0, 0.25, ... 1.5
        pl.push(s)
    pl.push(fix(0.6))
    pl.tick(1.45)
    init = f.calls[0]  # samples <= 0.6: the 0.5 one is held (the slope from 0.25 and 0.5)
    np.testing.assert_allclose(init[3], np.r_[linear_velocity(0.5), 1.0, 2.0, 0.0])
    by_t = {round(c[1], 6): c[3] for c in steps(f)}
    # step 0.6 -> 0.7: no sample in (0.5, 0.7]: hold the 0.5 sample
    np.testing.assert_allclose(by_t[0.7], np.r_[linear_velocity(0.5), 1.0, 2.0, 0.0])
    # step 0.7 -> 0.75 (the velocity sample's own step): the 0.75 sample is <= 0.75, so v(0.7)
    # is interpolated (exact for linear v)
    np.testing.assert_allclose(by_t[0.75], np.r_[linear_velocity(0.7), 1.0, 2.0, 0.0])
    # step 0.75 -> 0.8: from the 0.75 sample, held (the slope of the last two)
    np.testing.assert_allclose(by_t[0.8], np.r_[linear_velocity(0.75), 1.0, 2.0, 0.0])


def test_velocity_held_after_the_last_sample_and_imu_used_when_present(model):
    pl, f = make(model, latency_s=0.0)
    for s in velocities(0.0, 1.0, 0.5):
        pl.push(s)
    for t in (0.0, 0.4, 0.8):
        pl.push(ImuSample(t, np.array([t, 0.0, -t])))
    pl.push(fix(0.2))
    pl.tick(1.501)  # a grid step at 1.5 needs the horizon past it (a measurement stamped 1.5 may still come)
    by_t = {round(c[1], 6): c[3] for c in steps(f)}
    # step 0.5 -> 0.6: samples <= 0.6 only: velocity 0.5 and IMU 0.4 held
    np.testing.assert_allclose(by_t[0.6], np.r_[linear_velocity(0.5), 0.4, 0.0, -0.4])
    # step 0.7 -> 0.8: the 0.8 IMU sample counts: IMU interpolated at 0.7; the velocity held since
    # 0.5 is carried on by the IMU at the midpoint 0.6 (interpolated: 0.6) for 0.2 s
    np.testing.assert_allclose(by_t[0.8], np.r_[linear_velocity(0.5) + 0.2 * np.array([0.6, 0.0, -0.6]),
                                               0.7, 0.0, -0.7])
    # step 1.4 -> 1.5: velocity held at the 1.0 sample, carried on 0.4 s by the IMU held at its last
    # sample (0.8); the input acceleration is that held IMU sample
    np.testing.assert_allclose(by_t[1.5], np.r_[linear_velocity(1.0) + 0.4 * np.array([0.8, 0.0, -0.8]),
                                               0.8, 0.0, -0.8])
    pl.tick(2.001)
    by_t = {round(c[1], 6): c[3] for c in steps(f)}
    # step 1.9 -> 2.0: the last IMU sample (0.8) is 1.2 s old, no longer carried on (IMU_FRESH_S):
    # the velocity held at its last sample, the acceleration the slope of the last two
    slope = (linear_velocity(1.0) - linear_velocity(0.5)) / 0.5
    np.testing.assert_allclose(by_t[2.0], np.r_[linear_velocity(1.0), slope])


def flight_samples(t_end=6.0, seed=0):
    rng = np.random.default_rng(seed)
    out = velocities(0.0, t_end, 0.1)
    out += [ImuSample(t + 0.013, np.array([0.1, 0.0, 0.0])) for t in np.arange(0.0, t_end, 0.2)]
    out += [fix(t + 0.02 * rng.standard_normal(), alt=ALT - t) for t in np.arange(0.5, t_end, 1.0)]
    out += [AltitudeSample(t + 0.01, ALT - t) for t in np.arange(0.3, t_end, 0.2)]
    return out


def test_same_samples_same_calls_whatever_arrival_order_and_tick_times(model):
    samples = flight_samples()
    a, fa = make(model, latency_s=0.5)
    a.run(samples)
    b, fb = make(model, latency_s=0.5)
    rng = np.random.default_rng(3)
    arrival = np.array([s.stamp for s in samples]) + rng.uniform(0.0, 0.4, len(samples))  # < latency
    order = np.argsort(arrival)
    next_tick = 0.0
    for k in order:
        while next_tick <= arrival[k]:
            b.tick(next_tick)
            next_tick += 0.137
        assert b.push(samples[k], now=arrival[k]) is None
    b.tick(10.0)  # predicts further than a.run's flush (up to the input timeout): compare a's calls
    assert len(fb.calls) >= len(fa.calls) > 50
    for ca, cb in zip(fa.calls, fb.calls[:len(fa.calls)], strict=True):
        assert ca[0] == cb[0] and ca[1] == cb[1]
        np.testing.assert_array_equal(ca[3], cb[3])
        assert same_measurement(ca[2], cb[2])


def test_iter_run_streams_in_the_given_order_and_flushes_at_the_end(model):
    """iter_run (the replay's driver) yields what run yields for samples in stamp order; in
    record order, a sample older than the horizon is late; an exception raised by the samples
    (Ctrl-C) ends the run without the flush."""
    samples = sorted(flight_samples(), key=lambda s: s.stamp)
    a, fa = make(model, latency_s=0.5)
    b, fb = make(model, latency_s=0.5)
    out_a = a.run(samples)
    out_b = list(b.iter_run(iter(samples)))
    assert len(out_a) > 50 and [e.t for e in out_b] == [e.t for e in out_a]
    assert [c[:2] for c in fb.calls] == [c[:2] for c in fa.calls]
    c, _ = make(model, latency_s=0.5)
    list(c.iter_run(samples[:30] + [VelocitySample(samples[29].stamp - 1.0, np.zeros(3))]))
    assert c.stats["late"] == 1

    def interrupted():
        yield from samples[:40]
        raise KeyboardInterrupt

    d, _ = make(model, latency_s=0.5)
    with pytest.raises(KeyboardInterrupt):
        for _ in d.iter_run(interrupted()):
            pass
    assert d.horizon == max(s.stamp for s in samples[:40]) - 0.5  # not flushed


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


def test_clock_jump_back_clears(model):
    pl, _ = make(model, latency_s=0.0)
    pl.push(VelocitySample(50.0, np.zeros(3)))
    pl.tick(100.0)
    pl.tick(10.0)
    assert pl.stats["clock_jumped_back"] == 1 and pl.horizon == 10.0
    assert pl.push(VelocitySample(10.5, np.zeros(3))) is None
