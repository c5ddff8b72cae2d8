#!/usr/bin/env python
"""Benchmark-only baseline: traffic's Kalman filter / smoother (traffic 2.13).

Usage:
    .venv-traffic/bin/python traffic_kf.py IN.parquet OUT.parquet --query Q.parquet

IN   kept fixes of ONE flight, traffic convention: timestamp (UTC), icao24,
     latitude, longitude [deg], altitude [ft baro], groundspeed [kt],
     track [deg], vertical_rate [ft/min], optional geoaltitude [ft].
Q    column ``timestamp``: query times (held-out fixes, not in IN).
OUT  one row per query time, in the order of Q:
     timestamp, kf_latitude, kf_longitude, ks_latitude, ks_longitude
     (NaN for query times outside the resampled span of IN).

Method, as an analyst uses traffic (see traffic/algorithms/filters/kalman.py
and docs/api_reference/traffic.algorithms.filters.rst of traffic):
    f   = Flight(df).resample("1s")
    p   = f.projection("lcc")            # = compute_xy()'s default projection
    fxy = f.compute_xy(p)
    kf  = fxy.filter(KalmanFilter6D()).compute_latlon_from_xy(p)
    ks  = fxy.filter(KalmanSmoother6D()).compute_latlon_from_xy(p)
then the filtered lat/lon are linearly interpolated in time at the query times.
The filters only rewrite x/y (and alt, gs, track, vr); lat/lon must be
recomputed from x/y with the same projection, hence compute_latlon_from_xy.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import pandas as pd
from traffic.algorithms.filters.kalman import KalmanFilter6D, KalmanSmoother6D
from traffic.core import Flight

REQUIRED = [
    "timestamp",
    "latitude",
    "longitude",
    "altitude",
    "groundspeed",
    "track",
    "vertical_rate",
]


def _utc(s: pd.Series) -> pd.Series:
    s = pd.to_datetime(s)
    if s.dt.tz is None:
        return s.dt.tz_localize("UTC")
    return s.dt.tz_convert("UTC")


def _seconds(ts: pd.Series, t0: pd.Timestamp) -> np.ndarray:
    return (ts - t0).dt.total_seconds().to_numpy(dtype=float)


def _interp_latlon(
    t_q: np.ndarray, t: np.ndarray, lat: np.ndarray, lon: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    ok = np.isfinite(lat) & np.isfinite(lon)
    t, lat, lon = t[ok], lat[ok], lon[ok]
    lon_u = np.unwrap(lon, period=360.0)  # safe across the antimeridian
    qlat = np.interp(t_q, t, lat, left=np.nan, right=np.nan)
    qlon = np.interp(t_q, t, lon_u, left=np.nan, right=np.nan)
    qlon = (qlon + 180.0) % 360.0 - 180.0
    return qlat, qlon


def run(df: pd.DataFrame, query: pd.DataFrame) -> pd.DataFrame:
    missing = [c for c in REQUIRED if c not in df.columns]
    if missing:
        raise ValueError(f"input lacks columns {missing}")
    df = df.copy()
    df["timestamp"] = _utc(df["timestamp"])
    if "icao24" not in df.columns:
        df["icao24"] = "000000"
    num = [c for c in REQUIRED[1:] + ["geoaltitude"] if c in df.columns]
    df[num] = df[num].astype(float)
    df = df.sort_values("timestamp").drop_duplicates("timestamp")

    flight = Flight(df).resample("1s")
    proj = flight.projection("lcc")  # default of Flight.compute_xy()
    fxy = flight.compute_xy(proj)
    kf = fxy.filter(KalmanFilter6D()).compute_latlon_from_xy(proj)
    ks = fxy.filter(KalmanSmoother6D()).compute_latlon_from_xy(proj)

    q_ts = _utc(query["timestamp"]).reset_index(drop=True)
    t0 = flight.data["timestamp"].iloc[0]
    t_q = _seconds(q_ts, t0)
    out = {"timestamp": q_ts}
    for name, f in (("kf", kf), ("ks", ks)):
        d = f.data
        lat, lon = _interp_latlon(
            t_q,
            _seconds(d["timestamp"], t0),
            d["latitude"].to_numpy(dtype=float),
            d["longitude"].to_numpy(dtype=float),
        )
        out[f"{name}_latitude"] = lat
        out[f"{name}_longitude"] = lon
    res = pd.DataFrame(out)
    for name in ("kf", "ks"):
        if res[f"{name}_latitude"].isna().all():
            print(f"traffic_kf: warning: all {name} outputs are NaN "
                  "(e.g. KS on a perfectly level segment: singular R)",
                  file=sys.stderr)
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[1])
    ap.add_argument("input", help="kept fixes of one flight (parquet)")
    ap.add_argument("output", help="output parquet")
    ap.add_argument("--query", required=True, help="parquet with 'timestamp'")
    a = ap.parse_args(argv)
    res = run(pd.read_parquet(a.input), pd.read_parquet(a.query))
    res.to_parquet(a.output, index=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
