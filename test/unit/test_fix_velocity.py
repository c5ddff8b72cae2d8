"""Velocity derived from the fixes (estimation.fix_velocity) and the pipeline's use of it while
no velocity sample comes.

Oracle: a vehicle moving in a straight line at a constant velocity through the datum at
``T_REF``, its fixes computed from the tangent-plane geodesy (geodesy.ned_to_geodetic): the
least-squares slope of exact samples of a line is the line's velocity, in the axes of the
tangent plane at the newest fix (the datum's, for the fix at ``T_REF``).
"""
import math

import numpy as np
import pytest

from shepf_ros.core.geodesy import Datum, ned_to_geodetic
from shepf_ros.core.model_file import load_model
from shepf_ros.estimation.fix_velocity import FixVelocity
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.pipeline import EstimationPipeline
from shepf_ros.estimation.samples import AltitudeSample, FixSample, VelocitySample

DATUM = Datum(47.45, 8.56, 430.0)
V = np.array([6.0, -8.0, -2.5])  # m/s, NED


def fix_at(t, with_altitude=True, t_ref=0.0):
    """The fix at t [s] of the line through the datum at t_ref."""
    lat, lon, h = ned_to_geodetic(*(V * (t - t_ref)), DATUM)
    alt = float(h) if with_altitude else math.nan
    return FixSample(stamp=t, lat_deg=float(lat), lon_deg=float(lon), alt_m=alt)


def test_slope_of_a_straight_line_is_its_velocity():
    fv = FixVelocity()
    out = [fv.update(fix_at(t, t_ref=5.5)) for t in np.arange(0.0, 6.0, 0.5)]
    assert out[0] is None and out[1] is None  # two fixes are not enough
    np.testing.assert_allclose(out[-1].v_ned, V, atol=1e-6)
    assert out[-1].stamp == 5.5


def test_a_slope_is_the_velocity_at_the_fixes_mean_stamp_and_says_its_lag():
    """Fixes 0.5 s apart of a constant acceleration: the least-squares slope over the 2 s window
    is the velocity at the window's mean stamp (closed form, evenly spaced stamps: V + A (t_mean
    - t_ref)), not at the newest fix, and the sample's lag is the newest stamp less that mean."""
    A = np.array([2.0, -1.0, 0.0])  # m/s^2
    t_ref = 6.0

    def accelerating_fix(t):
        lat, lon, h = ned_to_geodetic(*(V * (t - t_ref) + 0.5 * A * (t - t_ref) ** 2), DATUM)
        return FixSample(stamp=t, lat_deg=float(lat), lon_deg=float(lon), alt_m=float(h))

    fv = FixVelocity(window_s=2.0)
    out = [fv.update(accelerating_fix(t)) for t in np.arange(0.0, t_ref + 0.25, 0.5)][-1]
    window = np.arange(t_ref - 2.0, t_ref + 0.25, 0.5)  # the fixes within 2 s of the newest
    t_mean = float(window.mean())
    assert out.stamp == t_ref
    assert out.lag_s == pytest.approx(t_ref - t_mean, abs=1e-12)
    np.testing.assert_allclose(out.v_ned, V + A * (t_mean - t_ref), atol=1e-5)
    assert not np.allclose(out.v_ned, V, atol=0.5)  # the velocity at the newest fix is 2 m/s away


def test_nan_altitude_takes_the_vertical_from_the_altitude_samples():
    fv = FixVelocity()
    baro_bias = 60.0  # a constant offset cancels in the slope
    for t in np.arange(0.0, 4.0, 0.2):
        fv.add_height(t, DATUM.h_m - V[2] * t + baro_bias)
    v = [fv.update(fix_at(t, with_altitude=False, t_ref=3.0)) for t in (1.0, 2.0, 3.0)][-1]
    # the fixes are put at the (biased) altitude sample's height: distances scale by 1 + bias / R
    np.testing.assert_allclose(v.v_ned, V, rtol=1.5 * baro_bias / 6.371e6, atol=1e-6)
    fv_no_height = FixVelocity()
    v = [fv_no_height.update(fix_at(t, with_altitude=False, t_ref=3.0)) for t in (1.0, 2.0, 3.0)][-1]
    # no height at all: zero vertical; the fixes put at 0 m shrink distances by h / R (430 m: 7e-5)
    np.testing.assert_allclose(v.v_ned, [V[0], V[1], 0.0], rtol=1e-4, atol=1e-6)
    assert not np.allclose(v.v_ned[:2], V[:2], rtol=1e-5, atol=0.0)


def test_sparse_fixes_stretch_the_window_up_to_its_limit():
    fv = FixVelocity(window_s=2.0, min_fixes=3, max_window_s=10.0)
    out = [fv.update(fix_at(t, t_ref=6.0)) for t in (0.0, 3.0, 6.0)]  # never three fixes within 2 s
    np.testing.assert_allclose(out[-1].v_ned, V, atol=1e-6)
    far = FixVelocity(window_s=2.0, min_fixes=3, max_window_s=10.0)
    assert [far.update(fix_at(t)) for t in (0.0, 11.0)][-1] is None  # 11 s back: too old
    sparse = FixVelocity(window_s=2.0, min_fixes=3, max_window_s=10.0)
    out = [sparse.update(fix_at(t, t_ref=12.0)) for t in (0.0, 6.0, 12.0)]  # two in 10 s, 6 s apart
    assert out[0] is None
    np.testing.assert_allclose(out[-1].v_ned, V, atol=1e-6)
    close = FixVelocity(window_s=2.0, min_fixes=3, max_window_s=10.0)
    assert [close.update(fix_at(t)) for t in (0.0, 4.0)][-1] is None  # two fixes 4 s apart: too close


def test_pipeline_derives_the_velocity_only_while_none_is_recorded():
    """Fixes at 1 Hz; velocity samples only from t = 10 s: the filter starts on the derived
    velocity at the third fix, and the derivation stops once recorded samples flow."""
    pipeline = EstimationPipeline(EstimatorParams(method="sr_ukf"), model=load_model("aircraft"))
    samples = [fix_at(float(t)) for t in range(0, 20)]
    samples += [VelocitySample(t, V.copy()) for t in np.arange(10.0, 20.0, 0.5)]
    samples += [AltitudeSample(t, DATUM.h_m - V[2] * t) for t in np.arange(0.0, 20.0, 1.0)]
    out = pipeline.run(samples)
    # initialised at the third fix (t = 2 s: the first derived velocity), its first step a period later
    assert out and out[0].t == pytest.approx(2.1)
    derived = pipeline.stats["velocity_from_fixes"]
    assert derived == 8  # fixes 2 .. 9 s; at 10 s a velocity sample of the fix's stamp withdraws it
    assert pipeline.accepted["velocity"] == 20  # recorded samples only
    # the datum is the fix the filter started on (2 s): the track is the line from there
    start = fix_at(2.0)
    assert (pipeline.datum.lat_deg, pipeline.datum.lon_deg) == (start.lat_deg, start.lon_deg)
    errors = [np.hypot(*(e.x[:2] - V[:2] * (e.t - 2.0))) for e in out]
    assert max(errors) < 1.0, max(errors)


@pytest.mark.parametrize("method", ["sr_ukf", "asr_upf"])
def test_a_rows_own_velocity_replaces_the_one_from_fixes_whatever_the_order_in_the_row(method):
    """Table rows every 10 s, each a fix, an altitude and a velocity of one stamp. Every row's
    velocity comes 10 s after the last, so at each fix the velocity from fixes was added for the
    silence; the row's own velocity then withdraws it. Oracle: the same rows with the velocity
    first (no silence at any fix) give the same estimates, and no velocity from fixes is used.
    The row velocities are the line's plus a 5 m/s error that the fixes do not have: a velocity
    from fixes left in would pull the estimates apart."""
    rng = np.random.default_rng(2)
    stamps = np.arange(0.0, 300.0, 10.0)
    rows = [(fix_at(float(t)), AltitudeSample(float(t), DATUM.h_m - V[2] * t),
             VelocitySample(float(t), V + np.r_[rng.normal(0.0, 5.0, 2), 0.0])) for t in stamps]
    runs = []
    for velocity_first in (False, True):
        order = (2, 0, 1) if velocity_first else (0, 1, 2)
        samples = [row[i] for row in rows for i in order]
        params = EstimatorParams(method=method, rate_hz=1.0)
        pipeline = EstimationPipeline(params, model=load_model("aircraft"))
        runs.append((pipeline.run(samples), pipeline.stats["velocity_from_fixes"]))
    (a, derived_a), (b, derived_b) = runs
    assert derived_a == derived_b == 0
    assert len(a) == len(b) > 250
    np.testing.assert_allclose([e.x for e in a], [e.x for e in b], rtol=0, atol=1e-9)


def test_velocity_check_needs_15_s_of_disagreement_to_lose_and_of_agreement_to_regain_trust():
    from shepf_ros.estimation.fix_velocity import CHECK_S, VelocityCheck

    check = VelocityCheck()
    truth = np.array([60.0, 0.0, 0.0])
    wrapped = np.array([0.0, 60.0, 0.0])  # 90 deg off: a difference of 85 m/s > 10 + 30

    def compare(t, recorded, derived=truth):
        check.derived = VelocitySample(t, derived)
        return check.trusts(VelocitySample(t, recorded))

    assert all(compare(t, truth) for t in range(0, 10))
    # a jump in the fixes spoils the derived velocity for a few seconds only: still trusted
    assert all(compare(t, truth, derived=np.array([60.0, 2000.0, 0.0])) for t in range(10, 14))
    assert compare(14, truth)
    # a persistently wrong input: distrusted once it has disagreed for CHECK_S
    verdicts = [compare(t, wrapped) for t in range(15, 40)]
    first_distrust = 15 + verdicts.index(False)
    assert first_distrust == 15 + CHECK_S and not any(verdicts[verdicts.index(False):])
    # and trusted again after as long an agreement
    verdicts = [compare(t, truth) for t in range(40, 70)]
    assert 40 + verdicts.index(True) == 40 + CHECK_S
    # far from any derived velocity (no fix within 1 s): no vote
    check.derived = VelocitySample(100.0, truth)
    assert all(check.trusts(VelocitySample(t, wrapped)) for t in np.arange(102.0, 140.0, 1.0))


@pytest.mark.parametrize("method", ["sr_ukf", "asr_upf"])
def test_velocity_samples_that_come_seconds_after_the_fixes_they_precede_change_nothing(method):
    """A bag played at 10x on a busy machine: the velocity topic (10 Hz) comes 3.5 s of stamps
    behind the fixes (1 Hz), within the 5 s the pipeline waits. At each fix the newest velocity
    sample is then 3.5 s old, so a velocity from fixes is added for the silence; the samples that
    come next show there was none, and withdraw it. Oracle: the same samples in stamp order give
    the same estimates, and no velocity from fixes is used. The velocity samples carry a 0.5 m/s
    noise the fixes do not: a velocity from fixes left in would pull the estimates apart."""
    rng = np.random.default_rng(3)
    samples = []
    for t in np.arange(0.0, 120.0, 0.1):
        t = round(float(t), 3)
        if abs(t - round(t)) < 1e-9:
            samples += [fix_at(t), AltitudeSample(t, DATUM.h_m - V[2] * t)]
        samples.append(VelocitySample(t, V + rng.normal(0.0, 0.5, 3)))
    params = EstimatorParams(method=method, rate_hz=10.0, latency_s=5.0)
    in_order = EstimationPipeline(params, model=load_model("aircraft"))
    a = in_order.run(samples)
    delayed = EstimationPipeline(params, model=load_model("aircraft"))
    b = []
    arrival = sorted(samples, key=lambda s: s.stamp + (3.5 if isinstance(s, VelocitySample) else 0.0))
    for s in arrival:
        now = s.stamp + (3.5 if isinstance(s, VelocitySample) else 0.0)
        assert delayed.push(s, now) is None
        b += delayed.tick(now)
    b += delayed.tick(samples[-1].stamp + params.latency_s)  # the flush of run()
    assert in_order.stats["velocity_from_fixes"] == delayed.stats["velocity_from_fixes"] == 0
    assert len(a) == len(b) > 1000
    np.testing.assert_allclose([e.x for e in a], [e.x for e in b], rtol=0, atol=1e-9)
