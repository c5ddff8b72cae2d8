"""Synthetic ADS-B frames for tests and the benchmark (a test-only Mode S *encoder*; the
product decodes with rs1090, which is this encoder's oracle in test_adsb_synthetic.py).

DF17 extended squitters: airborne position (type code 11, barometric altitude in 25 ft
steps, CPR-encoded latitude / longitude, even or odd), airborne velocity (type code 19,
subtype 1: east / north ground speed [kt], vertical rate [ft/min]) and identification (type
code 4). :func:`straight_flight` simulates one aircraft at constant ground velocity.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from shepf_ros.core.geodesy import Datum, ned_to_geodetic

CRC_GENERATOR = 0xFFF409
NZ = 15
CPR_BITS = 1 << 17
CHARSET = "#ABCDEFGHIJKLMNOPQRSTUVWXYZ##### ###############0123456789######"
FT, KT, FPM = 0.3048, 1852.0 / 3600.0, 0.3048 / 60.0


def crc24(data: bytes) -> int:
    """Mode S parity of ``data`` (the frame without its last 3 bytes)."""
    c = 0
    for byte in data:
        c ^= byte << 16
        for _ in range(8):
            c = ((c << 1) ^ CRC_GENERATOR) if c & 0x800000 else (c << 1)
            c &= 0xFFFFFF
    return c


def squitter(icao: int, me: int) -> str:
    """DF17 (capability 5) frame of the 56-bit ME field ``me``, with its parity, as hex."""
    body = bytes([0x8D]) + icao.to_bytes(3, "big") + me.to_bytes(7, "big")
    return (body + crc24(body).to_bytes(3, "big")).hex()


def _nl(lat: float) -> int:
    if abs(lat) >= 87.0:
        return 2 if abs(lat) == 87.0 else 1
    if lat == 0.0:
        return 59
    a = 1.0 - math.cos(math.pi / (2 * NZ))
    return int(math.floor(2 * math.pi / math.acos(1.0 - a / math.cos(math.radians(lat)) ** 2)))


def cpr_encode(lat: float, lon: float, odd: bool) -> tuple[int, int]:
    """Airborne CPR (17 bits) of ``lat``, ``lon`` [deg], even or odd."""
    i = int(odd)
    dlat = 360.0 / (4 * NZ - i)
    yz = math.floor(CPR_BITS * (lat % dlat) / dlat + 0.5)
    rlat = dlat * (yz / CPR_BITS + math.floor(lat / dlat))
    dlon = 360.0 / max(_nl(rlat) - i, 1)
    xz = math.floor(CPR_BITS * (lon % dlon) / dlon + 0.5)
    return yz % CPR_BITS, xz % CPR_BITS


def position(icao: int, lat: float, lon: float, alt_ft: float, odd: bool) -> str:
    n = int(round((alt_ft + 1000.0) / 25.0))
    alt = ((n & 0x7F0) << 1) | 0x010 | (n & 0x00F)
    yz, xz = cpr_encode(lat, lon, odd)
    me = (11 << 51) | (alt << 36) | (int(odd) << 34) | (yz << 17) | xz
    return squitter(icao, me)


def velocity(icao: int, v_north_kt: float, v_east_kt: float, vrate_fpm: float) -> str:
    ew, ns, vr = int(round(v_east_kt)), int(round(v_north_kt)), int(round(abs(vrate_fpm) / 64.0))
    me = (19 << 51) | (1 << 48) | (int(ew < 0) << 42) | ((abs(ew) + 1) << 32) | (int(ns < 0) << 31)
    me |= ((abs(ns) + 1) << 21) | (int(vrate_fpm < 0) << 19) | ((vr + 1) << 10)
    return squitter(icao, me)


def identification(icao: int, callsign: str) -> str:
    chars = 0
    for ch in callsign.upper().ljust(8)[:8]:
        chars = (chars << 6) | CHARSET.index(ch)
    return squitter(icao, (4 << 51) | chars)


@dataclass(frozen=True)
class FrameRow:
    """A synthetic frame: reception time [s] and hex."""

    stamp: float
    hex: str


def straight_flight(icao: int, datum: Datum, t0: float, duration_s: float, *, start_ned=(0.0, 0.0, -3000.0),
                    v_ned=(150.0, 50.0, 0.0), rate_hz: float = 2.0, callsign: str = "TEST") -> list[FrameRow]:
    """Frames of one aircraft flying at constant ground velocity ``v_ned`` [m/s] from
    ``start_ned`` [m] (NED at ``datum``): positions (even / odd alternating) and velocities each
    at ``rate_hz``, a quarter period apart, and an identification every 5 s."""
    rows = []
    period = 1.0 / rate_hz
    vn, ve, vd = v_ned
    for k in range(int(duration_s * rate_hz)):
        t = k * period
        n, e, d = (start_ned[0] + vn * t, start_ned[1] + ve * t, start_ned[2] + vd * t)
        lat, lon, h = ned_to_geodetic(n, e, d, datum)
        frame = position(icao, float(lat), float(lon), float(h) / FT, bool(k % 2))
        rows.append(FrameRow(t0 + t, frame))
        rows.append(FrameRow(t0 + t + period / 4, velocity(icao, vn / KT, ve / KT, -vd / FPM)))
        if k % int(5 * rate_hz) == 0:
            rows.append(FrameRow(t0 + t + period / 2, identification(icao, callsign)))
    return rows
