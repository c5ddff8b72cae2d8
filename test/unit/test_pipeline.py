"""EstimationPipeline: scheduling, input interpolation, arrival order, streaming.

The tests drive the pipeline with a recording estimator (it only logs the calls;
pipeline_helpers.py), so the schedule and the inputs handed to the estimator can be checked
against hand-computed values; test_pipeline_samples.py checks what it does with each sample
(validity, lateness, noise, restarts, datum), test_pipeline_core.py runs the real core through it.
"""
import numpy as np
import pytest
from pipeline_helpers import ALT, fix, kinds_of, linear_velocity, make, same_measurement, steps, velocities

from shepf_ros.core.model_file import load_model
from shepf_ros.estimation.samples import AltitudeSample, ImuSample, VelocitySample


@pytest.fixture(scope="module")
def model():
    return load_model()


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
    # 0.5 is carried on by the IMU integrated from 0.5 to 0.7 (linear: 0.2 s at its mean 0.6)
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


def test_a_velocity_held_across_a_hole_in_the_imu_is_held_not_carried_on_by_one_sample(model):
    """IMU at 20 Hz with a 2 s hole (1.0 -> 3.0) while the velocity is held since 1.0: when the
    IMU comes back the velocity is still held, not moved by the returning acceleration times the
    whole hold (PX4 after a 10 s gap: 8 m/s, the track 20 m off before the next fix); where the
    IMU covers the hold, the carry is its integral (trapezoids over every sample)."""
    pl, f = make(model, latency_s=0.0)
    for s in velocities(0.0, 1.0, 0.5):
        pl.push(s)
    imu_t = np.r_[np.arange(0.0, 1.001, 0.05), np.arange(3.0, 3.501, 0.05)]
    for t in imu_t:
        pl.push(ImuSample(t, np.array([0.8 if t >= 3.0 else 0.2 * t, 0.0, 0.0])))
    pl.push(fix(0.2))
    pl.tick(3.401)
    by_t = {round(c[1], 6): c[3] for c in steps(f)}
    # step 0.9 -> 1.0: the 1.0 velocity sample interpolates; step 1.0 -> 1.1: held, IMU 1.0 held
    # after its sample: the carry is 0 at the sample's own time
    np.testing.assert_allclose(by_t[1.1][:3], linear_velocity(1.0), rtol=1e-12)
    # step 1.2 -> 1.3: carried 0.2 s by the IMU held at 0.2 m/s^2 (its last sample, 1.0)
    np.testing.assert_allclose(by_t[1.3][:3], linear_velocity(1.0) + [0.2 * 0.2, 0.0, 0.0], rtol=1e-12)
    # step 3.1 -> 3.2, the IMU back: the hold since 1.0 spans the hole, so no carry
    np.testing.assert_allclose(by_t[3.2], np.r_[linear_velocity(1.0), 0.8, 0.0, 0.0], rtol=1e-12)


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


def test_clock_jump_back_clears(model):
    pl, _ = make(model, latency_s=0.0)
    pl.push(VelocitySample(50.0, np.zeros(3)))
    pl.tick(100.0)
    pl.tick(10.0)
    assert pl.stats["clock_jumped_back"] == 1 and pl.horizon == 10.0
    assert pl.push(VelocitySample(10.5, np.zeros(3))) is None


def test_a_fix_is_stepped_at_its_stamp_minus_fix_delay(model):
    """fix_delay_s: a fix stamped at reception measured the position that long before; its step
    (and the filter's start) is at stamp - delay, its position unchanged, the velocity samples
    at their own stamps. A delay of latency_s or more would make every fix late: refused."""
    plain, f0 = make(model, rate_hz=10.0, latency_s=0.5)
    delayed, f1 = make(model, rate_hz=10.0, latency_s=0.5, fix_delay_s=0.11)
    for pl in (plain, delayed):
        for s in velocities(0.0, 3.0, 0.25):
            pl.push(s)
        for s in (fix(1.0), fix(2.0)):
            assert pl.push(s) is None
        pl.tick(3.0)
    assert f0.calls[0][1] == 1.0 and f1.calls[0][1] == pytest.approx(0.89)
    fix_steps = [(c[1], c[2]) for c in steps(f1) if kinds_of(c[2]) and "fix" in kinds_of(c[2])]
    assert [t for t, _ in fix_steps] == [pytest.approx(1.89)]
    assert fix_steps[0][1].lat_deg == pytest.approx(fix(2.0).lat_deg, abs=0.0)
    velocity_steps = [c[1] for c in steps(f1) if kinds_of(c[2]) and "vel" in kinds_of(c[2])]
    np.testing.assert_allclose(velocity_steps, np.arange(1.0, 2.5 + 1e-9, 0.25))  # to the horizon
    with pytest.raises(ValueError, match="fix_delay_s 0.5 s must be less than latency_s 0.5 s"):
        make(model, latency_s=0.5, fix_delay_s=0.5)


def test_a_velocity_sample_is_used_at_its_stamp_minus_velocity_delay(model):
    """velocity_delay_s: a receiver's velocity, stamped at reception, is stepped (as a track row
    and as the input) at stamp - delay; the fixes stay at their stamps."""
    pl, f = make(model, rate_hz=10.0, latency_s=0.5, velocity_delay_s=0.2)
    for s in velocities(0.0, 3.0, 0.5):
        pl.push(s)
    pl.push(fix(1.0))
    pl.tick(3.0)
    assert f.calls[0][0] == "init" and f.calls[0][1] == 1.0
    velocity_steps = [c[1] for c in steps(f) if kinds_of(c[2]) == "vel"]
    np.testing.assert_allclose(velocity_steps, [1.3, 1.8, 2.3])  # 1.5, 2.0, 2.5 less 0.2 (horizon 2.5)
    # the step 1.2 -> 1.3 reads v at 1.2 between the samples now at 0.8 and 1.3 (measured at 1.0
    # and 1.5): v(1.4); without the delay it would hold the sample of 1.0 (1.5 not yet in)
    (u,) = [c[3] for c in steps(f) if c[1] == pytest.approx(1.3)]
    np.testing.assert_allclose(u[:3], linear_velocity(1.4))
    with pytest.raises(ValueError, match="velocity_delay_s 0.6 s must be less than latency_s 0.5 s"):
        make(model, latency_s=0.5, velocity_delay_s=0.6)
