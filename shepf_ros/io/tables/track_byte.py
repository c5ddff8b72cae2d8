"""A flight's ``track`` column written as a signed byte, read back as the track angle.

Some sources store the integer track angle [deg] in a signed 8-bit field: a 323 deg course reads
323 - 256 = 67, a 200 deg course -56 (the shared Toulouse calibration flight, from the
``traffic`` samples, is one). Such a column holds values only in [-128, 128), negative ones
among them; a track in [0, 360) is never negative. The true angle is congruent to the value
modulo 256: ``b = value mod 256`` for ``b >= 104`` (``b + 256`` would pass 360), and ``b`` or
``b + 256`` below that, 104 deg apart on the circle. The direction of the flight's own motion
(the positions' centred difference over time) picks between the two.

A column with those values is read as a signed byte only where that reading agrees with the
motion and the plain one does not (their median angular distance to the motion, over the rows
that move): a track kept in (-180, 180], whose values can all lie in [-128, 128) on a flight
that never heads south, agrees with the motion as it is and stays untouched.
"""
from __future__ import annotations

import numpy as np

from shepf_ros.core.frames import wrap_deg
from shepf_ros.core.geodesy import WGS84_A

BYTE = 256.0  # [deg] the period of a track angle written as a signed 8-bit integer
MIN_ROWS = 10  # moving rows needed to judge a flight's column
MIN_MOTION_M = 1.0  # [m] a centred position difference shorter than this gives no direction
AGREES_DEG = 10.0  # median distance [deg] to the motion under which a reading agrees with it
DISAGREES_DEG = 30.0  # median distance [deg] over which the plain reading disagrees


def angle_between(a_deg: np.ndarray, b_deg: np.ndarray) -> np.ndarray:
    """|a - b| on the circle [deg], in [0, 180]."""
    return np.abs(wrap_deg(np.asarray(a_deg) - np.asarray(b_deg)))


def motion_direction(t_s: np.ndarray, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
    """(N,) direction of the positions' centred difference over time [deg from true north], NaN
    where it is shorter than ``MIN_MOTION_M`` or a position is missing (a local spherical
    approximation: directions, not distances, are wanted)."""
    lat = np.radians(np.asarray(lat_deg, float))
    n = WGS84_A * lat
    e = WGS84_A * np.radians(np.asarray(lon_deg, float)) * np.cos(np.nanmean(lat))
    if len(n) < 2:
        return np.full(len(n), np.nan)
    dn, de = np.gradient(n, t_s), np.gradient(e, t_s)  # (N,) [m/s]
    step = np.hypot(dn, de) * np.gradient(t_s)  # (N,) [m] about the centred difference's length
    return np.where(step >= MIN_MOTION_M, np.degrees(np.arctan2(de, dn)) % 360.0, np.nan)


def byte_reading(track_deg: np.ndarray, motion_deg: np.ndarray) -> np.ndarray:
    """(N,) track [deg, 0-360) of values written as signed bytes: ``value mod 256``, or that plus
    256 where below 104 and closer to the motion there (where the motion is unknown: closer to
    the row before's reading)."""
    b = np.mod(track_deg, BYTE)  # (N,) in [0, 256)
    out = b.copy()
    previous = np.nan
    for i in range(len(b)):
        if np.isfinite(b[i]) and b[i] + BYTE < 360.0:
            ref = motion_deg[i] if np.isfinite(motion_deg[i]) else previous
            if np.isfinite(ref) and angle_between(b[i] + BYTE, ref) < angle_between(b[i], ref):
                out[i] = b[i] + BYTE
        if np.isfinite(out[i]):
            previous = out[i]
    return out


def repair_signed_byte_track(t_s: np.ndarray, lat_deg: np.ndarray, lon_deg: np.ndarray,
                             track_deg: np.ndarray) -> np.ndarray | None:
    """The track (N,) [deg] of one flight's rows (sorted by time ``t_s`` [s]) read as signed
    bytes where the column is one (module docstring), else None (the column as it is)."""
    track = np.asarray(track_deg, float)
    finite = np.isfinite(track)
    if not finite.any() or track[finite].min() >= 0.0 or track[finite].min() < -BYTE / 2 \
            or track[finite].max() >= BYTE / 2:
        return None
    motion = motion_direction(np.asarray(t_s, float), lat_deg, lon_deg)
    judged = finite & np.isfinite(motion)
    if judged.sum() < MIN_ROWS:
        return None
    repaired = byte_reading(track, motion)
    plain = float(np.median(angle_between(track[judged] % 360.0, motion[judged])))
    as_byte = float(np.median(angle_between(repaired[judged], motion[judged])))
    if as_byte < AGREES_DEG and plain > DISAGREES_DEG:
        return repaired
    return None
