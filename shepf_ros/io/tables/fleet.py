"""``shepf-fleet INPUT... --out DIR``: the flights of one or more trajectory tables as tasks on
``dask.distributed``, into the same output as ``shepf-replay TABLE`` (:mod:`.output`).

The tables are read and split into flights here (:mod:`.flights`: an aircraft's rows over
several files make one table first); each flight is one task, :func:`flight_task`, the same
:func:`~shepf_ros.io.tables.run.estimate_flight` as the serial replay with the same parameters,
so the estimates are bit for bit the serial run's. The workers return each flight's table and
summary row; this process writes them (one writer, no two tasks on one file), as they come,
with a progress bar over the flights. A flight that fails (its filter raised, or its worker
died) is a ``failed`` summary row; the other flights go on. A rerun into the same ``--out``
skips the flights already written (``--force``: all again); failed ones are tried again.

Cluster: a local one with one single-threaded worker process per core (``--workers N``), or an
existing scheduler (``--scheduler ADDRESS``, e.g. ``tcp://10.0.0.5:8786``), whose workers need
this package installed (a worker without it, or an unreachable scheduler, is one error line,
exit 2; they run faster with ``MALLOC_TRIM_THRESHOLD_: null`` under
``distributed.nanny.pre-spawn-environ`` in their dask config: :func:`local_cluster`). Exit
status as ``shepf-replay``'s.
"""
from __future__ import annotations

import argparse
import functools
import logging
import os
import signal
import sys
import threading
import time
from pathlib import Path

import pandas as pd
from dask.distributed import WorkerPlugin

from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.io.interrupt import sigterm_as_interrupt
from shepf_ros.io.replay.cli import add_estimator_arguments, load_params
from shepf_ros.io.replay.sources import ReplayError
from shepf_ros.io.tables import cli as table_cli
from shepf_ros.io.tables.columns import TableError, parse_column_map
from shepf_ros.io.tables.flights import DEFAULT_GAP_S, Flight, split_flights
from shepf_ros.io.tables.output import FlightDataset
from shepf_ros.io.tables.reading import read_table
from shepf_ros.io.tables.run import FlightResult, estimate_flight

SCHEDULER_TIMEOUT_S = 20.0  # [s] to connect to --scheduler before giving up


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise ReplayError(message)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="shepf-fleet",
                description="Estimate every flight of trajectory tables (traffic / OpenSky columns) as "
                            "tasks on dask.distributed; the output of shepf-replay TABLE.")
    p.add_argument("inputs", nargs="+", type=Path, help=".parquet, .csv or .jsonl tables (one table)")
    p.add_argument("--out", type=Path, required=True,
                   help="output directory; a rerun skips the flights already written there")
    add_estimator_arguments(p)
    table_cli.add_arguments(p, resume=False)
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing dask scheduler (default: a local cluster)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local cluster: worker processes (default: one per core)")
    p.add_argument("--smooth", action="store_true", help="the smoothed estimates (the replay's smoother)")
    p.add_argument("--force", action="store_true", help="estimate every flight again")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


@functools.lru_cache(maxsize=4)
def _model(model_file: str):
    """The model of a parameter file's ``model_file`` (empty: ``aircraft``), loaded once per
    worker process."""
    from shepf_ros.estimation.model_and_datum import load_configured_model

    return load_configured_model(EstimatorParams(model_file=model_file))


def warm_worker(model_file: str) -> None:
    """Load the model and step the filters once (:func:`~shepf_ros.core.estimators.warm_up`) in
    this worker process: the cost its first flight would otherwise carry, paid by every worker
    at once when the cluster is up (and a worker that cannot import this package fails there,
    once, not in every flight)."""
    from shepf_ros.core.estimators import warm_up

    _model(model_file)
    warm_up()


class WorkerSetup(WorkerPlugin):
    """A dask worker plugin (``client.register_plugin``): each worker, and each worker that
    replaces one later, runs :func:`warm_worker` once; on a local cluster it also ignores
    SIGINT, so that Ctrl-C, which the terminal sends to the worker processes too, stops the run
    through this process (its summary written, exit 130) and not as a traceback from each
    worker (the cluster's close ends them)."""

    name = "shepf-fleet-setup"

    def __init__(self, model_file: str, ignore_sigint: bool):
        super().__init__()
        self.model_file = model_file
        self.ignore_sigint = ignore_sigint

    def setup(self, worker) -> None:
        if self.ignore_sigint and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        warm_worker(self.model_file)


def flight_task(flight: Flight, params: EstimatorParams, smooth: bool) -> FlightResult:
    """One flight on a worker: :func:`estimate_flight` with the parameters' model."""
    return estimate_flight(flight, params, _model(params.model_file), smooth)


def _failed_row(flight: Flight, exc: BaseException) -> dict:
    return {"flight_id": flight.flight_id, "icao24": flight.icao24, "callsign": flight.callsign,
            "start": pd.Timestamp(flight.start_s, unit="s", tz="UTC"),
            "end": pd.Timestamp(flight.end_s, unit="s", tz="UTC"), "span_s": flight.end_s - flight.start_s,
            "rows": int(flight.counts.get("rows", len(flight.rows))), "status": "failed",
            "reason": f"{type(exc).__name__}: {' '.join(str(exc).split())}"}


def local_cluster(workers: int):
    """A ``LocalCluster`` of ``workers`` single-threaded worker processes, no dashboard, and two
    of dask's worker defaults off:

    * ``MALLOC_TRIM_THRESHOLD_=65536``: it turns off glibc's dynamic mmap threshold, so the
      filter's large temporaries are mapped and unmapped at every step; a flight took 9-17 %
      longer (measured, interleaved, in plain processes and on 2 dask workers);
    * the statistical profiler, which samples the task's thread every 10 ms for the dashboard
      (there is none): 8 % on the mean of three interleaved pairs, within this machine's noise.

    dask's one-BLAS-thread setting stays (benchmarks/results/fleet_throughput.md). The
    scheduler's HTTP server (health checks; no dashboard) takes a free port, so that a second
    fleet run beside the first does not warn about port 8787. The workers log only critical
    messages: a worker's heartbeat that races the scheduler's close logged an ERROR with a
    traceback at the end of a whole-day run; a flight's own failure reaches its summary row."""
    import dask
    from dask.distributed import LocalCluster

    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                          "distributed.worker.profile.enabled": False}):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                            dashboard_address=None, scheduler_kwargs={"dashboard_address": ":0"},
                            silence_logs=logging.CRITICAL)


def _client(args):
    from dask.distributed import Client

    if args.scheduler is not None:
        try:
            return Client(args.scheduler, timeout=SCHEDULER_TIMEOUT_S), None
        except (OSError, TimeoutError) as exc:  # nothing listening there, or not a dask scheduler
            raise TableError(f"cannot reach the dask scheduler at {args.scheduler}: {exc}") from exc
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise TableError(f"--workers must be at least 1, got {workers}")
    cluster = local_cluster(workers)
    return Client(cluster), cluster


def setup_workers(client, model_file: str, local: bool) -> None:
    """Register :class:`WorkerSetup` on every worker of ``client``; a worker that cannot run it
    (this package not installed there, a model file it cannot read) is one ``TableError``."""
    try:
        client.register_plugin(WorkerSetup(model_file, ignore_sigint=local))
    except Exception as exc:  # raised on a worker and sent back: whatever it was, the run cannot start
        raise TableError(f"a dask worker could not set up shepf_ros ({type(exc).__name__}: {exc}); "
                         "every worker needs this package installed and the model file readable") from exc


def run_fleet(flights: list[Flight], params: EstimatorParams, dataset: FlightDataset, client,
              smooth: bool = False, bar=None) -> None:
    """Every flight as a task on ``client``; each result written to ``dataset`` as it comes. The
    longest flights (most rows) run first, so that no worker is left with a long one at the end
    while the others idle."""
    from dask.distributed import as_completed

    longest_first = sorted(flights, key=lambda f: -len(f.rows))
    futures = {client.submit(flight_task, f, params, smooth, key=f"flight-{f.flight_id}", pure=False): f
               for f in longest_first}
    for future in as_completed(futures):
        flight = futures[future]
        try:
            result = future.result()
        except Exception as exc:  # the worker died, or the task could not run: this flight only
            dataset.add_summary(_failed_row(flight, exc))
        else:
            if result.summary["status"] != "failed":
                dataset.write(flight.flight_id, result.frame)
            dataset.add_summary(result.summary)
        future.release()
        if bar is not None:
            bar.update(1)


@sigterm_as_interrupt
def main(argv=None) -> int:
    """Entry point of ``shepf-fleet``; returns the exit status."""
    try:
        args = _parser().parse_args(argv)
        params = load_params(args, table=True)
        _model(params.model_file)  # a bad model file: one line here, not one per task
        gap = DEFAULT_GAP_S if args.flight_gap is None else args.flight_gap
        if not gap > 0:
            raise TableError(f"--flight-gap must be positive [s], got {gap:g}")
        renames = parse_column_map(args.columns)
        table = pd.concat([read_table(p, renames) for p in args.inputs], ignore_index=True)
        flights = table_cli.select_flights(split_flights(table, gap), args.icao24, args.limit)
        table_cli.prepare_out(args.out, args.force, resume=not args.force)
        dataset = FlightDataset(args.out)
        done = dataset.done_flights()
        todo = [f for f in flights if f.flight_id not in done]
        client, cluster = _client(args) if todo else (None, None)
    except (ReplayError, TableError, ValueError) as exc:
        print(f"shepf-fleet: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    bar = table_cli.progress_bar(len(todo), not args.no_progress, "shepf-fleet")
    wall0 = time.perf_counter()
    interrupted, setup_error = False, None
    try:
        if todo:
            setup_workers(client, params.model_file, local=cluster is not None)
            run_fleet(todo, params, dataset, client, args.smooth, bar)
    except KeyboardInterrupt:
        interrupted = True
    except TableError as exc:
        setup_error = exc
    finally:
        bar.close()
        summary = dataset.close()
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    if setup_error is not None:
        print(f"shepf-fleet: error: {' '.join(str(setup_error).split())}", file=sys.stderr)
        return 2
    print(table_cli.format_summary(Path(", ".join(map(str, args.inputs))), args.out, summary, len(table),
                                   len(flights), len(flights) - len(todo), time.perf_counter() - wall0,
                                   prog="shepf-fleet"))
    if interrupted:
        print("shepf-fleet: interrupted: the flights done so far are written", file=sys.stderr)
        return 130
    if not (summary.get("status", pd.Series(dtype=object)) == "ok").any():
        print("shepf-fleet: error: no flight gave an estimate (see summary.csv)", file=sys.stderr)
        return table_cli.EXIT_NOTHING_ESTIMATED
    return 0


if __name__ == "__main__":
    sys.exit(main())
