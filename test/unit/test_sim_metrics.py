"""Metric functions against small hand-computed cases."""
import math

import numpy as np
import pytest

from shepf_ros.sim import metrics


def test_state_errors_wrap_the_azimuth():
    est = np.array([[1.0, 0.0, 0.0, math.radians(359.0)]])
    true = np.array([[0.0, 0.0, 0.0, math.radians(1.0)]])
    err = metrics.state_errors(est, true)
    assert err[0, 0] == 1.0
    assert math.degrees(err[0, 3]) == pytest.approx(-2.0)


def test_rmse_hand_computed():
    err = np.array([[1.0, 2.0, 0.0, math.radians(2.0)],
                    [3.0, -2.0, 4.0, math.radians(-4.0)]])
    # n: sqrt((1 + 9) / 2), e: 2, d: sqrt(16 / 2), psi: sqrt((4 + 16) / 2) deg
    assert metrics.rmse_per_state(err) == pytest.approx([math.sqrt(5), 2.0, math.sqrt(8), math.sqrt(10)])
    assert metrics.mse_per_state(err) == pytest.approx([5.0, 4.0, 8.0, 10.0])


def test_wrong_mode_episodes_and_fraction():
    true = [0, 0, 0, 0, 0, 0, 0, 0]
    est = [0, 0, 1, 1, 0, 2, 2, 0]
    assert metrics.wrong_mode_episodes(est, true) == 2
    assert metrics.wrong_mode_fraction(est, true) == 0.5
    assert metrics.wrong_mode_episodes(true, true) == 0
    assert metrics.wrong_mode_episodes([1, 1, 1], [0, 0, 0]) == 1


def test_true_switches():
    t = np.arange(6.0)
    assert metrics.true_switches(t, [2, 2, 3, 3, 0, 0]) == [(2.0, 3), (4.0, 0)]


T = np.arange(11.0)  # 0 .. 10 s
TRUE = np.array([2, 2, 2, 2, 3, 3, 3, 3, 0, 0, 0])  # switches at 4 s (-> 3) and 8 s (-> 0)


def test_transition_delays_late_switches():
    est = np.array([2, 2, 2, 2, 2, 3, 3, 3, 3, 0, 0])
    assert metrics.transition_delays(T, est, T, TRUE, min_dwell_s=1.0) == pytest.approx([1.0, 1.0])


def test_transition_delay_ignores_a_blip_and_allows_early_switches():
    # a one-sample blip to mode 3 at 3 s (dwell 0 s < 1 s) is ignored; 3 held from 5 s -> delay 1 s;
    # the switch to 0 comes one second early (7 s) -> delay -1 s
    est = np.array([2, 2, 2, 3, 2, 3, 3, 0, 0, 0, 0])
    assert metrics.transition_delays(T, est, T, TRUE, min_dwell_s=1.0) == pytest.approx([1.0, -1.0])
    # without a dwell requirement the blip counts: -1 s
    assert metrics.transition_delays(T, est, T, TRUE, min_dwell_s=0.0)[0] == pytest.approx(-1.0)
    # a run shorter than the dwell is not a switch: 3 held only at 6 s -> missed
    est = np.array([2, 2, 2, 2, 2, 2, 3, 0, 0, 0, 0])
    assert math.isnan(metrics.transition_delays(T, est, T, TRUE, min_dwell_s=1.0)[0])


def test_transition_delay_missed_is_nan():
    est = np.array([2, 2, 2, 2, 2, 3, 3, 3, 3, 3, 3])
    d = metrics.transition_delays(T, est, T, TRUE)
    assert d[0] == pytest.approx(1.0) and math.isnan(d[1])


def test_transition_delay_with_coarser_estimate_times():
    t_est = np.array([0.0, 2.5, 4.5, 6.5, 8.5, 10.0])
    est = np.array([2, 2, 3, 3, 0, 0])
    assert metrics.transition_delays(t_est, est, T, TRUE) == pytest.approx([0.5, 0.5])


def test_convergence_time():
    t = np.arange(10.0)
    err = np.array([50, 40, 10, 10, 30, 10, 10, 10, 10, 10], float)
    assert metrics.convergence_time(t, err, threshold=15.0, hold_s=3.0) == 5.0
    assert metrics.convergence_time(t, err, threshold=15.0, hold_s=1.0) == 2.0
    assert math.isnan(metrics.convergence_time(t, err, threshold=15.0, hold_s=5.0))
    assert math.isnan(metrics.convergence_time(t, err, threshold=5.0, hold_s=0.0))


def test_bad_inputs():
    with pytest.raises(ValueError):
        metrics.state_errors(np.zeros((3, 4)), np.zeros((2, 4)))
    with pytest.raises(ValueError):
        metrics.wrong_mode_episodes([0, 1], [0])
    with pytest.raises(ValueError):
        metrics.convergence_time([0.0, 1.0], [1.0, 1.0], threshold=0.0, hold_s=1.0)
    with pytest.raises(ValueError):
        metrics.rmse_per_state(np.zeros((0, 4)))
