"""Estimates as tables: one flight's estimates -> a DataFrame, and a Parquet dataset of flights.

:func:`estimates_frame` gives one row per estimate, in the traffic convention plus the filter's
own columns:

=====================  ====================================================================
``flight_id``          ``icao24`` + start time (``4b43ac_20190524T211839Z``)
``icao24, callsign``   the aircraft
``timestamp``          the estimate's time, UTC datetime (ns)
``t_s``                the same, epoch seconds
``latitude``           WGS-84 latitude [deg] of the estimate (the model's projection inverted at
``longitude``          the datum: tangent plane or great circle)
``altitude_m``         WGS-84 ellipsoidal height [m] of the estimate
``altitude``           the same in ft: a *geometric* height, not the barometric altitude of the
                       input's ``altitude`` column (which the estimate does not reproduce)
``n_m, e_m, d_m``      position [m] in the NED frame at the flight's datum (``map_ned``)
``psi_deg``            track azimuth [deg] from north, [0, 360)
``sigma_*``            1-sigma of n, e, d [m] and psi [deg] (the covariance's diagonal)
``map_mode, p_MODE``   the most probable flight mode and each mode's probability
``nis, source``        the step's normalised innovation squared and what it fused
=====================  ====================================================================

:class:`FlightDataset` writes a directory that pandas, polars and traffic read:
``DIR/estimates/flight_id=ID/part-0.parquet`` (a hive-partitioned dataset: ``flight_id`` is
the partition, not a column of the files) and ``DIR/summary.parquet`` / ``DIR/summary.csv``, one
row per flight. A flight's file is written whole or not at all (renamed into place), so a rerun
can skip the flights of :meth:`FlightDataset.done_flights`. Each flight's summary row is written
as it comes too, to ``DIR/summary_rows/ID.parquet``, and folded into ``summary.parquet`` at
:meth:`FlightDataset.close`: a run that is killed (no ``close``) loses no summary row of a flight
it finished; the next run's summary has them.
"""
from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from shepf_ros.core.geodesy import Datum, model_ned_to_geodetic
from shepf_ros.io.tables.columns import FT_M

PART_FILE = "part-0.parquet"
ROWS_DIR = "summary_rows"  # one summary row per flight, until close


def estimates_frame(estimates: Sequence, *, flight_id: str, icao24: str, callsign: str,
                    datum: Datum | None, projection: str, mode_names: Sequence[str]) -> pd.DataFrame:
    """The estimates of one flight (each with ``t`` [s], ``x`` (4+,) n, e, d [m], psi [rad],
    ``P`` (4+, 4+), ``mode_probabilities`` (M,), ``map_mode``; ``core.types.Estimate`` or a
    smoothed step) as a table (module docstring). ``datum``: the NED frame's origin (None only
    without estimates); ``projection``: the model's (``tangent_plane`` / ``great_circle``)."""
    count = len(estimates)
    t = np.array([e.t for e in estimates], dtype=float)  # (T,)
    x = np.array([e.x[:4] for e in estimates], dtype=float).reshape(count, 4)  # (T, 4)
    var = np.array([np.diag(e.P)[:4] for e in estimates], dtype=float).reshape(count, 4)
    sigma = np.sqrt(np.clip(var, 0.0, None))  # (T, 4)
    probs = np.array([e.mode_probabilities for e in estimates], dtype=float).reshape(count, len(mode_names))
    if count and datum is None:
        raise ValueError("estimates without a datum cannot be placed on the earth")
    if count:
        lat, lon, h = model_ned_to_geodetic(x[:, 0], x[:, 1], x[:, 2], datum, projection)
    else:
        lat = lon = h = np.empty(0)
    frame = pd.DataFrame({
        "flight_id": _text(np.full(count, flight_id, dtype=object)),
        "icao24": _text(np.full(count, icao24, dtype=object)),
        "callsign": _text(np.full(count, callsign, dtype=object)),
        "timestamp": pd.to_datetime(np.round(t * 1e9).astype(np.int64), unit="ns", utc=True),
        "t_s": t,
        "latitude": np.asarray(lat, dtype=float),
        "longitude": np.asarray(lon, dtype=float),
        "altitude_m": np.asarray(h, dtype=float),
        "altitude": np.asarray(h, dtype=float) / FT_M,
        "n_m": x[:, 0], "e_m": x[:, 1], "d_m": x[:, 2],
        "psi_deg": np.degrees(x[:, 3]),
        "sigma_n_m": sigma[:, 0], "sigma_e_m": sigma[:, 1], "sigma_d_m": sigma[:, 2],
        "sigma_psi_deg": np.degrees(sigma[:, 3]),
        "map_mode": _text(np.array([mode_names[int(e.map_mode)] for e in estimates], dtype=object)),
    })
    for i, name in enumerate(mode_names):
        frame[f"p_{name}"] = probs[:, i]
    frame["nis"] = np.array([_nis(e) for e in estimates], dtype=float)
    frame["source"] = _text(np.array([getattr(e, "diagnostics", {}).get("source", "") for e in estimates],
                                     dtype=object))
    return frame


def _text(values: np.ndarray) -> pd.Series:
    """A string column, typed even when empty (an empty flight's file has the others' schema)."""
    return pd.Series(values, dtype="str")


def _nis(estimate) -> float:
    nis = getattr(estimate, "innovation_nis", None)
    return math.nan if nis is None else float(nis)


class FlightDataset:
    """The output directory of many flights (module docstring). ``write`` each flight's frame,
    ``add_summary`` its summary row, ``close`` to write the summary (merged with the rows of a
    previous run for the flights not written again)."""

    def __init__(self, out_dir: Path):
        self.out_dir = Path(out_dir)
        self.estimates_dir = self.out_dir / "estimates"
        self.rows_dir = self.out_dir / ROWS_DIR
        self.estimates_dir.mkdir(parents=True, exist_ok=True)
        self.summary_rows: list[dict] = []  # this run's rows, in the order they came

    def flight_dir(self, flight_id: str) -> Path:
        return self.estimates_dir / f"flight_id={flight_id}"

    def done_flights(self) -> set[str]:
        """The flights whose estimates are written (a previous run's included)."""
        return {p.parent.name.partition("=")[2] for p in self.estimates_dir.glob(f"flight_id=*/{PART_FILE}")}

    def write(self, flight_id: str, frame: pd.DataFrame) -> Path:
        """Write one flight's estimates (``flight_id`` becomes the partition); returns the file."""
        target_dir = self.flight_dir(flight_id)
        target_dir.mkdir(parents=True, exist_ok=True)
        target = target_dir / PART_FILE
        _write_whole(frame.drop(columns=["flight_id"], errors="ignore").reset_index(drop=True), target)
        return target

    def add_summary(self, row: dict) -> None:
        """One flight's summary row (a ``flight_id`` key required), written at once to
        ``summary_rows/ID.parquet``; replaces an earlier row of that flight."""
        if "flight_id" not in row:
            raise ValueError("a summary row needs a 'flight_id'")
        self.summary_rows.append(dict(row))
        self.rows_dir.mkdir(exist_ok=True)
        _write_whole(pd.DataFrame([row]), self.rows_dir / f"{row['flight_id']}.parquet")

    def _row_files(self) -> list[Path]:
        return sorted(self.rows_dir.glob("*.parquet"))

    def summary(self) -> pd.DataFrame:
        """The summary rows written since the last :meth:`close` (this run's, and those of a run
        killed before its close) over the last closed summary (its rows of other flights kept):
        :func:`summary_table`."""
        rows = [pd.read_parquet(f).iloc[0].to_dict() for f in self._row_files()]
        previous = self.out_dir / "summary.parquet"
        return summary_table(rows, pd.read_parquet(previous) if previous.is_file() else None)

    def close(self) -> pd.DataFrame:
        """Write ``summary.parquet`` and ``summary.csv``, then drop the row files they now hold
        (and their directory, once empty); returns the summary."""
        files = self._row_files()
        table = self.summary()
        _write_whole(table, self.out_dir / "summary.parquet")
        table.to_csv(self.out_dir / "summary.csv", index=False)
        for f in files:
            f.unlink()
        if self.rows_dir.is_dir() and not any(self.rows_dir.iterdir()):
            self.rows_dir.rmdir()
        return table


def _write_whole(frame: pd.DataFrame, target: Path) -> None:
    """``frame`` to the Parquet file ``target``, whole or not at all (written aside, renamed)."""
    tmp = target.with_name(f".{target.name}.tmp")
    frame.to_parquet(tmp, index=False)
    os.replace(tmp, target)


def summary_table(rows: list[dict], previous: pd.DataFrame | None = None) -> pd.DataFrame:
    """Summary rows (dicts with a ``flight_id``) as a table, over ``previous`` (its rows of other
    flights kept), sorted by ``start``, then ``flight_id``; the count columns (``rejected_*``,
    ``rows_*``) 0-filled where a flight had none."""
    new = pd.DataFrame(rows)
    if previous is not None and len(previous):
        kept = previous[~previous["flight_id"].isin(new["flight_id"])] if len(new) else previous
        new = pd.concat([df for df in (kept, new) if len(df)], ignore_index=True)
    if new.empty:
        return pd.DataFrame({"flight_id": pd.Series(dtype=object)})
    new = new.drop_duplicates("flight_id", keep="last")
    for name in new.columns:
        if name.startswith(("rejected_", "rows_")):
            new[name] = new[name].fillna(0).astype(np.int64)
    keys = [k for k in ("start", "flight_id") if k in new.columns]
    return new.sort_values(keys, kind="stable").reset_index(drop=True)
