"""The input series' value and slope (estimation/series.py) against closed forms: linear
velocities read exactly, and a pair of samples closer than MIN_SLOPE_SPAN_S never makes the
acceleration (the two-source pair of a real ADS-B climb that moved the track 38 km)."""
from __future__ import annotations

import numpy as np
import pytest

from shepf_ros.estimation.series import MIN_SLOPE_SPAN_S, InputSeries

MAX_GAP = 5.0


def series(points):
    s = InputSeries()
    for t, v in points:
        s.insert(t, np.asarray(v, float))
    return s


def test_a_linear_velocity_reads_its_value_and_slope_exactly():
    a = np.array([1.0, -2.0, 0.5])
    s = series([(t, a * t + 3.0) for t in np.arange(0.0, 3.01, 0.5)])
    value, slope = s.evaluate(1.2, 1.5, MAX_GAP)  # interpolating (the 1.5 sample is <= t_b)
    np.testing.assert_allclose(value, a * 1.2 + 3.0, rtol=1e-12)
    np.testing.assert_allclose(slope, a, rtol=1e-12)
    value, slope = s.evaluate(3.5, 4.0, MAX_GAP)  # holding after the last sample: its value, the trend
    np.testing.assert_allclose(value, a * 3.0 + 3.0, rtol=1e-12)
    np.testing.assert_allclose(slope, a, rtol=1e-12)


@pytest.mark.parametrize("t_a", [2.0, 2.5])  # inside the close pair, and holding after it
def test_a_pair_closer_than_the_minimum_span_takes_its_slope_from_an_earlier_sample(t_a):
    """v = 100 m/s until 1.0; at 2.0 a velocity derived from the fixes (100) and 20 us later
    the receiver's (96): their quotient would be -2e5 m/s^2; the slope comes from 1.0 -> 2.00002."""
    close = 2.0e-5
    s = series([(0.0, [100.0, 0, 0]), (1.0, [100.0, 0, 0]), (2.0, [100.0, 0, 0]),
                (2.0 + close, [96.0, 0, 0])])
    _, slope = s.evaluate(t_a, 3.0, MAX_GAP)
    np.testing.assert_allclose(slope, [(96.0 - 100.0) / (1.0 + close), 0, 0], rtol=1e-12)


def test_a_close_pair_with_no_earlier_sample_gives_no_slope():
    s = series([(2.0, [100.0, 0, 0]), (2.0 + 0.5 * MIN_SLOPE_SPAN_S, [96.0, 0, 0])])
    _, slope = s.evaluate(2.0, 3.0, MAX_GAP)
    np.testing.assert_array_equal(slope, np.zeros(3))


def test_samples_further_apart_than_the_gap_give_no_slope():
    s = series([(0.0, [0.0, 0, 0]), (MAX_GAP + 1.0, [10.0, 0, 0])])
    _, slope = s.evaluate(1.0, 2.0, MAX_GAP)
    np.testing.assert_array_equal(slope, np.zeros(3))


def test_the_integral_of_a_piecewise_linear_series_is_exact_and_holds_after_the_last_sample():
    """Trapezoids are exact for the linear interpolation between samples: the integral of
    a(t) = c t + b from 0.13 to 0.87, ends between samples, is c (t1^2 - t0^2) / 2 + b (t1 - t0);
    past the last sample (1.0) the series is held at its value."""
    c, b = np.array([2.0, -1.0, 0.5]), np.array([0.3, 0.0, -9.0])
    s = series([(t, c * t + b) for t in np.arange(0.0, 1.001, 0.05)])
    t0, t1 = 0.13, 0.87
    np.testing.assert_allclose(s.integral(t0, t1, 5.0, 0.1), c * (t1**2 - t0**2) / 2 + b * (t1 - t0),
                               rtol=1e-12)
    held = c * 1.0 + b
    np.testing.assert_allclose(s.integral(0.9, 1.08, 5.0, 0.1),
                               c * (1.0 - 0.81) / 2 + b * 0.1 + 0.08 * held, rtol=1e-12)
    # only the samples stamped <= t_b: at t_b = 0.5 the 0.5 sample is held after it
    np.testing.assert_allclose(s.integral(0.4, 0.6, 0.5, 0.2),
                               c * (0.25 - 0.16) / 2 + b * 0.1 + 0.1 * (c * 0.5 + b), rtol=1e-12)


def test_vibration_averages_out_of_the_integral():
    """+1 / -1 alternating every 0.05 s (a multicopter's vibration): the integral over whole
    samples is 0, where one sample times the span would be +-span."""
    s = series([(0.05 * k, [(-1.0) ** k, 0, 0]) for k in range(41)])
    np.testing.assert_allclose(s.integral(0.0, 1.0, 5.0, 0.1), np.zeros(3), atol=1e-12)


@pytest.mark.parametrize("t0, t1, t_b, why", [
    (0.5, 1.5, 5.0, "no sample at or before t0"),
    (2.0, 9.0, 20.0, "a hole of 7 s inside, more than max_gap"),
    (10.0, 12.5, 20.0, "the last sample 2.5 s before t1"),
    (1.0, 3.0, 1.5, "beyond t_b the last sample is 1.5 s before t1"),
])
def test_no_integral_where_the_samples_do_not_cover_the_span(t0, t1, t_b, why):
    s = series([(t, [1.0, 0, 0]) for t in (1.0, 1.5, 2.0, 2.5, 9.0, 9.5, 10.0)])
    assert s.integral(t0, t1, t_b, 1.0) is None, why


@pytest.mark.parametrize("t_a", [2.0, 2.05, 2.35])  # on a sample, between two, and holding after the last
def test_pruning_before_a_step_leaves_its_value_and_slope_as_they_were(t_a):
    """Samples every 0.1 s (a 10 Hz velocity): a slope needs a pair 0.2 s apart, so it is
    widened back past the two samples before the step. Oracle: the unpruned series. Pruned to
    the step's start, it must read the same value and slope (it read no slope when it kept two:
    estimates then depended on how often the pipeline ticked)."""
    a = np.array([0.3, -1.0, 0.2])
    points = [(round(t, 3), a * t * t) for t in np.arange(0.0, 2.31, 0.1)]  # accelerating
    full, pruned = series(points), series(points)
    pruned.prune_before(min(t_a, 2.3))
    assert len(pruned) < len(full)
    for got, want in zip(pruned.evaluate(t_a, 2.4, MAX_GAP), full.evaluate(t_a, 2.4, MAX_GAP), strict=True):
        np.testing.assert_array_equal(got, want)
    assert np.abs(full.evaluate(t_a, 2.4, MAX_GAP)[1]).max() > 0.1
