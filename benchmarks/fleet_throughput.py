"""Flights per hour of wall time: the tables path serial against Dask workers (issue 17).

    python benchmarks/fleet_throughput.py [--table TABLE] [--flights 8] [--workers 2] [--rounds 2]
                                          [--out FILE]

(``--table``: default ``../shared/realdata/adsb_opensky/switzerland_2018-08-01.parquet``)

``--flights`` flights spread over the table (the product's flight split, defaults), estimated
with the defaults a user gets, three ways, interleaved ``--rounds`` times (this machine's speed
drifts by 10-30 % over minutes, so one serial run then one dask run measures the drift too):
serially in this process (``run_flights``, what ``shepf-replay TABLE`` does); as tasks on a
local ``dask.distributed`` cluster of ``--workers`` single-threaded processes (``local_cluster``,
``WorkerSetup`` and ``run_fleet``, what ``shepf-fleet`` does); and on as many plain processes
(``concurrent.futures``), which says what this machine gives that many processes of this work:
the bound for dask's speed-up. Each clock starts with its processes warm (models loaded,
filters stepped once: ``warm_up``); the cluster's start and warm-up is timed apart and in a
second speed-up. Prints one table: wall times, flights
per hour, the speed-ups (summed over the rounds), estimator seconds per flight hour, whether
the serial and dask outputs are identical (every estimate column, bit for bit), each worker's
peak resident memory after the first half and after all the flights (flat: a worker does not
grow with the flights it has done), and the time 10,000 such flights would take on 64 cores at
the measured cost per flight (the mean flight of this sample, one core per flight).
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


def _plain_flight(flight, params) -> None:
    """One flight in a plain worker process (the estimates are not kept: this run only measures
    the machine)."""
    from shepf_ros.io.tables.fleet import flight_task

    flight_task(flight, params, False)


def _plain_processes(flights, params, workers: int) -> float:
    """Wall time [s] of the flights, longest first, on ``workers`` plain processes
    (``concurrent.futures``, no dask), started and warmed (``warm_worker``) before the clock:
    what this machine gives ``workers`` processes of this work, the bound for dask's speed-up."""
    from concurrent.futures import ProcessPoolExecutor

    from shepf_ros.io.tables.fleet import warm_worker

    longest_first = sorted(flights, key=lambda f: -len(f.rows))
    with ProcessPoolExecutor(workers) as pool:
        list(pool.map(warm_worker, [params.model_file] * workers))
        t0 = time.perf_counter()
        list(pool.map(_plain_flight, longest_first, [params] * len(flights)))
        return time.perf_counter() - t0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--table", type=Path, default=DEFAULT_TABLE)
    p.add_argument("--flights", type=int, default=8)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--rounds", type=int, default=2,
                   help="serial, dask and plain runs, interleaved, this many times (the machine drifts)")
    p.add_argument("--out", type=Path, help="also write the table here")
    args = p.parse_args(argv)
    if not args.table.exists():
        p.error(f"--table {args.table}: no such file")
    from dask.distributed import Client

    from shepf_ros.core.estimators import warm_up
    from shepf_ros.estimation.model_and_datum import load_configured_model
    from shepf_ros.estimation.params import EstimatorParams
    from shepf_ros.io.tables.fleet import WorkerSetup, local_cluster, run_fleet
    from shepf_ros.io.tables.output import FlightDataset
    from shepf_ros.io.tables.run import run_flights, table_defaults

    params = table_defaults(EstimatorParams.from_yaml(EstimatorParams.default_yaml_path()))  # as shepf-fleet
    model = load_configured_model(params)
    flights = _flights(args.table, args.flights)
    flight_h = sum(f.end_s - f.start_s for f in flights) / 3600.0
    serial_s, fleet_s, start_s, plain_s = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            serial_out, fleet_out = Path(tmp) / f"serial{r}", Path(tmp) / f"fleet{r}"
            warm_up()  # as the workers below, before the clock (only the first call does anything)
            t0 = time.perf_counter()
            dataset = FlightDataset(serial_out)
            run_flights(flights, params, model, dataset)
            dataset.close()
            serial_s.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            cluster = local_cluster(args.workers)  # what shepf-fleet starts
            client = Client(cluster)
            client.register_plugin(WorkerSetup(params.model_file, ignore_sigint=True))  # as shepf-fleet
            start_s.append(time.perf_counter() - t0)
            try:
                dataset = FlightDataset(fleet_out)
                halfway = _Halfway(client, len(flights))
                t0 = time.perf_counter()
                run_fleet(flights, params, dataset, client, bar=halfway)
                fleet_s.append(time.perf_counter() - t0)
                if r == 0:
                    rss_half, rss_all = halfway.rss, client.run(_peak_rss_mb)
                dataset.close()
            finally:
                client.close()
                cluster.close()
            plain_s.append(_plain_processes(flights, params, args.workers))
        a, b = _estimates(Path(tmp) / "serial0"), _estimates(Path(tmp) / "fleet0")
        identical = a.shape == b.shape and all(a[c].equals(b[c]) for c in a.columns)
    serial, fleet, start, plain = sum(serial_s), sum(fleet_s), sum(start_s), sum(plain_s)
    per_round = "; ".join(f"{s:.0f} / {f:.0f} / {q:.0f}"
                          for s, f, q in zip(serial_s, fleet_s, plain_s, strict=True))
    n = len(flights) * args.rounds
    rows = [
        ("flights (flight hours), rounds", f"{len(flights)} ({flight_h:.1f} h), {args.rounds}"),
        ("wall [s] per round: serial / dask / plain processes", per_round),
        ("serial: flights / h", f"{n / serial * 3600:.1f}"),
        (f"dask, {args.workers} workers: flights / h", f"{n / fleet * 3600:.1f}"),
        ("**speed-up, dask (serial / dask wall)**", f"**{serial / fleet:.2f}**"),
        ("speed-up, dask with its cluster start and warm-up",
         f"{serial / (fleet + start):.2f} (start {start / args.rounds:.1f} s)"),
        (f"speed-up, {args.workers} plain processes (this machine's bound)", f"{serial / plain:.2f}"),
        ("estimator seconds per flight hour (serial)", f"{serial / args.rounds / flight_h:.0f}"),
        ("outputs identical (every column, bit for bit)", "yes" if identical else "NO"),
        ("worker peak RSS [MB] after half / all flights",
         ", ".join(f"{rss_half.get(w, float('nan')):.0f} / {rss_all[w]:.0f}" for w in sorted(rss_all))),
        ("10,000 such flights on 64 cores (projected)",
         f"{10_000 * serial / n / 64 / 3600:.1f} h"),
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
