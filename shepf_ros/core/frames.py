"""Axes, rotations, angle wrapping and gravity: the one place for them (numpy only, no ROS).

Conventions. ROS (REP 103) uses ENU world axes with a FLU body (x forward, y left, z up); the
aerospace convention, the core's and MAVLink's, is NED world axes with an FRD body. A rotation
matrix ``R`` (3, 3) maps body vectors into world axes. Quaternions are in ROS's order
``(x, y, z, w)``. Euler angles are the aerospace z-y-x sequence (yaw, then pitch, then roll).

Angles: :func:`wrap_pi` to [-pi, pi) (differences), :func:`wrap_2pi` to [0, 2 pi) (the
azimuth psi), :func:`wrap_deg` to (-180, 180] deg.
"""
from __future__ import annotations

import math

import numpy as np

GRAVITY = 9.80665  # standard gravity [m/s^2] (also the mG scale of MAVLink's SCALED_IMU)
TWO_PI = 2.0 * np.pi

# ENU <-> NED world axes (a swap of x and y and a flip of z: its own inverse), and FLU <-> FRD body.
ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FLU_FRD = np.diag([1.0, -1.0, -1.0])


# ------------------------------------------------------------------------------------ axes
def ned_to_enu(v_ned) -> np.ndarray:
    """Vector(s) (..., 3) in NED axes -> ENU axes (REP 103): (e, n, -d); also ENU -> NED."""
    v = np.asarray(v_ned, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def frd_to_flu(v_frd) -> np.ndarray:
    """Body vector(s) (..., 3) in FRD axes -> FLU axes (REP 103 base_link): (x, -y, -z)."""
    v = np.asarray(v_frd, dtype=float)
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


def ned_frd_to_enu_flu(r_ned_frd) -> np.ndarray:
    """Attitude FRD -> NED (3, 3) -> the same body's attitude FLU -> ENU (3, 3) (REP 103)."""
    return ENU_NED @ np.asarray(r_ned_frd, dtype=float) @ FLU_FRD


# ------------------------------------------------------------------------------- rotations
def quaternion_to_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """Unit quaternion (x, y, z, w) -> rotation matrix (3, 3); normalised first.

    Raises ``ValueError`` for a zero or non-finite quaternion."""
    q = np.array([w, x, y, z], dtype=float)
    norm = float(np.linalg.norm(q))
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"orientation quaternion is not usable: {q[1:]}, w={w}")
    w, x, y, z = q / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """Rotation matrix (3, 3) -> unit quaternion (x, y, z, w) with w >= 0 (Shepperd's method)."""
    r = np.asarray(r, dtype=float)
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + r[i, i] - r[j, j] - r[k, k], 1e-300))
        v = [0.0, 0.0, 0.0]
        v[i] = 0.25 * s
        v[j] = (r[j, i] + r[i, j]) / s
        v[k] = (r[k, i] + r[i, k]) / s
        q = v[0], v[1], v[2], (r[k, j] - r[j, k]) / s
    x, y, z, w = q
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    return float(x), float(y), float(z), float(w)


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Roll, pitch, yaw [rad] (Z-Y-X, aerospace) -> body-to-world rotation (3, 3)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def matrix_to_rpy(r: np.ndarray) -> tuple[float, float, float]:
    """Body-to-world rotation (3, 3) -> roll, pitch, yaw [rad] (Z-Y-X); inverse of
    :func:`rpy_to_matrix` for |pitch| < pi / 2."""
    return (math.atan2(r[2, 1], r[2, 2]), -math.asin(max(-1.0, min(1.0, r[2, 0]))),
            math.atan2(r[1, 0], r[0, 0]))


def yaw_quaternion(psi: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a rotation by ``psi`` [rad] about the z axis (down in a
    ``*_ned`` frame, so positive = clockwise from north seen from above)."""
    return 0.0, 0.0, math.sin(0.5 * psi), math.cos(0.5 * psi)


# ---------------------------------------------------------------------------------- angles
def wrap_pi(a):
    """Wrap angles [rad] to [-pi, pi)."""
    return np.mod(np.asarray(a, dtype=float) + np.pi, TWO_PI) - np.pi


def wrap_2pi(a):
    """Wrap angles [rad] to [0, 2 pi) (the azimuth's range)."""
    return np.mod(np.asarray(a, dtype=float), TWO_PI)


def wrap_deg(a):
    """Wrap angles [deg] to (-180, 180]."""
    return 180.0 - np.mod(180.0 - np.asarray(a, dtype=float), 360.0)
