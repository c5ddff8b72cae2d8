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
