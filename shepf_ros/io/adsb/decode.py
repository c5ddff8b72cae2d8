"""Mode S decoding with rs1090 (the decoder of the traffic library; no decoder of our own).

rs1090 returns a dict per frame (``df``, ``icao24``, ``bds`` and the fields of that message:
``altitude`` [ft], ``groundspeed`` [kt], ``track`` [deg], ``vertical_rate`` [ft/min],
``NUCp`` / ``NACp``, ``parity``, ``lat_cpr`` / ``lon_cpr``, ``callsign``, ...) or None when the
CRC fails. Positions: one frame against a reference position (CPR local decoding, valid within
180 NM airborne, 45 NM on the surface), or an even / odd pair (global decoding; its batch
decoder resolves the second frame of the pair). Non-hex input makes rs1090 panic, so the
frame is checked first (``frames.frame_hex``) and a panic is one more decoding failure.
"""
from __future__ import annotations

import rs1090

from .frames import frame_hex


def decode(hex_: str, reference: tuple[float, float] | None = None) -> dict | None:
    """rs1090's reading of one frame (with ``reference`` (lat, lon) [deg]: its CPR position
    decoded locally against it), or None if it does not decode."""
    if frame_hex(hex_) is None:
        return None
    try:
        return rs1090.decode(hex_, reference=reference)
    except BaseException as exc:  # pyo3's PanicException derives from BaseException
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        return None


def decode_pair(first: tuple[float, str], second: tuple[float, str],
                reference: tuple[float, float] | None = None) -> tuple[float, float] | None:
    """Global CPR decoding of two position frames ``(stamp [s], hex)`` of opposite parity:
    the (lat, lon) [deg] of ``second``, or None. ``reference`` picks the quadrant of a surface
    position."""
    try:
        out = rs1090.decode([first[1], second[1]], [first[0], second[0]], reference=reference)
    except BaseException as exc:
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        return None
    lat, lon = out[1].get("latitude"), out[1].get("longitude")
    return None if lat is None or lon is None else (float(lat), float(lon))
