"""Mode sub-models of the process ``x_k = f_q(x_{k-1}, u, dt)`` (paper eq. 32, made exact).

Inputs ``u = (v_n, v_e, v_d, a_n, a_e, a_d)``: measured ground velocity [m/s] and acceleration
[m/s^2] in the aircraft's *local* NED axes. Once per step (not per filter) they are mapped into
the model's frame by :class:`InputMap` ``A`` (3, 3), the Jacobian of the map at the step's
midpoint: in the tangent plane it is the exact rotation local NED -> datum NED; in the paper's
great-circle map it also carries the map's scale (the map is not conformal, so a rotation alone
is not enough), with the vertical kept as ``d = h0 - h``.

Per filter (every sigma point of every particle of every mode), with ``b`` the velocity-bias
state (zero if the layout has none):

* ``w = A (v - b)``, ``a = A a_meas``; in a *level* vertical sub-model the local vertical
  components of v and a are zero first (the aircraft holds its geodetic height, and in the
  tangent plane ``d`` then changes only by the earth's curvature);
* ground speed ``V = |w_h|``, along-track acceleration ``a_t = w_h . a_h / V``, turn rate
  ``omega = (w_n a_e - w_e a_n) / V^2`` (both zero below ``V_MIN``: a vehicle at rest does not
  turn by noise); step length ``L1 = V dt + a_t dt^2 / 2``;
* heading hold: ``psi`` kept, the step goes along ``psi``;
* turning: ``psi += theta`` with ``theta = omega dt``; the step is the chord of that arc,
  ``L1 sinc(theta / 2)`` along the mid-step heading ``psi + theta / 2`` (exact for a constant
  rate and speed);
* vertical: ``d += w_d dt + a_d dt^2 / 2``; bias states are constant;
* slow vehicles (ground speed below ``CRUISE_SPEED``): the horizontal step blends towards the
  velocity vector itself, ``w_h dt + a_h dt^2 / 2``, reached below ``SLOW_SPEED`` (a track has
  no meaning at rest; decisions.md C12). Above ``CRUISE_SPEED`` (every aircraft in flight) the
  step is the paper's.

With a turn-rate state ``omega`` in the layout, the turning model turns at that state's rate
instead of the inputs': a turn is then carried through a gap in the data at the rate estimated
before it. ``omega`` is a random walk in every mode (noise.py), and heading hold simply does not
use it: the modes then differ only in what they predict for ``psi`` (decisions.md C3).
"""
from __future__ import annotations

import numpy as np

from . import mode_kind
from .geodesy import Datum, great_circle_geodetic_to_ned, rotate_local_ned_to_datum
from .state import StateLayout

V_MIN = 0.5  # m/s
SLOW_SPEED, CRUISE_SPEED = 1.0, 3.0  # m/s: below, the step follows the velocity vector; above, psi
NORTH_STEP_M = 1.0  # finite-difference step of the great-circle map's Jacobian [m]


def input_map(projection: str, lat_deg: float, lon_deg: float, h_m: float, datum: Datum) -> np.ndarray:
    """(3, 3) map ``A`` of local NED displacements [m] at (lat, lon, h) into the model frame."""
    if projection == "tangent_plane":
        return rotate_local_ned_to_datum(np.eye(3), lat_deg, lon_deg, datum).T
    # great circle: finite differences of the map over 1 m north and 1 m east
    from .geodesy import metres_to_geodetic_residual

    dlat, dlon = metres_to_geodetic_residual(np.array([NORTH_STEP_M, 0.0]), np.array([0.0, NORTH_STEP_M]),
                                             lat_deg, h_m)
    n0, e0, _ = great_circle_geodetic_to_ned(lat_deg, lon_deg, h_m, datum)
    n1, e1, _ = great_circle_geodetic_to_ned(lat_deg + dlat, lon_deg + dlon, h_m, datum)
    A = np.zeros((3, 3))
    A[0, :2] = (n1 - n0) / NORTH_STEP_M
    A[1, :2] = (e1 - e0) / NORTH_STEP_M
    A[2, 2] = 1.0
    return A


def _per_filter(flags: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Flags shaped like a prefix of X's batch dims, broadcastable against X[..., 0]."""
    return flags.reshape(flags.shape + (1,) * (X.ndim - 1 - flags.ndim))


def kinematics(X: np.ndarray, u: np.ndarray, A: np.ndarray, layout: StateLayout, level: np.ndarray):
    """Velocity and acceleration of every filter in the model frame.

    X: (B, ..., n); u: (6,); A: (3, 3); level: bool flags shaped like a prefix of X's batch
    dims (e.g. (B,)). Returns ``w`` (B, ..., 3) [m/s] and ``a`` (B, ..., 3) [m/s^2].
    """
    v = np.broadcast_to(u[:3], X.shape[:-1] + (3,)).copy()
    if layout.has("bv_n"):
        v -= X[..., layout.indices_of(("bv_n", "bv_e", "bv_d"))]
    a = np.broadcast_to(u[3:], X.shape[:-1] + (3,)).copy()
    lv = _per_filter(np.asarray(level, bool), X)
    v[..., 2] = np.where(lv, 0.0, v[..., 2])
    a[..., 2] = np.where(lv, 0.0, a[..., 2])
    return v @ A.T, a @ A.T


def propagate(X: np.ndarray, u: np.ndarray, dt: float, A: np.ndarray, layout: StateLayout,
              kind: np.ndarray) -> np.ndarray:
    """One step of every filter's process model (module docstring).

    X: (B, ..., n) states (e.g. filters x sigma points); u (6,) local-NED inputs; A (3, 3) input
    map; kind: the modes' ModeKind codes (mode_kind.py), shaped like a prefix of X's batch dims.
    Returns the propagated states, shape of X, angles wrapped.
    """
    kind = np.asarray(kind)
    w, a = kinematics(X, u, A, layout, mode_kind.level(kind))
    V = np.hypot(w[..., 0], w[..., 1])
    moving = V >= V_MIN
    Vs = np.where(moving, V, 1.0)
    a_t = np.where(moving, (w[..., 0] * a[..., 0] + w[..., 1] * a[..., 1]) / Vs, 0.0)
    omega = np.where(moving, (w[..., 0] * a[..., 1] - w[..., 1] * a[..., 0]) / (Vs * Vs), 0.0)
    turn = _per_filter(mode_kind.turning(kind), X)
    k_omega = layout.index("omega") if layout.has("omega") else None
    if k_omega is not None:
        omega = X[..., k_omega]
    theta = np.where(turn, omega * dt, 0.0)
    chord = (V * dt + 0.5 * a_t * dt * dt) * np.sinc(theta / (2.0 * np.pi))  # np.sinc(x) = sin(pi x)/(pi x)
    psi = X[..., 3]
    heading = psi + 0.5 * theta
    beta = np.clip((V - SLOW_SPEED) / (CRUISE_SPEED - SLOW_SPEED), 0.0, 1.0)  # 0 slow .. 1 moving
    out = X.copy()
    along = (beta * chord * np.cos(heading), beta * chord * np.sin(heading))
    for i in (0, 1):
        out[..., i] += along[i] + (1.0 - beta) * (w[..., i] * dt + 0.5 * a[..., i] * dt * dt)
    out[..., 2] += w[..., 2] * dt + 0.5 * a[..., 2] * dt * dt
    out[..., 3] = psi + theta
    return layout.normalize(out)
