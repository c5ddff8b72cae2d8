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
            out.append(est.step(s.stamp, np.r_[v, a], Measurement.height(s.alt_m, 4.0)))
    return out


def test_real_core_through_the_pipeline_matches_a_direct_drive(model):
    """The real SR-UKF on a shortened, jittered simulated base turn: the pipeline's estimates
    at the measurement stamps are as good as stepping the core directly at each measurement
    (so buffering, interpolation and noise handling add no error), and no two estimates are more than a 10 Hz period apart."""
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
