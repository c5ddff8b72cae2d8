"""Measurement model (core.observation) against pymap3d and closed forms.

Oracles: pymap3d's exact local NED offset of the state's position from the measured fix
(geodetic2ned at the fix; the model's radii-of-curvature metres agree with it to second order,
~1e-4 m for offsets of tens of metres), pymap3d's geodetic height, and the direction / turn rate
of a velocity and acceleration written out here.
"""
from __future__ import annotations

import numpy as np
import pymap3d

from shepf_ros.core.dynamics import input_map
from shepf_ros.core.model_file import load_model
from shepf_ros.core.observation import Observer
from shepf_ros.core.types import BARO, EAST, GNSS_UP, NORTH, TRACK, TURN_RATE, Measurement


def setup():
    model = load_model()
    datum = model.datum
    layout = model.layout
    obs = Observer(datum, model.projection, layout)
    rng = np.random.default_rng(0)
    X = np.zeros((5, layout.dim))
    X[:, 0] = 25e3 + rng.normal(0, 20, 5)  # ~40 km out
    X[:, 1] = -31e3 + rng.normal(0, 20, 5)
    X[:, 2] = -1800.0 + rng.normal(0, 10, 5)
    X[:, 3] = rng.uniform(0, 2 * np.pi, 5)
    X[:, layout.index("omega")] = rng.normal(0, 0.02, 5)
    X[:, layout.indices_of(("bv_n", "bv_e", "bv_d"))] = rng.normal(0, 0.3, (5, 3))
    X[:, layout.index("b_baro")] = rng.normal(60, 5, 5)
    return model, datum, layout, obs, X


def test_position_rows_against_pymap3d():
    model, datum, layout, obs, X = setup()
    lat0, lon0, h0 = pymap3d.ned2geodetic(25e3, -31e3, -1800.0, datum.lat_deg, datum.lon_deg, datum.h_m)
    y = Measurement.fix(lat0, lon0, h0).merge(Measurement.baro(h0 + 50.0))
    rows = y.rows
    assert rows.tolist() == [NORTH, EAST, GNSS_UP, BARO]
    A = input_map(model.projection, lat0, lon0, h0, datum)
    Z = obs.predict(X, y, rows, A, np.zeros(3))
    lat, lon, h = pymap3d.ned2geodetic(X[:, 0], X[:, 1], X[:, 2], datum.lat_deg, datum.lon_deg, datum.h_m)
    n, e, _ = pymap3d.geodetic2ned(lat, lon, h, lat0, lon0, h0)
    assert np.abs(n).max() > 10 and np.abs(e).max() > 10  # offsets of tens of metres
    np.testing.assert_allclose(Z[:, 0], n, atol=1e-3)
    np.testing.assert_allclose(Z[:, 1], e, atol=1e-3)
    np.testing.assert_allclose(Z[:, 2], h, atol=1e-6)
    np.testing.assert_allclose(Z[:, 3], h + X[:, layout.index("b_baro")], atol=1e-6)
    np.testing.assert_array_equal(Observer.value(y, rows), [0.0, 0.0, h0, h0 + 50.0])


def test_track_and_turn_rate_rows():
    model, datum, layout, obs, X = setup()
    lat0, lon0, h0 = pymap3d.ned2geodetic(25e3, -31e3, -1800.0, datum.lat_deg, datum.lon_deg, datum.h_m)
    A = input_map(model.projection, lat0, lon0, h0, datum)
    v = np.array([-40.0, 70.0, 3.0])
    acc = np.array([1.5, 0.8, 0.0])
    y = Measurement.track(v).merge(Measurement.imu(acc))
    rows = obs.rows(y, A, v)
    assert rows.tolist() == [TRACK, TURN_RATE]
    Z = obs.predict(X, y, rows, A, v)
    b = X[:, layout.indices_of(("bv_n", "bv_e", "bv_d"))]
    w = (v - b) @ A.T  # bias-corrected, in the datum's axes
    a = A @ acc
    track = np.arctan2(w[:, 1], w[:, 0])
    np.testing.assert_allclose(np.angle(np.exp(1j * (Z[:, 0] - (X[:, 3] - track)))), 0.0, atol=1e-12)
    assert np.all((Z[:, 0] >= -np.pi) & (Z[:, 0] < np.pi))
    rate = (w[:, 0] * a[1] - w[:, 1] * a[0]) / (w[:, 0] ** 2 + w[:, 1] ** 2)
    np.testing.assert_allclose(Z[:, 1], X[:, layout.index("omega")] - rate, atol=1e-12)
    # a state flying exactly along its velocity sample predicts a zero track residual
    X2 = X.copy()
    X2[:, 3] = np.mod(track, 2 * np.pi)
    np.testing.assert_allclose(obs.predict(X2, y, rows[:1], A, v)[:, 0], 0.0, atol=1e-12)
    # slow vehicles: no track or turn-rate row
    assert obs.rows(y, A, np.array([0.5, 0.5, 0.0])).size == 0


def test_psi_reset_takes_exactly_the_filters_whose_psi_variance_is_too_large():
    """bank._set_psi_from_track: the filters whose psi variance (the (psi, psi) element of
    S S^T, computed here the long way) exceeds PSI_RESET_SD^2 take the track's direction with
    the row's variance and no correlation; the others keep their state and factor."""
    from shepf_ros.core import bank
    from shepf_ros.core.linalg import chol_psd

    model, datum, layout, obs, X = setup()
    k = layout.index("psi")
    rng = np.random.default_rng(4)
    sd = np.radians([5.0, 30.0, 19.0, 21.0, 90.0])  # psi's sd per filter: 2nd, 4th, 5th too large
    S = np.empty((5, layout.dim, layout.dim))
    for b in range(5):
        L = np.tril(rng.normal(0.0, 0.3, (layout.dim, layout.dim)), -1) + np.eye(layout.dim)
        P = L @ L.T
        c = sd[b] / np.sqrt(P[k, k])
        P[k, :] *= c
        P[:, k] *= c
        S[b] = chol_psd(P)
    v = np.array([40.0, -30.0, 1.0])
    ctx = bank.StepContext(np.r_[v, 0.0, 0.0, 0.0], 0.1, np.eye(3), np.eye(3))
    x, S2 = bank._set_psi_from_track(X, S, Measurement.track(v), ctx, obs, 0.01)
    P_in = S @ np.swapaxes(S, -1, -2)
    lost = P_in[:, k, k] > bank.PSI_RESET_SD**2
    assert list(lost) == [False, True, False, True, True]
    np.testing.assert_array_equal(x[~lost], X[~lost])
    np.testing.assert_array_equal(S2[~lost], S[~lost])
    bv = X[lost][:, layout.indices_of(("bv_n", "bv_e"))]
    track = np.mod(np.arctan2(v[1] - bv[:, 1], v[0] - bv[:, 0]), 2 * np.pi)
    np.testing.assert_allclose(x[lost, k], track, atol=1e-12)
    P_out = S2[lost] @ np.swapaxes(S2[lost], -1, -2)
    np.testing.assert_allclose(P_out[:, k, k], 0.01, rtol=1e-9)
    others = np.delete(np.arange(layout.dim), k)
    np.testing.assert_allclose(P_out[:, k, others], 0.0, atol=1e-9)
    np.testing.assert_allclose(P_out[:, others][:, :, others], P_in[lost][:, others][:, :, others], rtol=1e-9)
