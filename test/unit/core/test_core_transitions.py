"""Mode transition probabilities (core.transitions).

Oracles: scipy's multivariate normal CDF (Genz) and the textbook special cases of the
bivariate normal; the a + b Phi(.) form at a guard's mean (Phi(0) = 1/2); pymap3d for the
geodetic height 40 km out and a finite-difference gradient of it; the closed form of a
two-state continuous-time Markov chain.
"""
from __future__ import annotations

import numpy as np
import pymap3d
from core_helpers import P0_LIN, X0_LIN, LinearObserver, linear_context, linear_model, step_config
from scipy.special import ndtr
from scipy.stats import multivariate_normal

from shepf_ros.core import imm, noise
from shepf_ros.core.dynamics import input_map
from shepf_ros.core.linalg import chol_psd
from shepf_ros.core.model_file import load_model, parse_model
from shepf_ros.core.observation import Observer
from shepf_ros.core.transitions import (
    bivariate_normal_cdf,
    constant_rate_matrix,
    guard_features,
    guard_matrix,
)


def scipy_bvn(h, k, rho):
    return multivariate_normal.cdf([h, k], mean=[0.0, 0.0], cov=[[1.0, rho], [rho, 1.0]],
                                   allow_singular=True, abseps=1e-12, releps=1e-12)


def test_bivariate_normal_cdf_matches_scipy():
    rng = np.random.default_rng(0)
    h = rng.normal(0, 1.5, 300)
    k = rng.normal(0, 1.5, 300)
    rho = rng.uniform(-0.999, 0.999, 300)
    # zeros of h and / or k, rho = 0 and rho near +-1
    h[:30] = 0.0
    k[20:50] = 0.0
    rho[50:70] = 0.0
    rho[70:90] = 1.0 - 10.0 ** rng.uniform(-9, -3, 20)
    rho[90:110] = -1.0 + 10.0 ** rng.uniform(-9, -3, 20)
    # near-degenerate and h ~ +-k: where the limit forms would be wrong by ~sqrt(1 - |rho|)
    k[110:130] = h[110:130] + rng.normal(0, 1e-3, 20)
    rho[110:130] = 1.0 - 10.0 ** rng.uniform(-11, -2, 20)
    k[130:150] = -h[130:150] + rng.normal(0, 1e-3, 20)
    rho[130:150] = -1.0 + 10.0 ** rng.uniform(-11, -2, 20)
    got = bivariate_normal_cdf(h, k, rho)
    want = np.array([scipy_bvn(*a) for a in zip(h, k, rho, strict=True)])
    np.testing.assert_allclose(got, want, atol=1e-11)


def test_bivariate_normal_cdf_special_cases():
    rng = np.random.default_rng(1)
    h, k = rng.normal(size=50), rng.normal(size=50)
    np.testing.assert_allclose(bivariate_normal_cdf(h, k, 0.0), ndtr(h) * ndtr(k), atol=1e-14)
    rho = rng.uniform(-1, 1, 50)
    np.testing.assert_allclose(bivariate_normal_cdf(0.0, 0.0, rho), 0.25 + np.arcsin(rho) / (2 * np.pi),
                               atol=1e-14)
    np.testing.assert_allclose(bivariate_normal_cdf(h, k, 1.0), ndtr(np.minimum(h, k)), atol=1e-14)
    np.testing.assert_allclose(bivariate_normal_cdf(h, k, -1.0), np.maximum(0.0, ndtr(h) + ndtr(k) - 1.0),
                               atol=1e-14)


def test_guard_matrix_rows_are_distributions():
    model = load_model()
    rng = np.random.default_rng(2)
    B = 200
    src = rng.integers(0, len(model.modes), B)
    f = np.column_stack([rng.normal(0, 1e4, B), rng.normal(0, 1e4, B), rng.uniform(-2300, -1700, B),
                         rng.uniform(0, 360, B), rng.normal(0, 2, B), rng.normal(0, 5, B)])
    C = rng.normal(size=(B, 6, 6))
    Cf = C @ np.swapaxes(C, -1, -2)
    gamma = guard_matrix(model, src, f, Cf, model.dt_nominal)
    np.testing.assert_allclose(gamma.sum(axis=1), 1.0, atol=1e-12)
    assert (gamma >= 0).all() and (gamma <= 1).all()
    # modes with no guard out of them stay with probability one
    no_guard = ~np.isin(src, [g.src for g in model.guards])
    np.testing.assert_array_equal(gamma[no_guard, src[no_guard]], 1.0)
    assert 0.01 < gamma[~no_guard].max(axis=1).mean() < 1.0  # some rows are genuinely split


def _one_guard_model(a, b):
    return parse_model({
        "modes": [{"name": "DESC", "lateral": "heading_hold", "vertical": "descent"},
                  {"name": "LEVEL", "lateral": "heading_hold", "vertical": "constant_height"}],
        "transitions": [{"from": "DESC", "to": "LEVEL", "L": [[0, 0, 1, 0]], "mu": [-1783.758],
                         "Sigma": [[2.732409]], "a": a, "b": b}],
        "terminal_modes": ["LEVEL"], "noise": {"R0": [9, 9, 25]},
    })


def test_guard_at_its_mean_fires_with_a_plus_half_b():
    a, b = 0.1, 0.6
    model = _one_guard_model(a, b)
    f = np.zeros((3, 6))
    f[:, 2] = [-1783.758, -1783.758 - 10 * 1.653, -1783.758 + 10 * 1.653]  # at, far below, far above mu
    gamma = guard_matrix(model, np.zeros(3, int), f, np.zeros((3, 6, 6)), model.dt_nominal)
    np.testing.assert_allclose(gamma[:, 1], [a + b / 2, a, a + b], atol=1e-12)
    np.testing.assert_allclose(gamma[:, 0], 1 - gamma[:, 1], atol=1e-15)
    # the feature uncertainty widens the guard: Phi(z / sqrt(Sigma + var_f))
    Cf = np.zeros((1, 6, 6))
    Cf[0, 2, 2] = 3.0
    z = 2.0
    g = guard_matrix(model, np.zeros(1, int), np.array([[0, 0, -1783.758 + z, 0, 0, 0]]), Cf,
                         model.dt_nominal)
    np.testing.assert_allclose(g[0, 1], a + b * ndtr(z / np.sqrt(2.732409 + 3.0)), atol=1e-12)


def test_geodetic_down_feature_40km_out_against_pymap3d():
    model = load_model()  # tangent plane
    datum = model.datum
    observer = Observer(datum, model.projection, model.layout)
    n, e, d = 25e3, -31e3, -1700.0  # 40 km out: d and h0 - h differ by ~120 m here
    x = np.zeros((1, model.layout.dim))
    x[0, :4] = n, e, d, 1.0
    lat, lon, h = pymap3d.ned2geodetic(n, e, d, datum.lat_deg, datum.lon_deg, datum.h_m)
    A = input_map(model.projection, lat, lon, h, datum)
    P = np.zeros((1, model.layout.dim, model.layout.dim))
    P[0, :3, :3] = np.diag([40.0, 30.0, 20.0])
    f, Cf = guard_features(x, P, np.array([100.0, 0, 3, 0, 0, 0]), A, observer)
    assert abs(f[0, 2] - (datum.h_m - h)) < 1e-6
    assert abs(f[0, 2] - d) > 100.0
    # its variance: the gradient of h0 - h over (n, e, d), by central differences with pymap3d
    grad = np.empty(3)
    for i in range(3):
        dp = np.zeros(3)
        dp[i] = 1.0
        hp = pymap3d.ned2geodetic(*(np.array([n, e, d]) + dp), datum.lat_deg, datum.lon_deg, datum.h_m)[2]
        hm = pymap3d.ned2geodetic(*(np.array([n, e, d]) - dp), datum.lat_deg, datum.lon_deg, datum.h_m)[2]
        grad[i] = -(hp - hm) / 2.0
    np.testing.assert_allclose(Cf[0, 2, 2], grad @ P[0, :3, :3] @ grad, rtol=1e-6)


def test_constant_rate_matrix_is_the_two_state_chain():
    a, b, dt = 0.4, 0.15, 0.7
    model = parse_model({
        "modes": [{"name": "A", "lateral": "heading_hold", "vertical": "constant_height"},
                  {"name": "B", "lateral": "turning", "vertical": "constant_height"}],
        "imm_rates": {"A": {"B": a}, "B": {"A": b}}, "noise": {"R0": [9, 9, 25]},
    })
    s = a + b
    E = np.exp(-s * dt)
    want = np.array([[b + a * E, a - a * E], [b - b * E, a + b * E]]) / s
    got = constant_rate_matrix(model, np.array([0, 1, 1, 0]), dt)
    np.testing.assert_allclose(got, want[[0, 1, 1, 0]], atol=1e-14)


def test_switching_over_an_interval_does_not_depend_on_the_step_size():
    """A guard held at its mean (a + b/2 = 0.02 per 0.1 s step) for 1 s without measurements:
    the probability of having switched must not depend on cutting the second into 10 or 50
    steps (for a per-0.1 s probability p the oracle is 1 - (1 - p)^10 either way)."""
    model = linear_model(transitions=[{"from": "LEVEL", "to": "DESC", "L": [[0, 0, 1, 0]],
                                       "mu": [float(X0_LIN[2])], "Sigma": [[1.0]], "a": 0.0, "b": 0.04}],
                         terminal=["DESC"])
    observer = LinearObserver(model.layout)
    switched = []
    for steps in (10, 50):
        gb = imm.initial(model, X0_LIN, chol_psd(np.diag(P0_LIN)))
        gb = gb._replace(S=gb.S * 1e-6)  # a sharp state: the guard sits exactly at its mean
        ns = noise.initial_noise(model, model.filter_defaults)
        for _ in range(steps):
            gb, ns, out = imm.step(model, observer, step_config(model, constant_rates=False), gb, ns,
                                   linear_context(np.zeros(6), 1.0 / steps), None, None)
        switched.append(out.alpha[1])
    np.testing.assert_allclose(switched[0], 1 - 0.98**10, rtol=1e-3)  # the 0.1 s grid is right
    np.testing.assert_allclose(switched[1], switched[0], rtol=0.05)


def test_guards_computed_on_the_features_they_read_equal_a_per_filter_oracle():
    """The transitions compute only the features some guard reads (the aircraft model's guards
    read the turn rate and the climb rate: no geodetic height); every row equals the textbook
    sum over the guards of each filter, on all six features, with scipy's normal CDF."""
    from shepf_ros.core.geodesy import Datum
    from shepf_ros.core.hybrid_model import FEATURES

    model = load_model("aircraft")
    assert [FEATURES[i] for i in model.guard_features_read] == [FEATURES[4], FEATURES[5]]
    datum = Datum(47.0, 8.0, 500.0)
    observer = Observer(datum, model.projection, model.layout)
    rng = np.random.default_rng(4)
    B, n = 40, model.layout.dim
    x = rng.normal(0.0, 1.0, (B, n)) * np.r_[300.0, 300.0, 50.0, 1.0, np.full(n - 4, 0.05)]
    x[:, model.layout.index("omega")] = rng.normal(0.0, np.radians(2.0), B)  # around the 1 deg/s guard
    Q = rng.normal(0.0, 0.1, (B, n, n))
    P = Q @ np.swapaxes(Q, -1, -2) + 1e-4 * np.eye(n)
    u = np.array([60.0, 20.0, 1.2, 0.0, 0.0, 0.0])  # climbing at 1.2 m/s: around the 1.524 guard
    A = np.broadcast_to(input_map(model.projection, 47.0, 8.0, 500.0, datum), (B, 3, 3))
    src = rng.integers(0, len(model.modes), B)
    got = guard_matrix(model, src, *guard_features(x, P, u, A, observer, model.guard_features_read), 0.5)
    f, Cf = guard_features(x, P, u, A, observer)  # all six features
    k = 0.5 / model.dt_nominal
    lat, ver = model.lateral_index, model.vertical_index
    for b in range(B):
        rows = []
        for guards, M, s in ((model.lateral_guards, 2, lat[src[b]]), (model.vertical_guards, 3, ver[src[b]])):
            g_row = np.zeros(M)
            for g in guards:
                if g.src == s:
                    z = g.L @ f[b] - g.mu
                    C = g.Sigma + g.L @ Cf[b] @ g.L.T
                    cdf = multivariate_normal(mean=np.zeros(len(z)), cov=C).cdf(z) if len(z) > 1 \
                        else ndtr(z[0] / np.sqrt(C[0, 0]))
                    g_row[g.dst] += 1.0 - (1.0 - np.clip(g.a + g.b * cdf, 0.0, 1.0)) ** k
            g_row[s] = np.clip(1.0 - g_row.sum(), 0.0, 1.0)
            rows.append(g_row / g_row.sum())
        want = rows[0][lat] * rows[1][ver]
        np.testing.assert_allclose(got[b], want / want.sum(), rtol=1e-6, atol=1e-9)
    off_diagonal = 1.0 - got[np.arange(B), src]
    assert np.median(off_diagonal) > 1e-3  # the filters sit near the guards: the rows are not trivial
