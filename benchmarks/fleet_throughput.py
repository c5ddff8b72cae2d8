"""Flights per hour of wall time: the tables path serial against Dask workers (issue 17).

    python benchmarks/fleet_throughput.py [--table TABLE] [--flights 8] [--workers 2] [--out FILE]

(``--table``: default ``../shared/realdata/adsb_opensky/switzerland_2018-08-01.parquet``)

``--flights`` flights spread over the table (the product's flight split, defaults), estimated
twice with the defaults a user gets: serially in this process (``run_flights``, what
``shepf-replay TABLE`` does) and as tasks on a local ``dask.distributed`` cluster of
``--workers`` single-threaded processes (``run_fleet``, what ``shepf-fleet`` does). Prints one
table: wall time, flights per hour, estimator seconds per flight hour, the speed-up, whether
the two outputs are identical (every estimate column, bit for bit), each worker's peak
resident memory after the first half and after all the flights (flat: a worker does not grow
with the flights it has done), and the time 10,000 such flights would take on 64 cores at the
measured cost per flight (the mean flight of this sample, one core per flight).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
DEFAULT_TABLE = HERE.parent.parent / "shared" / "realdata" / "adsb_opensky" / "switzerland_2018-08-01.parquet"


def _peak_rss_mb() -> float:
    """This process's peak resident set size [MB] (Linux ru_maxrss is in kB)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _flights(table: Path, count: int):
    from shepf_ros.io.tables.flights import split_flights
    from shepf_ros.io.tables.reading import read_table

    flights = [f for f in split_flights(read_table(table)) if len(f.rows) >= 30]
    return flights[::max(1, len(flights) // count)][:count]


class _Halfway:
    """A progress bar for ``run_fleet`` that reads each worker's peak memory once half the
    flights are done (the fleet runs as one batch: two batches would idle a worker at the end
    of the first)."""

    def __init__(self, client, flights: int):
        self.client, self.half, self.done = client, flights // 2, 0
        self.rss: dict = {}

    def update(self, n: int) -> None:
        self.done += n
        if not self.rss and self.done >= self.half:
            self.rss = self.client.run(_peak_rss_mb)


def _estimates(out: Path) -> pd.DataFrame:
    frame = pd.read_parquet(out / "estimates")
    return frame.sort_values(["flight_id", "t_s"]).reset_index(drop=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--table", type=Path, default=DEFAULT_TABLE)
    p.add_argument("--flights", type=int, default=8)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, help="also write the table here")
    args = p.parse_args(argv)
    if not args.table.exists():
        p.error(f"--table {args.table}: no such file")
    from dask.distributed import Client, LocalCluster

    from shepf_ros.estimation.model_and_datum import load_configured_model
    from shepf_ros.estimation.params import EstimatorParams
    from shepf_ros.io.tables.fleet import run_fleet
    from shepf_ros.io.tables.output import FlightDataset
    from shepf_ros.io.tables.run import run_flights, table_defaults

    params = table_defaults(EstimatorParams.from_yaml(EstimatorParams.default_yaml_path()))  # as shepf-fleet
    model = load_configured_model(params)
    flights = _flights(args.table, args.flights)
    flight_h = sum(f.end_s - f.start_s for f in flights) / 3600.0
    with tempfile.TemporaryDirectory() as tmp:
        serial_out, fleet_out = Path(tmp) / "serial", Path(tmp) / "fleet"
        t0 = time.perf_counter()
        dataset = FlightDataset(serial_out)
        run_flights(flights, params, model, dataset)
        dataset.close()
        serial_s = time.perf_counter() - t0
        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
        try:
            dataset = FlightDataset(fleet_out)
            halfway = _Halfway(client, len(flights))
            t0 = time.perf_counter()
            run_fleet(flights, params, dataset, client, bar=halfway)
            fleet_s = time.perf_counter() - t0
            rss_half, rss_all = halfway.rss, client.run(_peak_rss_mb)
            dataset.close()
        finally:
            client.close()
            cluster.close()
        a, b = _estimates(serial_out), _estimates(fleet_out)
        identical = a.shape == b.shape and all(a[c].equals(b[c]) for c in a.columns)
    rows = [
        ("flights (flight hours)", f"{len(flights)} ({flight_h:.1f} h)"),
        ("serial: wall [s], flights / h", f"{serial_s:.0f}, {len(flights) / serial_s * 3600:.1f}"),
        (f"Dask, {args.workers} workers: wall [s], flights / h",
         f"{fleet_s:.0f}, {len(flights) / fleet_s * 3600:.1f}"),
        ("speed-up (serial / Dask wall)", f"{serial_s / fleet_s:.2f}"),
        ("estimator seconds per flight hour (serial)", f"{serial_s / flight_h:.0f}"),
        ("outputs identical (every column, bit for bit)", "yes" if identical else "NO"),
        ("worker peak RSS [MB] after half / all flights",
         ", ".join(f"{rss_half.get(w, float('nan')):.0f} / {rss_all[w]:.0f}" for w in sorted(rss_all))),
        ("10,000 such flights on 64 cores (projected)",
         f"{10_000 * serial_s / len(flights) / 64 / 3600:.1f} h"),
    ]
    text = "| measure | value |\n|---|---|\n" + "\n".join(f"| {k} | {v} |" for k, v in rows)
    print(text)
    if args.out:
        command = f"python benchmarks/fleet_throughput.py {' '.join(sys.argv[1:])}"
        args.out.write_text(f"# Fleet throughput (`{command}`)\n\nOne run, this 2-core machine, defaults.\n\n"
                            f"{text}\n")
    return 0 if identical else 1


if __name__ == "__main__":
    np.seterr(all="ignore")
    raise SystemExit(main())
