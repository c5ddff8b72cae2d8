"""A normalised table (:func:`~shepf_ros.io.tables.columns.normalise`) -> flights.

A flight is one aircraft (``icao24``) without a gap in its airborne rows longer than
``gap_s`` (traffic's default: 10 minutes). Every row is accounted for in a flight's
:attr:`Flight.counts`: ``rows`` (all rows of the flight, dropped ones included) and the
reasons rows were dropped or repaired, each counted in the aircraft's flight that began last
before the row's time (else its first):

* ``on_ground``: ``onground`` true (dropped);
* ``time_missing``: no timestamp (dropped; counted in the aircraft's first flight);
* ``duplicate_timestamp``: a second row of the aircraft at a time already seen (dropped, the
  first one in the file kept);
* ``unsorted``: a row earlier than a row above it in the file (kept, sorted into place).

An aircraft without an airborne row with a time gives one flight without rows (all counted):
the runner reports it skipped.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from datetime import datetime, timezone

import numpy as np
import pandas as pd

DEFAULT_GAP_S = 600.0  # [s] a new flight after this long without a row (traffic's default)


@dataclass
class Flight:
    """One flight's rows (normalised columns, sorted by ``t_s``, no duplicates, airborne), its
    identity and the counts of its rows by what happened to them."""

    flight_id: str
    icao24: str
    callsign: str
    rows: pd.DataFrame
    start_s: float  # [s] epoch of the first row (NaN: no row had a time)
    end_s: float  # [s] epoch of the last row
    counts: Counter = field(default_factory=Counter)


def flight_id(icao24: str, start_s: float) -> str:
    """``icao24`` + the start time (UTC, to the second): ``4b43ac_20190524T211839Z``
    (``4b43ac_notime`` without one)."""
    if not np.isfinite(start_s):
        return f"{icao24}_notime"
    start = datetime.fromtimestamp(start_s, tz=timezone.utc)
    return f"{icao24}_{start:%Y%m%dT%H%M%SZ}"


def split_flights(table: pd.DataFrame, gap_s: float = DEFAULT_GAP_S) -> list[Flight]:
    """The flights of ``table`` in the order of their first row's time (then ``icao24``)."""
    if not gap_s > 0:
        raise ValueError(f"the flight gap must be positive [s], got {gap_s!r}")
    flights: list[Flight] = []
    for icao24, rows in table.groupby("icao24", sort=True):
        flights += _aircraft_flights(str(icao24), rows, gap_s)
    flights.sort(key=lambda f: (np.nan_to_num(f.start_s, nan=np.inf), f.icao24))
    return flights


def _aircraft_flights(icao24: str, rows: pd.DataFrame, gap_s: float) -> list[Flight]:
    timed = rows[rows["t_s"].notna()]
    t_file = timed["t_s"].to_numpy()  # (N,) in file order
    unsorted = np.r_[False, t_file[1:] < np.maximum.accumulate(t_file)[:-1]] if len(t_file) else []
    timed = timed.assign(unsorted=unsorted).sort_values("t_s", kind="stable")
    duplicate = timed["t_s"].duplicated(keep="first").to_numpy()
    ground = timed["onground"].to_numpy(dtype=bool)
    airborne = timed[~duplicate & ~ground]
    if airborne.empty:  # only on the ground, or no time: a flight without rows, its rows counted
        start = float(timed["t_s"].iloc[0]) if len(timed) else np.nan
        counts = Counter(rows=len(rows), on_ground=int(ground.sum()), time_missing=len(rows) - len(timed),
                         duplicate_timestamp=int(duplicate.sum()))
        return [Flight(flight_id(icao24, start), icao24, "", airborne.drop(columns="unsorted"), start,
                       float(timed["t_s"].iloc[-1]) if len(timed) else np.nan, +counts)]
    t = airborne["t_s"].to_numpy()  # (A,)
    starts = np.flatnonzero(np.r_[True, np.diff(t) > gap_s])  # (F,) first row of each flight
    ends = np.r_[starts[1:], len(t)]
    flights = []
    for a, b in zip(starts, ends, strict=True):
        part = airborne.iloc[a:b].drop(columns="unsorted").reset_index(drop=True)
        names = part["callsign"][part["callsign"] != ""]
        callsign = str(names.mode().iloc[0]) if len(names) else ""
        flights.append(Flight(flight_id(icao24, float(t[a])), icao24, callsign, part, float(t[a]),
                              float(t[b - 1]), Counter(rows=int(b - a))))

    def count(reason: str, at_s: np.ndarray) -> None:  # rows at these times [s]: the flight before
        for i in np.clip(np.searchsorted(t[starts], at_s, side="right") - 1, 0, None):
            flights[i].counts[reason] += 1

    t_all = timed["t_s"].to_numpy()
    count("duplicate_timestamp", t_all[duplicate])
    count("on_ground", t_all[ground & ~duplicate])
    count("unsorted", t_all[timed["unsorted"].to_numpy(dtype=bool) & ~duplicate])  # a drop, not a repair
    first = flights[0].counts
    first["time_missing"] += len(rows) - len(timed)
    first["rows"] += len(rows) - len(timed)
    for f in flights:
        f.counts["rows"] += f.counts["duplicate_timestamp"] + f.counts["on_ground"]
        f.counts = Counter({k: v for k, v in f.counts.items() if v})
    return flights
