"""The velocity between and after its samples (noise.held_velocity_variance, the buffer's
step_inputs, the pipeline's use of both).

Oracles: a seeded Monte Carlo of the integrated Brownian motion and of the integrated Brownian
bridge (the velocity error the model assumes); the exact identity that the per-step increments
of a held velocity sum to the variance at the gap's end, whatever the step sizes; the Kalman
covariance of a dead-reckoned position (position noise adds: the filter's variance grows by
exactly the added process noise).
"""
from __future__ import annotations

import dataclasses
from collections import Counter

import numpy as np
import pytest

from shepf_ros.core import noise
from shepf_ros.core.estimators import make_estimator
from shepf_ros.core.geodesy import Datum, geodetic_to_ned
from shepf_ros.core.mode_kind import ModeKind
from shepf_ros.core.model_file import load_model
from shepf_ros.estimation.buffer import SampleBuffer
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.pipeline import EstimationPipeline
from shepf_ros.estimation.samples import FixSample, ImuSample, VelocitySample

Q_A = 0.25  # m^2/s^3


def _integrated_brownian_variance(T, q, bridge, rng, paths=40000, steps=400):
    """Monte Carlo Var(int_0^T W dt) for W a Brownian motion of intensity q from W(0) = 0, or
    the Brownian bridge pinned to 0 at both ends (``bridge``)."""
    dt = T / steps
    dW = rng.normal(0.0, np.sqrt(q * dt), size=(paths, steps))
    W = np.cumsum(dW, axis=1)
    if bridge:
        W = W - np.outer(W[:, -1], np.arange(1, steps + 1) / steps)
    return float(np.var(np.sum(W, axis=1) * dt))


@pytest.mark.parametrize("bridge", [False, True])
def test_the_variance_is_that_of_the_integrated_brownian_velocity_error(bridge):
    """Held for 10 s (q T^3 / 3 = 83 m^2) and interpolated over 10 s (q T^3 / 12): the Monte
    Carlo's standard error is ~0.7 %, so 4 % fails a wrong factor (3 vs 12: 4x) by far."""
    T = 10.0
    mc = _integrated_brownian_variance(T, Q_A, bridge, np.random.default_rng(7))
    model = sum(noise.held_velocity_variance(Q_A, 1.0, float(k), T if bridge else 0.0)
                for k in range(10))  # ten 1 s steps across the interval
    assert model == pytest.approx(mc, rel=0.04)


def test_held_increments_sum_to_the_gap_end_variance_whatever_the_steps():
    rng = np.random.default_rng(3)
    cuts = np.sort(rng.uniform(0.0, 10.0, 17))
    edges = np.concatenate([[0.0], cuts, [10.0]])
    total = sum(noise.held_velocity_variance(Q_A, b - a, a, 0.0)
                for a, b in zip(edges[:-1], edges[1:], strict=True))
    assert total == pytest.approx(Q_A * 10.0**3 / 3.0, rel=1e-12)
    assert noise.held_velocity_variance(Q_A, 1.0, 0.0, 0.0) == pytest.approx(Q_A / 3.0, rel=1e-12)


def test_process_noise_adds_it_on_n_e_and_the_vertical_of_climb_and_descent_only():
    base = load_model("aircraft")
    still = dataclasses.replace(base, process=dataclasses.replace(base.process, acceleration=0.0))
    ns = noise.initial_noise(base, base.filter_defaults)
    kinds = np.array([ModeKind.HEADING_HOLD_CONSTANT_HEIGHT, ModeKind.HEADING_HOLD_DESCENT])
    q0 = noise.process_noise(ns, still, kinds, 1.0, 50.0, held_s=4.0)
    q1 = noise.process_noise(ns, base, kinds, 1.0, 50.0, held_s=4.0)
    added = base.process.acceleration * (5.0**3 - 4.0**3) / 3.0
    np.testing.assert_allclose(q1[:, :2] - q0[:, :2], added, rtol=1e-12)
    np.testing.assert_allclose(q1[:, 2] - q0[:, 2], [0.0, added], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(q1[:, 3:], q0[:, 3:])
    bridged = noise.process_noise(ns, base, kinds, 0.5, 50.0, span_s=3.0)
    bridged0 = noise.process_noise(ns, still, kinds, 0.5, 50.0, span_s=3.0)
    np.testing.assert_allclose(bridged[:, :2] - bridged0[:, :2], base.process.acceleration * 9.0 * 0.5 / 12.0,
                               rtol=1e-12)


def test_a_held_gap_grows_the_filters_position_variance_by_q_t3_over_3():
    """Dead reckoning (no fix) for 10 s, the velocity held: the position variance of the
    SR-UKF grows by the added noise and nothing else. The track and turn rate start known
    (P0 1e-10), so the position is linear in itself: a turn-rate spread would rotate the
    velocity and add a nonlinear part of its own."""
    base = load_model("aircraft")
    P0 = base.P0.copy()
    P0[[base.layout.index("psi"), base.layout.index("omega")]] = 1e-10
    with_q = dataclasses.replace(base, P0=P0)
    without = dataclasses.replace(with_q, process=dataclasses.replace(base.process, acceleration=0.0))
    u = np.array([40.0, 30.0, 0.0, 0.0, 0.0, 0.0])
    P = []
    for model in (with_q, without):
        est = make_estimator(model, "sr_ukf", seed=0, datum=Datum(47.0, 8.0, 0.0))
        x0 = np.zeros(model.layout.dim)
        x0[2:4] = -1000.0, np.arctan2(30, 40)
        est.initialize(0.0, x0)
        for k in range(1, 11):
            est.step(float(k), u, None, held_s=float(k - 1))
        P.append(est.last.P)
    grown = P[0][:2, :2] - P[1][:2, :2]
    np.testing.assert_allclose(np.diag(grown), with_q.process.acceleration * 1000.0 / 3.0, rtol=1e-3)


def test_held_and_span_are_checked():
    est = make_estimator(load_model("aircraft"), "sr_ukf", seed=0, datum=Datum(47.0, 8.0, 0.0))
    est.initialize(0.0, np.zeros(est.model.layout.dim))
    for bad in ({"held_s": -1.0}, {"span_s": float("nan")}):
        with pytest.raises(ValueError):
            est.step(1.0, np.zeros(6), None, **bad)


def _buffer():
    p = EstimatorParams()
    p.validate()
    return SampleBuffer(p, Counter())


def test_step_inputs_say_held_or_interpolated():
    buf = _buffer()
    for t in (0.0, 2.0):
        buf.add(VelocitySample(t, np.array([10.0, 0.0, 0.0])), now=None)
    assert buf.step_inputs(0.5, 2.0)[1:3] == (0.0, 2.0)  # between the two samples
    assert buf.step_inputs(0.5, 1.5)[1:3] == (0.5, 0.0)  # the second is not in by 1.5 s: held
    assert buf.step_inputs(2.0, 3.0)[1:3] == (0.0, 0.0)  # held from the last one, at the start
    assert buf.step_inputs(5.0, 6.0)[1:3] == (3.0, 0.0)  # 3 s after it
    buf.add(ImuSample(5.5, np.array([0.0, 0.0, 0.0])), now=None)
    # a fresh IMU, but none from 2.0 to 5.5: it does not cover the hold, which stays held
    assert buf.step_inputs(5.6, 6.0)[1:3] == (5.6 - 2.0, 0.0)
    for t in np.arange(1.9, 5.5, 0.5):
        buf.add(ImuSample(float(t), np.array([0.0, 0.0, 0.0])), now=None)
    assert buf.step_inputs(5.6, 6.0)[1:3] == (0.0, 0.0)  # an IMU over the whole hold carries it on


def test_a_lagged_velocity_is_read_as_held_for_its_lag():
    """A velocity from the fixes says how old it was at its stamp (``lag_s``); the step reads its
    lag as it reads the value (interpolated between the samples around the step's start, else
    the held sample's), and its process noise as that of a velocity held that much longer."""
    v = np.array([10.0, 0.0, 0.0])
    buf = _buffer()
    buf.add(VelocitySample(0.0, v, lag_s=1.0), now=None)
    buf.add(VelocitySample(2.0, v), now=None)  # a measured one: no lag
    inputs = buf.step_inputs(0.5, 2.0)
    assert inputs[1:] == (0.0, 2.0, pytest.approx(0.75))  # a quarter of the way: 1.0 -> 0.0
    assert inputs.noise_age() == (pytest.approx(0.75), 0.0)  # held 0.75 s, not interpolated
    buf.add(VelocitySample(3.0, v, lag_s=1.0), now=None)
    inputs = buf.step_inputs(4.0, 5.0)  # 1 s after a sample that was 1 s old at its stamp
    assert inputs[1:] == (1.0, 0.0, 1.0)
    assert inputs.noise_age() == (2.0, 0.0)
    measured = _buffer()
    for t in (0.0, 2.0):
        measured.add(VelocitySample(t, v), now=None)
    for t_a, t_b in ((0.5, 2.0), (3.0, 4.0)):
        inputs = measured.step_inputs(t_a, t_b)
        assert inputs.lag_s == 0.0 and inputs.noise_age() == (inputs.held_s, inputs.span_s)


def test_a_fix_after_a_gap_pulls_the_track_back():
    """A vehicle at 10 m/s turns onto east in a 10 s gap without any input; the first fix after
    the gap is 71 m from the held velocity's position. With the held velocity's error in the
    model (its predicted variance ~80 m^2 larger on each axis, q T^3 / 3) the filter weighs
    that fix more against its dead reckoning and ends nearer to it."""
    base = load_model("aircraft")
    out = {}
    for name, q in (("with", base.process.acceleration), ("without", 0.0)):
        model = dataclasses.replace(base, process=dataclasses.replace(base.process, acceleration=q))
        p = EstimatorParams(latency_s=0.0, method="sr_ukf", rejection_probability=0.0)
        p.validate()
        pipe = EstimationPipeline(p, model=model)
        lat0, lon0, m = 47.0, 8.0, 1.0 / 111_320.0
        for t in range(0, 21):
            pipe.push(VelocitySample(float(t), np.array([10.0, 0.0, 0.0])))
            pipe.push(FixSample(float(t), lat0 + 10.0 * t * m, lon0, 500.0))
        pipe.tick(20.0)
        # in the gap 20 -> 30 s the vehicle turns onto east: at 30 s it is 50 m north, 50 m east
        # of where it was at 20 s, where the held velocity (north) puts it 100 m north
        lat_end, lon_end = lat0 + 250.0 * m, lon0 + 50.0 * m / np.cos(np.radians(lat0))
        pipe.push(VelocitySample(30.0, np.array([0.0, 10.0, 0.0])), now=30.0)
        pipe.push(FixSample(30.0, lat_end, lon_end, 500.0), now=30.0)
        est = pipe.tick(30.0)[-1]
        n, e, _ = geodetic_to_ned(lat_end, lon_end, 500.0, pipe.datum)
        out[name] = float(np.hypot(est.x[0] - n, est.x[1] - e))
    assert out["with"] < 0.6 * out["without"]
