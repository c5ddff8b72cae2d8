"""EstimationPipeline with the real core on a simulated flight, against an independent direct drive."""
from dataclasses import replace

import numpy as np
import pytest

from shepf_ros.core.model_file import load_model
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.pipeline import MERGE_EPS_S, EstimationPipeline
from shepf_ros.estimation.samples import FixSample, ImuSample, VelocitySample


@pytest.fixture(scope="module")
def model():
    return load_model()


def _rmse(estimates, flight):
    t = np.array([e.t for e in estimates])
    x = np.array([e.x for e in estimates])
    truth = np.column_stack([np.interp(t, flight.t, flight.x_true[:, i]) for i in range(3)])
    return np.sqrt(np.mean((x[:, :3] - truth) ** 2, axis=0))


def _direct_drive(flight, model):
    """Independent oracle: one core step per measurement with the latest velocity and IMU."""
    from shepf_ros.core.estimators import make_estimator
    from shepf_ros.core.types import Measurement

    est = make_estimator(model, "sr_ukf")
    v, a, out = None, np.zeros(3), []
    for s in flight.samples():
        if isinstance(s, VelocitySample):
            v = s.v_ned
        elif isinstance(s, ImuSample):
            a = s.a_ned
        elif v is not None and isinstance(s, FixSample):
            y = Measurement.fix(s.lat_deg, s.lon_deg, s.alt_m, np.array([9.0, 9.0, 25.0]))
            if est.initialized:
                out.append(est.step(s.stamp, np.r_[v, a], y))
            else:
                est.initialize_from_fix(s.stamp, y, np.r_[v, a])
        elif v is not None and est.initialized:
            out.append(est.step(s.stamp, np.r_[v, a], Measurement.baro(s.alt_m, 4.0)))
    return out


def test_real_core_through_the_pipeline_matches_a_direct_drive(model):
    """The real SR-UKF on a shortened, jittered simulated base turn: the pipeline's estimates
    at the measurement stamps are as good as stepping the core directly at each measurement
    (so buffering, interpolation and noise handling add no error), and no two estimates are more
    than a 10 Hz period apart."""
    from shepf_ros.sim.simulator import SimConfig, simulate_flight

    flight = simulate_flight(replace(SimConfig().scaled(0.3), stamp_jitter_s=0.02), seed=4)
    params = EstimatorParams(method="sr_ukf", rejection_probability=0.0)
    out = EstimationPipeline(params, model=model).run(flight.samples())
    measured = [e for e in out if e.diagnostics["source"] != "predict"]
    direct = _rmse(_direct_drive(flight, model), flight)
    assert np.all(_rmse(measured, flight) <= 1.05 * direct + 0.2), (_rmse(measured, flight), direct)
    assert np.all(direct < 30.0)  # the oracle itself tracks (a frame mix-up gives hundreds of m)
    t = np.array([e.t for e in out])
    assert np.all(np.diff(t) >= 0) and np.diff(t).max() <= 0.1 + MERGE_EPS_S  # never more than a period apart


def test_arrival_order_and_tick_times_do_not_change_the_estimates(model):
    """Live (samples in a jittered arrival order, a tick before each) gives what the offline
    run (stamp order) gives, bit for bit: on a jittered flight, with velocity holds carried on
    by the IMU, whatever the buffers held when they were pruned."""
    from shepf_ros.sim.simulator import SimConfig, simulate_flight

    flight = simulate_flight(replace(SimConfig().scaled(0.3), stamp_jitter_s=0.03), seed=3)
    params = EstimatorParams(method="sr_ukf", latency_s=3.0)
    samples = list(flight.samples())
    arrival = np.array([s.stamp for s in samples]) + np.random.default_rng(1).uniform(0, 0.05, len(samples))
    offline = EstimationPipeline(params, model=model).run(samples)
    live_pipeline, live = EstimationPipeline(params, model=model), []
    for i in np.argsort(arrival):
        live += live_pipeline.tick(arrival[i])
        live_pipeline.push(samples[i])
    live += live_pipeline.tick(arrival.max() + params.latency_s)
    assert live_pipeline.stats["late"] == 0 and len(live) >= len(offline)
    np.testing.assert_array_equal([e.x for e in live[:len(offline)]], [e.x for e in offline])


@pytest.mark.parametrize("fix_period_s, expected_restart_s", [(1.0, 34.0), (5.0, 35.0)])
def test_a_2_km_jump_in_the_fixes_is_a_lost_track_restarted_on_them(fix_period_s, expected_restart_s):
    """A straight flight at 60 m/s north whose fixes jump 2 km east at 30 s (and stay there):
    5 refused fixes in a row (1 Hz) or two spanning track_loss_s = 4 s (fixes 5 s apart) are a
    lost track, counted once; the filter restarts on the fix that showed it and follows the
    shifted fixes."""
    from shepf_ros.core.geodesy import Datum, ned_to_geodetic

    datum = Datum(47.0, 8.0, 1000.0)
    v = np.array([60.0, 0.0, 0.0])
    rng = np.random.default_rng(0)
    samples = [VelocitySample(t, v.copy()) for t in np.arange(0.0, 60.0, 0.1)]
    for t in np.arange(0.0, 60.0, fix_period_s):
        east = 2000.0 if t >= 30.0 else 0.0
        lat, lon, h = ned_to_geodetic(v[0] * t + rng.normal(0, 3), east + rng.normal(0, 3), -1000.0, datum)
        samples.append(FixSample(stamp=float(t), lat_deg=float(lat), lon_deg=float(lon), alt_m=float(h)))
    pipeline = EstimationPipeline(EstimatorParams(method="sr_ukf"), model=load_model("aircraft"))
    out = pipeline.run(samples)
    assert dict(pipeline.restarts) == {"track_lost": 1}
    assert pipeline.last_restart == f"track_lost at t={expected_restart_s:.3f} s"
    assert expected_restart_s not in [e.t for e in out]  # no estimate from the lost track at that fix
    after = [e for e in out if e.t > expected_restart_s + 2 * fix_period_s]
    assert after and all(abs(e.x[1] - 2000.0) < 30.0 for e in after)
    before = [e for e in out if e.t < 30.0]
    assert all(abs(e.x[1]) < 30.0 for e in before)


def test_general_aircraft_model_names_the_simulated_modes():
    """The default aircraft model (no procedure) on the simulated base turn (descent, turn in the
    descent, descent, level-off; the simulator has no climb): its MAP mode agrees with the
    simulator's true mode, mapped onto straight / turning x level / descent, >= 90 % of the time."""
    from shepf_ros.sim.simulator import SimConfig, simulate_flight

    flight = simulate_flight(SimConfig().scaled(0.3), seed=5)
    pipeline = EstimationPipeline(EstimatorParams(method="sr_ukf"), model=load_model("aircraft"))
    out = pipeline.run(flight.samples())
    lateral = {"HH": "STRAIGHT", "TN": "TURN"}
    vertical = {"CH": "LEVEL", "DT": "DESCENT"}
    names = [f"{lateral[m[:2]]}_{vertical[m[3:]]}" for m in flight.mode_names]
    t = np.array([e.t for e in out])
    k = np.clip(np.searchsorted(flight.t, t, side="right") - 1, 0, len(flight.t) - 1)
    truth = np.array(names)[flight.mode_true[k]]
    estimated = np.array([e.map_mode_name for e in out])
    assert set(truth) == {"STRAIGHT_DESCENT", "TURN_DESCENT", "STRAIGHT_LEVEL"}
    agreement = float(np.mean(truth == estimated))
    assert agreement >= 0.90, agreement


def test_nan_altitude_fixes_are_horizontal_updates(model):
    """The same simulated flight with and without the fixes' altitude (REP 145: NaN = none):
    without it the filter starts on the baro height, every fix update has one row less (no
    height row), and the fixes still correct the horizontal position as well as with their
    altitude (within 20 % + 0.2 m)."""
    from shepf_ros.sim.simulator import SimConfig, simulate_flight

    flight = simulate_flight(SimConfig().scaled(0.3), seed=6)
    params = EstimatorParams(method="sr_ukf")

    def run(fix_altitude):
        samples = [replace(s, alt_m=fix_altitude(s)) if isinstance(s, FixSample) else s
                   for s in flight.samples()]
        pipeline = EstimationPipeline(params, model=model)
        return pipeline, pipeline.run(samples)

    with_alt_pl, with_alt = run(lambda s: s.alt_m)
    nan_pl, no_alt = run(lambda s: float("nan"))
    assert nan_pl.stats["started_on_baro_height"] == 1 and with_alt_pl.stats["started_on_baro_height"] == 0
    assert no_alt and all(np.isfinite(e.x).all() for e in no_alt)

    def fix_rows(out):
        return {e.t: e.diagnostics["rows"] for e in out if "fix" in e.diagnostics["source"]}

    rows_with, rows_without = fix_rows(with_alt), fix_rows(no_alt)
    common = sorted(set(rows_with) & set(rows_without))
    assert len(common) > 100 and all(rows_with[t] - rows_without[t] == 1 for t in common)
    horizontal = [float(np.sqrt(np.mean(_rmse(out, flight)[:2] ** 2))) for out in (with_alt, no_alt)]
    assert horizontal[1] <= 1.2 * horizontal[0] + 0.2, horizontal


def _straight_flight(first_fix_east_m: float, second_fix_east_m: float = 0.0):
    """60 m/s north for 60 s, fixes every 10 s (the Swiss day's rows), 3 m noise; the first fix
    (or the second) displaced east by the given metres: a stale or wrong position."""
    from shepf_ros.core.geodesy import Datum, ned_to_geodetic

    datum = Datum(47.0, 8.0, 1000.0)
    v = np.array([60.0, 0.0, 0.0])
    rng = np.random.default_rng(3)
    samples = [VelocitySample(t, v.copy()) for t in np.arange(0.0, 60.0, 1.0)]
    for k, t in enumerate(np.arange(0.0, 60.0, 10.0)):
        east = first_fix_east_m if k == 0 else second_fix_east_m if k == 1 else 0.0
        lat, lon, h = ned_to_geodetic(v[0] * t + rng.normal(0, 3), east + rng.normal(0, 3), -1000.0, datum)
        samples.append(FixSample(stamp=float(t), lat_deg=float(lat), lon_deg=float(lon), alt_m=float(h)))
    return samples


def test_a_start_refused_by_its_first_fix_restarts_on_that_fix():
    """A first fix 1.4 km off (a stale position): the next fix, refused by the gate against it,
    refutes the start (the filter has seen one fix: the newer one wins), and the filter restarts
    on it at once (counted ``start_refuted``), instead of holding the wrong start until its
    uncertainty reaches the fixes."""
    pipeline = EstimationPipeline(EstimatorParams(method="sr_ukf", rate_hz=1.0), model=load_model("aircraft"))
    from shepf_ros.core.geodesy import geodetic_to_ned

    samples = _straight_flight(1400.0)
    out = pipeline.run(samples)
    assert dict(pipeline.restarts) == {"start_refuted": 1}
    assert pipeline.last_restart == "start_refuted at t=10.000 s"
    last_fix = [s for s in samples if isinstance(s, FixSample)][-1]  # on the true line, in the track's frame
    east = float(geodetic_to_ned(last_fix.lat_deg, last_fix.lon_deg, last_fix.alt_m, pipeline.datum)[1])
    after = [e for e in out if e.t >= 11.0]
    assert after and all(abs(e.x[1] - east) < 30.0 for e in after)


def test_a_confirmed_start_keeps_refusing_an_outlier():
    """A good start confirmed by its first fix: a later outlier (the second fix after the start,
    1.4 km off) is refused as before, no restart."""
    pipeline = EstimationPipeline(EstimatorParams(method="sr_ukf", rate_hz=1.0), model=load_model("aircraft"))
    samples = [s for s in _straight_flight(0.0) if not (isinstance(s, FixSample) and s.stamp == 20.0)]
    outlier = next(s for s in _straight_flight(0.0, 1400.0) if isinstance(s, FixSample) and s.stamp == 10.0)
    samples.append(FixSample(stamp=20.0, lat_deg=outlier.lat_deg, lon_deg=outlier.lon_deg,
                             alt_m=outlier.alt_m))
    pipeline.run(sorted(samples, key=lambda s: s.stamp))
    assert not pipeline.restarts and pipeline.stats["fix_gated"] == 1
