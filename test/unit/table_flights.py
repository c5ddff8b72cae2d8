"""Synthetic trajectory tables in the traffic / OpenSky convention, for the table tests.

Straight constant-speed, constant-climb flights (the property under test never needs a long or
curved one); positions from the flat-earth small-step formula, good enough for an input."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

FT, KT, FPM = 0.3048, 1852.0 / 3600.0, 0.3048 / 60.0
T0 = 1533106800.0  # 2018-08-01T07:00:00Z [s]


def flight_rows(icao24: str, start_s: float, seconds: int, lat0: float = 47.0, lon0: float = 8.0,
                track_deg: float = 90.0, groundspeed_kt: float = 200.0, vertical_rate_fpm: float = 0.0,
                altitude_ft: float = 10_000.0, period_s: float = 1.0, callsign: str = "") -> pd.DataFrame:
    """One aircraft's rows every ``period_s`` over ``seconds`` from ``start_s`` [epoch s]."""
    t = start_s + np.arange(0.0, seconds, period_s)  # (R,)
    dt = t - start_s
    v = groundspeed_kt * KT
    north, east = v * dt * math.cos(math.radians(track_deg)), v * dt * math.sin(math.radians(track_deg))
    alt = altitude_ft + vertical_rate_fpm * dt / 60.0
    return pd.DataFrame({
        "timestamp": pd.to_datetime(t, unit="s", utc=True),
        "icao24": icao24,
        "callsign": callsign or icao24.upper(),
        "latitude": lat0 + np.degrees(north / 6.371e6),
        "longitude": lon0 + np.degrees(east / (6.371e6 * math.cos(math.radians(lat0)))),
        "altitude": alt,
        "geoaltitude": alt + 500.0,
        "groundspeed": groundspeed_kt,
        "track": track_deg,
        "vertical_rate": vertical_rate_fpm,
    })


def interleaved(*flights: pd.DataFrame) -> pd.DataFrame:
    """The rows of several aircraft in one table, sorted by time (as a receiver logs them)."""
    table = pd.concat(flights, ignore_index=True)
    return table.sort_values("timestamp", kind="stable").reset_index(drop=True)


def fast_params(tmp_path, method: str = "sr_ukf", rate_hz: float = 1.0):
    """A parameter file with a cheap method and a slow grid (the table properties do not need
    the particle filter at 10 Hz): its path."""
    path = tmp_path / "estimator.yaml"
    path.write_text(f"estimator:\n  ros__parameters:\n    method: {method}\n    rate_hz: {rate_hz}\n")
    return path
