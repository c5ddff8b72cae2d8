"""The held-out-fix measure against closed forms (a constant-velocity track with known noise)."""
import numpy as np
import pytest

from shepf_ros.evaluation.holdout import (
    distance_stats,
    every_nth,
    excursions,
    interpolate_track,
    line_span,
    periodic_gaps,
    straight_line,
)

SIGMA = 7.0  # m, per axis


def _flight(seed=0, k=20000):
    rng = np.random.default_rng(seed)
    t = np.arange(k, dtype=float)  # 1 Hz
    truth = np.column_stack([30.0 * t, -40.0 * t])  # 50 m/s, straight
    return t, truth, truth + rng.normal(0.0, SIGMA, truth.shape)


def test_a_perfect_track_predicts_held_out_fixes_to_their_noise():
    t, truth, fixes = _flight()
    held = every_nth(t, 5)
    s = distance_stats(interpolate_track(t, truth, t[held]), fixes[held])
    # the distance of a 2-D Gaussian error is Rayleigh: median sigma sqrt(2 ln 2), RMS sigma sqrt(2)
    assert s["median"] == pytest.approx(SIGMA * np.sqrt(2 * np.log(2)), rel=0.1)
    assert s["rms"] == pytest.approx(SIGMA * np.sqrt(2), rel=0.1)


def test_the_straight_line_adds_half_the_neighbours_noise():
    t, _, fixes = _flight(1)
    held = every_nth(t, 5)
    s = distance_stats(straight_line(t[~held], fixes[~held], t[held]), fixes[held])
    # midway between two noisy neighbours: per-axis variance sigma^2 (1 + 1/2)
    assert s["rms"] == pytest.approx(SIGMA * np.sqrt(3.0), rel=0.1)
    assert s["median"] == pytest.approx(SIGMA * np.sqrt(1.5) * np.sqrt(2 * np.log(2)), rel=0.1)


def test_every_nth_holds_out_one_in_n_and_keeps_the_ends():
    t = np.arange(101.0)
    held = every_nth(t, 5)
    assert not held[0] and not held[-1]
    assert held.sum() == 19  # indices 5, 10, ..., 95 (0 and 100 kept)
    assert np.all(np.flatnonzero(held) % 5 == 0)
    with pytest.raises(ValueError):
        every_nth(t, 1)


def test_periodic_gaps_remove_ten_seconds_of_every_minute():
    t = np.arange(0.0, 600.0, 0.5)
    gap = periodic_gaps(t, 0.0)
    assert gap.sum() * 0.5 == 100.0  # ten gaps of 10 s, from 50 s to 600 s
    assert not gap[t < 50].any() and gap[(t >= 50) & (t < 60)].all() and not gap[(t >= 60) & (t < 110)].any()


def test_outside_the_track_span_is_not_predicted():
    p = interpolate_track(np.array([0.0, 1.0]), np.zeros((2, 2)), np.array([-1.0, 0.5, 2.0]))
    assert np.isnan(p[0]).all() and np.isfinite(p[1]).all() and np.isnan(p[2]).all()
    assert distance_stats(p, np.zeros((3, 2)))["count"] == 1


def test_a_hole_in_the_track_is_not_predicted():
    """Estimates at 0, 1, 2 s, then a 40 s hole, then 42, 43 s: with a 30 s bound the stamps in
    the hole get NaN (an interpolation across it would be 20 m off a fix on a track that turned);
    the estimates' own stamps and the stamps between close estimates are predicted, exactly."""
    tt = np.array([0.0, 1.0, 2.0, 42.0, 43.0])
    x = np.column_stack([10.0 * tt, np.zeros(5)])
    q = np.array([0.5, 2.0, 2.5, 30.0, 41.9, 42.0, 42.5])
    p = interpolate_track(tt, x, q, max_gap_s=30.0)
    np.testing.assert_array_equal(np.isnan(p[:, 0]), [False, False, True, True, True, False, False])
    np.testing.assert_allclose(p[[0, 1, 5, 6], 0], [5.0, 20.0, 420.0, 425.0])
    assert np.isfinite(interpolate_track(tt, x, q, max_gap_s=40.0)).all()  # the hole is 40 s: not beyond
    assert np.isnan(interpolate_track(tt, x, q, max_gap_s=39.9)[2:5]).all()
    assert np.isfinite(interpolate_track(tt, x, q)).all()  # without a bound: across it


def test_an_excursion_is_counted_between_close_fixes_not_across_a_gap():
    fix_t = np.array([0.0, 1.0, 2.0, 3.0, 63.0, 64.0])  # a 60 s gap between 3 s and 63 s
    fix_ne = np.column_stack([100.0 * fix_t, np.zeros(6)])  # 100 m/s due north
    track_t = np.arange(0.0, 64.01, 0.5)
    track_ne = np.column_stack([100.0 * track_t, np.zeros(track_t.size)])
    assert excursions(track_t, track_ne, fix_t, fix_ne) == 0
    off = track_ne.copy()
    off[(track_t > 1.2) & (track_t < 1.8), 1] = 501.0  # 501 m east between close fixes: 1 estimate
    off[(track_t > 10.0) & (track_t < 50.0), 1] = 5000.0  # inside the gap: the line knows nothing
    assert excursions(track_t, off, fix_t, fix_ne) == 1
    off[(track_t > 1.2) & (track_t < 1.8), 1] = 499.0
    assert excursions(track_t, off, fix_t, fix_ne) == 0


def test_the_line_span_is_the_distance_between_the_fixes_it_runs_between():
    """Kept fixes at 0, 10, 30 s on a 3-4-5 path: a query inside each interval gets that
    interval's length, one on a kept stamp the interval after it, one outside NaN."""
    kept_t = np.array([0.0, 10.0, 30.0])
    kept_ne = np.array([[0.0, 0.0], [30.0, 40.0], [30.0, 140.0]])
    span = line_span(kept_t, kept_ne, np.array([5.0, 10.0, 29.0, 30.0, -1.0, 31.0]))
    np.testing.assert_allclose(span[:4], [50.0, 100.0, 100.0, 100.0])
    assert np.isnan(span[4:]).all()


def test_estimates_left_out_between_two_make_a_hole_whatever_its_length():
    """A refuted start's estimates, left out of the track (``FilterPass.withheld_t``): no
    prediction between the estimates around them, the same prediction everywhere else."""
    tt = np.array([0.0, 1.0, 2.0, 5.0, 6.0])  # 3 and 4 withheld
    x = np.column_stack([tt, -tt])
    q = np.array([0.5, 1.5, 2.5, 4.0, 5.0, 5.5])
    p = interpolate_track(tt, x, q, max_gap_s=30.0, withheld_t=np.array([3.0, 4.0]))
    np.testing.assert_array_equal(np.isnan(p[:, 0]), [False, False, True, True, False, False])
    np.testing.assert_array_equal(p[~np.isnan(p[:, 0])], interpolate_track(tt, x, q[[0, 1, 4, 5]]))
    assert np.isfinite(interpolate_track(tt, x, q, max_gap_s=30.0, withheld_t=np.array([7.0]))).all()
