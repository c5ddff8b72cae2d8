"""``shepf-replay TABLE``: a trajectory table (``.parquet``, ``.csv``, ``.jsonl``) replayed flight
by flight into ``--out DIR`` (``estimates/flight_id=.../part-0.parquet``, ``summary.parquet``,
``summary.csv``), with a progress bar over the flights and a short printed summary.

The replay's parser (:mod:`shepf_ros.io.replay.cli`) owns the arguments; the table ones are
added by :func:`add_arguments`. Exit status as the replay's: 0 done, 2 an error (one line),
3 no flight gave an estimate, 130 interrupted (the flights done so far are written).
"""
from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

import pandas as pd

from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.io.tables.columns import TableError, parse_column_map
from shepf_ros.io.tables.flights import DEFAULT_GAP_S, Flight, split_flights
from shepf_ros.io.tables.output import ROWS_DIR, FlightDataset
from shepf_ros.io.tables.reading import read_table
from shepf_ros.io.tables.run import run_flights

OUTPUT_NAMES = ("estimates", "summary.parquet", "summary.csv", ROWS_DIR)
EXIT_NOTHING_ESTIMATED = 3


def add_arguments(p: argparse.ArgumentParser, resume: bool = True) -> None:
    """The options of table inputs (refused with a bag or a ``.tlog``); ``resume``: with
    ``--resume`` (``shepf-fleet`` always resumes)."""
    p.add_argument("--columns", default=None, metavar="NEW=OLD,...",
                   help="table inputs: rename the table's columns to the traffic / OpenSky names "
                        "(e.g. timestamp=time,icao24=hex,altitude=baro_ft)")
    p.add_argument("--flight-gap", type=float, default=None, metavar="SECONDS",
                   help=f"table inputs: a new flight after this long without a row of the aircraft "
                        f"(default {DEFAULT_GAP_S:g} s)")
    p.add_argument("--icao24", default=None, metavar="HEX,...",
                   help="table inputs: only these aircraft")
    p.add_argument("--limit", type=int, default=None, metavar="N",
                   help="table inputs: only the first N flights (by start time)")
    if resume:
        p.add_argument("--resume", action="store_true",
                       help="table inputs: continue a previous table replay in --out, skipping the "
                            "flights already written")


TABLE_ONLY = ("columns", "flight_gap", "icao24", "limit")


def table_only_options(args) -> list[str]:
    """The table options given (for the error of a bag input with them)."""
    named = [f"--{n.replace('_', '-')}" for n in TABLE_ONLY if getattr(args, n) is not None]
    return named + (["--resume"] if args.resume else [])


def select_flights(flights: list[Flight], icao24: str | None, limit: int | None) -> list[Flight]:
    """The flights of the aircraft listed in ``icao24`` (comma-separated hex, None: all), the
    first ``limit`` of them (None: all)."""
    if icao24 is not None:
        wanted = {s.strip().lower() for s in icao24.split(",") if s.strip()}
        flights = [f for f in flights if f.icao24 in wanted]
        if not flights:
            raise TableError(f"--icao24 {icao24}: no flight of these aircraft in the table")
    if limit is not None:
        if limit < 1:
            raise TableError(f"--limit must be at least 1, got {limit}")
        flights = flights[:limit]
    return flights


def prepare_out(out: Path, force: bool, resume: bool) -> None:
    """Check ``out`` (a previous table replay needs ``--force`` or ``--resume``)."""
    if out.exists() and not out.is_dir():
        raise TableError(f"--out {out} is a file, not a directory")
    present = [n for n in OUTPUT_NAMES if (out / n).exists()]
    if force and resume:
        raise TableError("--force and --resume exclude each other")
    if present and not (force or resume):
        raise TableError(f"--out {out} already holds a replay ({', '.join(present)}); use --resume "
                         f"to continue it, --force to replace it, or another --out")
    if force:
        for name in present:
            target = out / name
            shutil.rmtree(target) if target.is_dir() else target.unlink()


def run(args, params: EstimatorParams, model, path: Path, out: Path) -> int:
    """Replay the table at ``path`` into ``out``; returns the exit status. Raises
    :class:`TableError` (one line) for a bad table or bad options."""
    if args.topic_map:
        raise TableError("--topic-map does not apply to a table input (see --columns)")
    gap = DEFAULT_GAP_S if args.flight_gap is None else args.flight_gap
    if not gap > 0:
        raise TableError(f"--flight-gap must be positive [s], got {gap:g}")
    table = read_table(path, parse_column_map(args.columns))
    flights = select_flights(split_flights(table, gap), args.icao24, args.limit)
    prepare_out(out, args.force, args.resume)
    dataset = FlightDataset(out)
    done = dataset.done_flights() if args.resume else set()
    todo = [f for f in flights if f.flight_id not in done]
    bar = progress_bar(len(todo), not args.no_progress)
    wall0 = time.perf_counter()
    interrupted = False
    try:
        run_flights(todo, params, model, dataset, smooth=args.smooth, bar=bar)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        summary = dataset.close()
    print(format_summary(path, out, summary, len(table), len(flights), len(flights) - len(todo),
                         time.perf_counter() - wall0))
    if interrupted:
        print("shepf-replay: interrupted: the flights done so far are written", file=sys.stderr)
        return 130
    if not (summary.get("status", pd.Series(dtype=object)) == "ok").any():
        print("shepf-replay: error: no flight gave an estimate (see summary.csv)", file=sys.stderr)
        return EXIT_NOTHING_ESTIMATED
    return 0


def format_summary(path: Path, out: Path, summary: pd.DataFrame, rows: int, flights: int,
                   skipped_done: int, wall_s: float, prog: str = "shepf-replay") -> str:
    """The printed summary of a table replay (a few lines)."""
    status = summary["status"].value_counts().to_dict() if "status" in summary else {}
    lines = [f"{prog}: {path} ({rows} rows, {flights} flights selected)"]
    if skipped_done:
        lines.append(f"  {skipped_done} flights already written: not run again")
    ran = summary[summary["wall_s"].notna()] if "wall_s" in summary else summary.iloc[:0]
    per_flight = ran["wall_s"].mean() if len(ran) else float("nan")
    lines.append("  flights: " + ", ".join(f"{k} {v}" for k, v in sorted(status.items()))
                 + f"; {wall_s:.1f} s ({per_flight:.1f} s per flight)")
    counted = {c[5:]: int(summary[c].sum()) for c in summary.columns if c.startswith("rows_")}
    lines.append("  rows dropped or repaired: " + (", ".join(f"{k} {v}" for k, v in counted.items()
                                                            if v) or "none"))
    rejected = {c[9:]: int(summary[c].sum()) for c in summary.columns if c.startswith("rejected_")}
    lines.append("  samples rejected: " + (", ".join(f"{k} {v}" for k, v in rejected.items() if v)
                                           or "none"))
    for _, r in summary[summary.get("status", pd.Series(dtype=object)) == "failed"].head(5).iterrows():
        lines.append(f"  failed {r['flight_id']}: {r['reason']}")
    if "estimates" in summary:
        withheld = int(summary["estimates_withheld"].sum()) if "estimates_withheld" in summary else 0
        lines.append(f"  estimates: {int(summary['estimates'].sum())}"
                     + (f" ({withheld} more of refuted starts left out)" if withheld else ""))
    lines.append(f"  outputs: {out / 'estimates'} (Parquet, by flight_id), {out / 'summary.parquet'}, "
                 f"{out / 'summary.csv'}")
    return "\n".join(lines)


def progress_bar(total: int, enabled: bool, desc: str = "shepf-replay"):
    """A tqdm bar over ``total`` flights on stderr (off when not ``enabled`` or not a terminal)."""
    from tqdm import tqdm

    return tqdm(total=total, unit="flight", desc=desc, file=sys.stderr,
                disable=None if enabled else True)
