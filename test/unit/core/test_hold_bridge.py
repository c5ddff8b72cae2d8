"""The hold bridge (core/hold_bridge.py): the cubic Hermite against the mean of an integrated
Wiener process conditioned on both ends (an independent Gaussian computation), which holds it
finds, and what it changes."""
from __future__ import annotations

import numpy as np
import pytest

from shepf_ros.core.hold_bridge import bridge_holds, hermite, hold_runs


def iwp_bridge_mean(t0, p0, v0, t1, p1, v1, t):
    """E[p(t) | p, v at t0 and t1] of p'' = white noise, by conditioning the joint Gaussian of
    (p(t_i), p(t1), v(t1)) given (p0, v0): Cov(P(a), P(b)) = a^2 (3b - a) / 6 (a <= b),
    Cov(P(a), V(b)) = a^2 / 2 (a <= b) or b a - b^2 / 2 (a > b), Cov(V(a), V(b)) = min(a, b)."""
    tau = np.asarray(t, float) - t0
    H = t1 - t0

    def cpp(a, b):
        lo, hi = min(a, b), max(a, b)
        return lo * lo * (3 * hi - lo) / 6

    def cpv(a, b):  # Cov(P(a), V(b))
        return a * a / 2 if a <= b else b * a - b * b / 2

    C_iy = np.array([[cpp(a, H), cpv(a, H)] for a in tau])  # (K, 2)
    C_yy = np.array([[cpp(H, H), cpv(H, H)], [cpv(H, H), H]])
    out = []
    for d in range(len(p0)):
        prior_i = p0[d] + v0[d] * tau
        y = np.array([p1[d] - (p0[d] + v0[d] * H), v1[d] - v0[d]])
        out.append(prior_i + C_iy @ np.linalg.solve(C_yy, y))
    return np.column_stack(out)


def test_the_hermite_is_the_integrated_wiener_bridge_mean():
    p0, v0 = np.array([10.0, -3.0]), np.array([0.3, 0.0])
    p1, v1 = np.array([12.0, -35.0]), np.array([0.0, -3.1])
    t = np.linspace(50.1, 61.7, 37)
    p, _ = hermite(50.0, p0, v0, 61.8, p1, v1, t)
    np.testing.assert_allclose(p, iwp_bridge_mean(50.0, p0, v0, 61.8, p1, v1, t), rtol=0, atol=1e-9)


def test_the_hermite_velocity_is_its_derivative_and_it_meets_both_ends():
    p0, v0, p1, v1 = np.array([0.0, 1.0]), np.array([2.0, -1.0]), np.array([30.0, 5.0]), np.array([4.0, 2.0])
    t = np.linspace(1.0, 11.0, 2001)
    p, v = hermite(1.0, p0, v0, 11.0, p1, v1, t)
    np.testing.assert_allclose(p[[0, -1]], [p0, p1], atol=1e-12)
    np.testing.assert_allclose(v[[0, -1]], [v0, v1], atol=1e-12)
    np.testing.assert_allclose(np.gradient(p, t, axis=0)[1:-1], v[1:-1], atol=1e-4)


def test_holds_are_runs_of_held_steps_without_a_fix_inside_one_filter_run():
    held = np.array([0, 0, .1, .2, .3, 0, 0, .1, .2, 0, .1, 0, 0, .1, .2])
    fix = np.zeros(15, bool)
    fix[[5, 6, 9, 11, 12]] = True  # the fixes used after the holds
    fix[8] = True  # a fix used inside the second hold: the smoother has it, no bridge
    seg = np.zeros(15, int)
    seg[11:] = 1  # a restart at step 11: the third hold's end is in another run
    # the last hold has no step after it: nothing to bridge to
    assert hold_runs(held, fix, seg) == [(1, 5)]
    seg[:] = 0
    assert hold_runs(held, fix, seg) == [(1, 5), (9, 11)]
    fix[5] = False  # the first fix after the first hold gated: its end is no better than the hold
    assert hold_runs(held, fix, seg) == [(9, 11)]


def test_a_bridged_hold_is_exact_for_a_constant_acceleration_and_turns_psi_with_it():
    """Truth p = p0 + v0 t + a t^2 / 2 (a cubic reproduces it); the smoother held v0 in between
    (its positions off by a t^2 / 2): bridged, every inner step is on the truth, psi along it."""
    t = np.arange(0.0, 12.01, 0.1)
    a, v0 = np.array([0.5, -1.0]), np.array([3.0, 1.0])
    truth = v0 * t[:, None] + 0.5 * a * t[:, None] ** 2  # (T, 2)
    velocity = v0 + a * t[:, None]
    held = np.where((t > 2.05) & (t < 9.95), 1.0, 0.0)  # velocity held from step 2.0's time
    x = np.zeros((t.size, 4))
    x[:, :2] = truth
    inner = held > 0
    x[inner, :2] = truth[20] + velocity[20] * (t[inner, None] - t[20])  # the held velocity's track
    x[:, 2] = -100.0
    v_read = np.zeros((t.size, 3))
    v_read[1:, :2] = velocity[:-1]
    v_read[inner, :2] = velocity[20]
    fix = ~inner  # a fix at every step but inside the hold
    out = bridge_holds(t, x, v_read, held, fix, np.zeros(t.size, int))
    np.testing.assert_allclose(out[:, :2], truth, atol=1e-9)
    np.testing.assert_array_equal(out[:, 2], x[:, 2])
    psi = np.mod(np.arctan2(velocity[:, 1], velocity[:, 0]), 2 * np.pi)
    np.testing.assert_allclose(out[inner, 3], psi[inner], atol=1e-9)
    np.testing.assert_array_equal(out[~inner, 3], x[~inner, 3])


@pytest.mark.parametrize("why", ["fix inside", "no hold"])
def test_nothing_changes_where_nothing_is_bridged(why):
    t = np.arange(0.0, 3.01, 0.5)
    held = np.array([0, 0, .5, 1.0, 0, 0, 0]) if why == "fix inside" else np.zeros(7)
    fix = np.array([0, 0, 0, 1, 0, 0, 0], bool)
    x = np.random.default_rng(0).normal(size=(7, 4))
    out = bridge_holds(t, x, np.ones((7, 3)), held, fix, np.zeros(7, int))
    np.testing.assert_array_equal(out, x)
