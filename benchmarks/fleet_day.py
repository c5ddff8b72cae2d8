"""Check a ``shepf-fleet`` run over a whole table (issue 17's whole-day target): did every flight
with at least 3 fixes get estimates, and does the summary say why each other flight has none?

    .venv/bin/shepf-fleet TABLE --out DIR --workers 2          # the run (resumable)
    python benchmarks/fleet_day.py TABLE DIR [--out FILE]      # this check, also on a part-run

The table is split into flights by the product's own reader and split (``read_table``,
``split_flights``, the defaults ``shepf-fleet`` uses); each flight's fixes are its rows with a
finite latitude and longitude. The output is read back from ``DIR``: the estimates dataset
(``estimates/flight_id=.../part-0.parquet``) and the summary (``summary.parquet`` merged with the
``summary_rows/`` of a run not yet closed). Prints one table: flights in the table, done so far,
with >= 3 fixes, of those with estimates / skipped (by reason) / failed / not done yet; flights
with fewer fixes; flight hours; estimator seconds per flight hour; and each flight with >= 3
fixes but no estimates, with its reason. Exit status 1 if a flight with >= 3 fixes is done
without estimates (the target: every such flight gets estimates).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

MIN_FIXES = 3


def table_flights(table: Path) -> pd.DataFrame:
    """One row per flight of ``table``: flight_id, fixes (rows with a finite position)."""
    from shepf_ros.io.tables.flights import split_flights
    from shepf_ros.io.tables.reading import read_table

    rows = []
    for f in split_flights(read_table(table)):
        fixes = int((np.isfinite(f.rows["latitude"]) & np.isfinite(f.rows["longitude"])).sum())
        rows.append({"flight_id": f.flight_id, "fixes": fixes})
    return pd.DataFrame(rows)


def check(flights: pd.DataFrame, summary: pd.DataFrame,
          estimated: set[str]) -> tuple[list[tuple], pd.DataFrame]:
    """The printed rows (label, value) and the flights with >= 3 fixes done without estimates."""
    merged = flights.merge(summary, on="flight_id", how="left", suffixes=("", "_summary"))
    enough = merged[merged["fixes"] >= MIN_FIXES]
    done = enough[enough["status"].notna()]
    with_estimates = done[done["flight_id"].isin(estimated) & (done["status"] == "ok")]
    missing = done[~done["flight_id"].isin(with_estimates["flight_id"])]
    rows = [("flights in the table", len(flights)),
            ("flights done (a summary row)", int(merged["status"].notna().sum())),
            (f"flights with >= {MIN_FIXES} fixes", len(enough)),
            ("  done, with estimates", len(with_estimates)),
            ("  done, skipped", int((done["status"] == "skipped").sum())),
            ("  done, failed", int((done["status"] == "failed").sum())),
            ("  not done yet", int(enough["status"].isna().sum())),
            (f"flights with < {MIN_FIXES} fixes", int((merged["fixes"] < MIN_FIXES).sum()))]
    if "span_s" in done and "wall_s" in done and done["span_s"].sum() > 0:
        hours = done["span_s"].sum() / 3600.0
        rows += [("flight hours done", round(hours, 1)),
                 ("estimator s per flight hour", round(done["wall_s"].sum() / hours, 1))]
    return rows, missing


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("table", type=Path)
    p.add_argument("out_dir", type=Path, help="the shepf-fleet --out directory")
    p.add_argument("--out", type=Path, default=None, help="also write the table to this file")
    args = p.parse_args(argv)
    if not (args.out_dir / "estimates").is_dir():
        p.error(f"{args.out_dir} holds no shepf-fleet output (no estimates/ directory)")
    from shepf_ros.io.tables.output import FlightDataset

    dataset = FlightDataset(args.out_dir)  # the summary so far: closed, and an open run's row files
    rows, missing = check(table_flights(args.table), dataset.summary(), dataset.done_flights())
    lines = ["| measure | value |", "|---|---|", *(f"| {k} | {v} |" for k, v in rows)]
    for _, r in missing.iterrows():
        lines.append(f"| no estimates: {r['flight_id']} ({r['fixes']} fixes) "
                     f"| {r['status']}: {r['reason']} |")
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        args.out.write_text(f"# `python benchmarks/fleet_day.py {args.table.name} DIR`\n\n{text}\n")
    return 1 if len(missing) else 0


if __name__ == "__main__":
    sys.exit(main())
