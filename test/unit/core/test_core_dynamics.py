"""Mode process models (core.dynamics) against closed forms and independent geodesy.

Oracles: the exact circular arc of a constant-rate, constant-speed turn; the constant-
acceleration closed forms of the straight and vertical motions; a level track built here with
pymap3d (constant geodetic height, tangent-plane straight line) and its inputs obtained by
differentiating it finely; a finite-difference Jacobian of the great-circle map computed here;
pymap3d's ENU/ECEF/NED vector rotations.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pymap3d
import pytest

from shepf_ros.core.dynamics import input_map, propagate
from shepf_ros.core.estimators import step_context
from shepf_ros.core.geodesy import Datum, great_circle_geodetic_to_ned, rotate_local_ned_to_datum
from shepf_ros.core.mode_kind import ModeKind
from shepf_ros.core.model_file import parse_model
from shepf_ros.core.observation import Observer
from shepf_ros.core.state import StateLayout

DATUM = Datum(29.3, 90.9, 3567.5)
DT = 0.1
TWO_PI = 2.0 * np.pi


def arc(n0, e0, psi0, V, omega, t):
    """Exact position on a constant-rate turn: d(n, e)/dt = V (cos psi, sin psi), psi = psi0 + omega t."""
    r = V / omega
    return (n0 + r * (np.sin(psi0 + omega * t) - np.sin(psi0)),
            e0 - r * (np.cos(psi0 + omega * t) - np.cos(psi0)))


# A fast turn so that every term matters at the centimetre level: 250 m/s at 15 deg/s (radius
# 955 m), 1.5 deg per 0.1 s step. Dropping the chord factor sinc(theta/2) lengthens each step by
# theta^2/24 = 2.9e-5, i.e. ~5 cm over the 1.9 km the turn moves; dropping the mid-step heading
# turns every chord by 0.75 deg (~25 m); a 1 % rate error misses the end heading by 1.8 deg (~30 m).
V_TURN = 250.0
OMEGA = np.radians(15.0)
STEPS = 120  # 180 deg


@pytest.mark.parametrize("direction", [1.0, -1.0])
@pytest.mark.parametrize("rate_from", ["inputs", "omega_state"])
def test_constant_rate_half_turn_ends_on_the_exact_arc(rate_from, direction):
    om = direction * OMEGA
    layout = StateLayout.build(False, False, turn_rate=rate_from == "omega_state")
    psi0 = 5.5  # crosses north (2 pi -> 0) during the turn when turning right
    X = np.zeros((1, layout.dim))
    X[0, :4] = 100.0, -200.0, -1500.0, psi0
    if rate_from == "omega_state":
        X[0, layout.index("omega")] = om
    A = np.eye(3)
    for k in range(STEPS):
        psi = psi0 + om * k * DT  # inputs at the start of the step (t_prev)
        v = V_TURN * np.array([np.cos(psi), np.sin(psi), 0.0])
        a = V_TURN * om * np.array([-np.sin(psi), np.cos(psi), 0.0])
        if rate_from == "omega_state":
            a = np.zeros(3)  # the turn rate must come from the state alone
        X = propagate(X, np.r_[v, a], DT, A, layout, np.array([ModeKind.TURNING_CONSTANT_HEIGHT]))
    t = STEPS * DT
    n_end, e_end = arc(100.0, -200.0, psi0, V_TURN, om, t)
    err = np.hypot(X[0, 0] - n_end, X[0, 1] - e_end)
    assert err < 0.01, f"end of the turn {err:.4f} m from the exact arc"
    assert abs(np.mod(X[0, 3] - (psi0 + om * t) + np.pi, TWO_PI) - np.pi) < 1e-9
    assert X[0, 2] == -1500.0  # level: no vertical motion
    assert abs(abs(np.mod(X[0, 3] - psi0, TWO_PI)) - np.pi) < 1e-9  # half a turn


def test_heading_hold_and_vertical_motion_with_constant_acceleration_are_exact():
    """Straight leg along psi with along-track acceleration, and a descent with constant
    vertical acceleration: s = V t + a t^2 / 2 in closed form."""
    layout = StateLayout.build(False, False)
    psi, V0, a_t, vd0, a_d = 1.1, 60.0, 1.5, 3.0, -0.2
    X = np.array([[0.0, 0.0, -2000.0, psi]])
    for k in range(100):
        t = k * DT
        V, vd = V0 + a_t * t, vd0 + a_d * t
        u = np.r_[V * np.cos(psi), V * np.sin(psi), vd, a_t * np.cos(psi), a_t * np.sin(psi), a_d]
        X = propagate(X, u, DT, np.eye(3), layout, np.array([ModeKind.HEADING_HOLD_DESCENT]))
    T = 100 * DT
    s = V0 * T + 0.5 * a_t * T * T
    np.testing.assert_allclose(X[0, :2], [s * np.cos(psi), s * np.sin(psi)], atol=1e-9)
    np.testing.assert_allclose(X[0, 2], -2000.0 + vd0 * T + 0.5 * a_d * T * T, atol=1e-9)
    assert X[0, 3] == psi


def test_velocity_bias_state_is_subtracted_from_the_input():
    """The step uses v - b: a state bias equal to the input velocity leaves the vehicle still."""
    layout = StateLayout.build(True, False)
    X = np.zeros((2, layout.dim))
    X[:, 3] = 0.3
    b = np.array([20.0, 10.0, -2.0])
    X[1, layout.indices_of(("bv_n", "bv_e", "bv_d"))] = b
    u = np.r_[b, 0.0, 0.0, 0.0]
    out = propagate(X, u, 1.0, np.eye(3), layout, np.full(2, ModeKind.HEADING_HOLD_DESCENT))
    np.testing.assert_allclose(out[1, :3], 0.0, atol=1e-12)
    V = np.hypot(20.0, 10.0)
    np.testing.assert_allclose(out[0, :3], [V * np.cos(0.3), V * np.sin(0.3), -2.0])


# ------------------------------------------------------------------ level flight far from the datum
H_LEVEL = DATUM.h_m + 2000.0


def level_truth(t, n0, e0, vn, ve):
    """Straight tangent-plane track at constant geodetic height (pymap3d): (n, e, d) each (T,)."""
    n, e = n0 + vn * t, e0 + ve * t
    d = np.full_like(n, DATUM.h_m - H_LEVEL)
    for _ in range(6):  # dh/dd = -cos(angle between the normals) ~ -1
        _, _, h = pymap3d.ned2geodetic(n, e, d, DATUM.lat_deg, DATUM.lon_deg, DATUM.h_m)
        d = d + (h - H_LEVEL)
    return n, e, d


def local_inputs(t, n0, e0, vn, ve):
    """Datum-axes velocity and acceleration of the truth (central differences), rotated into the
    local NED axes at the true position (the simulator's convention)."""
    eps_v, eps_a = 1e-2, 1.0
    _, _, dm = level_truth(t - eps_v, n0, e0, vn, ve)
    _, _, dp = level_truth(t + eps_v, n0, e0, vn, ve)
    n, e, d = level_truth(t, n0, e0, vn, ve)
    _, _, dm2 = level_truth(t - eps_a, n0, e0, vn, ve)
    _, _, dp2 = level_truth(t + eps_a, n0, e0, vn, ve)
    v_datum = np.column_stack([np.full_like(t, vn), np.full_like(t, ve), (dp - dm) / (2 * eps_v)])
    a_datum = np.column_stack([np.zeros_like(t), np.zeros_like(t), (dp2 - 2 * d + dm2) / eps_a**2])
    lat, lon, _ = pymap3d.ned2geodetic(n, e, d, DATUM.lat_deg, DATUM.lon_deg, DATUM.h_m)
    R = np.stack([rotate_local_ned_to_datum(np.eye(3)[i], lat, lon, DATUM) for i in range(3)], axis=-1)
    v_loc = np.einsum("kji,kj->ki", R, v_datum)  # R^T v
    a_loc = np.einsum("kji,kj->ki", R, a_datum)
    return (n, e, d), v_loc, a_loc


def level_model():
    return parse_model({
        "datum": {"lat_deg": DATUM.lat_deg, "lon_deg": DATUM.lon_deg, "h_m": DATUM.h_m},
        "modes": [{"name": "HH_CH", "lateral": "heading_hold", "vertical": "constant_height"}],
        "noise": {"R0": [9.0, 9.0, 25.0]},
    })


def test_level_dead_reckoning_50km_out_holds_geodetic_height_for_600s():
    model = level_model()
    layout = model.layout
    observer = Observer(DATUM, model.projection, layout)
    n0, e0 = 30e3, 40e3  # 50 km from the datum
    vn, ve = 100.0 * np.cos(np.radians(60)), 100.0 * np.sin(np.radians(60))
    t = np.arange(0, 6001) * DT
    (n, e, d), v_loc, a_loc = local_inputs(t, n0, e0, vn, ve)
    assert np.abs(v_loc[:, 2]).max() < 1e-5  # level: no local vertical velocity
    assert d[-1] - d[0] > 500.0  # the plane rises above the curved earth: d changes a lot
    x = np.array([n[0], e[0], d[0], np.arctan2(ve, vn)])
    worst = 0.0
    for k in range(t.size - 1):
        u = np.r_[v_loc[k], a_loc[k]]
        ctx = step_context(model, observer, SimpleNamespace(x=x), u, DT)
        x = propagate(x[None], u, DT, ctx.A_mid, layout, np.array([ModeKind.HEADING_HOLD_CONSTANT_HEIGHT]))[0]
        worst = max(worst, float(np.linalg.norm(x[:3] - [n[k + 1], e[k + 1], d[k + 1]])))
    _, _, h = pymap3d.ned2geodetic(*x[:3], DATUM.lat_deg, DATUM.lon_deg, DATUM.h_m)
    assert worst < 1.0, f"dead reckoning {worst:.3f} m from the truth (3-D)"
    # With perfect inputs the scheme is exact to second order in dt (input map at the step's
    # midpoint, local vertical of a level mode removed): the truth is met to ~2e-5 m. Mapping
    # with the step's start instead of its midpoint, or keeping the level mode's local vertical
    # acceleration (the curvature term), each costs ~5 cm here: the 1 cm bounds catch both.
    assert worst < 0.01, f"dead reckoning {worst:.4f} m from the truth (3-D)"
    assert abs(h - H_LEVEL) < 0.01, f"geodetic height drifted by {h - H_LEVEL:.4f} m"


# ------------------------------------------------------------------ input maps
POINT = (29.52, 91.25, 5400.0)  # ~40 km north-east of the datum


def test_great_circle_input_map_is_the_maps_jacobian():
    """A (3, 3) against central differences of great_circle_geodetic_to_ned over local
    displacements (pymap3d's exact local NED at the point), 1 m each way."""
    lat, lon, h = POINT
    A = input_map("great_circle", lat, lon, h, DATUM)
    J = np.zeros((2, 2))
    for j, (dn, de) in enumerate(((1.0, 0.0), (0.0, 1.0))):
        pts = []
        for s in (1.0, -1.0):
            la, lo, hh = pymap3d.ned2geodetic(s * dn, s * de, 0.0, lat, lon, h)
            pts.append(np.array(great_circle_geodetic_to_ned(la, lo, hh, DATUM)[:2]))
        J[:, j] = (pts[0] - pts[1]) / 2.0
    np.testing.assert_allclose(A[:2, :2], J, atol=2e-6)
    np.testing.assert_array_equal(A[2], [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(A[:2, 2], [0.0, 0.0])
    # the map is not conformal-by-rotation: its scale differs from one by more than the tolerance
    assert abs(np.linalg.det(J) - 1.0) > 1e-4


def test_tangent_plane_input_map_is_pymap3d_rotation():
    lat, lon, h = POINT
    A = input_map("tangent_plane", lat, lon, h, DATUM)
    B = np.zeros((3, 3))
    for j in range(3):
        n, e, d = np.eye(3)[j]
        x, y, z = pymap3d.enu2uvw(e, n, -d, lat, lon)  # local NED unit vector -> ECEF
        B[:, j] = pymap3d.ecef2nedv(x, y, z, DATUM.lat_deg, DATUM.lon_deg)
    np.testing.assert_allclose(A, B, atol=1e-12)
    assert abs(A[0, 2]) > 1e-3  # 40 km out the local down axis is visibly tilted
