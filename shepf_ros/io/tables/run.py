"""Flights through the replay's filter pass: one flight -> its estimates table and summary row;
a list of flights -> a :class:`~shepf_ros.io.tables.output.FlightDataset`.

Each flight has its own pipeline and datum (the first valid fix, unless the parameters or
the model give one): :class:`shepf_ros.io.replay.run.FilterPass` over the flight's samples
(:func:`~shepf_ros.io.tables.samples.flight_samples`), as a bag replay does.

Summary row of a flight (one per flight, :func:`summary_row`): ``flight_id, icao24, callsign,
start, end`` (UTC), ``span_s``, ``rows`` (the table's rows of the flight, dropped ones
included), ``rows_<reason>`` (rows dropped or repaired, :mod:`~shepf_ros.io.tables.flights`,
and row parts that gave no sample, :mod:`~shepf_ros.io.tables.samples`), ``fixes`` (fix samples
made), ``fixes_used`` (fused), ``estimates``, ``coverage`` (share of the rows with an estimate
within 1 s), ``restarts`` and ``restart_reasons``, ``share_<MODE>`` (share of the estimated
time with that MAP mode), ``rejected_<reason>`` (samples the pipeline refused), ``status``
(ok / skipped: no estimate / failed) and ``reason``, ``wall_s``.
"""
from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.samples import FixSample
from shepf_ros.io.replay.run import FilterPass
from shepf_ros.io.tables.flights import Flight
from shepf_ros.io.tables.output import FlightDataset, estimates_frame
from shepf_ros.io.tables.samples import flight_samples

COVERED_WITHIN_S = 1.0  # a row is covered by an estimate this close in time [s]
TABLE_RATE_HZ = 1.0  # [Hz] time-update grid of table flights replayed without a parameter file


def table_defaults(params: EstimatorParams) -> EstimatorParams:
    """``params`` as a table replay without a parameter file uses them: on a ``TABLE_RATE_HZ``
    grid. A table's rows come at 1 Hz or slower (OpenSky state vectors; 10 s on the Swiss day);
    the parameter file's 10 Hz is the live node's tick, and between such rows it only adds
    prediction steps: 4x to 12x the cost, for the same held-out accuracy on 1 Hz flights and
    2-15 % worse on two flights of 10 s rows (decisions.md M5)."""
    return replace(params, rate_hz=TABLE_RATE_HZ)


@dataclass
class FlightResult:
    """One flight's estimates table (empty unless ``summary["status"] == "ok"``) and summary row."""

    frame: pd.DataFrame
    summary: dict


def estimate_flight(flight: Flight, params: EstimatorParams, model, smooth: bool = False) -> FlightResult:
    """Run one flight; ``smooth``: the table holds the smoothed estimates (``--smooth``). An
    exception in the filter fails this flight only (status ``failed``, the reason its message)."""
    wall0 = time.perf_counter()
    samples, row_counts = flight_samples(flight.rows)
    filter_pass = FilterPass(params, model, smooth)
    estimates: list = []
    status, reason = "ok", ""
    try:
        estimates = list(filter_pass.estimates(samples))
        steps = estimates
        if smooth:
            track = filter_pass.smoothed()
            steps = [] if track is None else track.steps()
    except Exception as exc:  # a flight's failure is reported, the other flights go on
        status, reason = "failed", f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        estimates = steps = []
    pipeline = filter_pass.pipeline
    if status == "ok" and pipeline.fatal:
        status, reason = "failed", pipeline.fatal
    elif status == "ok" and flight.rows.empty:
        status, reason = "skipped", "no airborne row with a time (on the ground, or no timestamp)"
    elif status == "ok" and not estimates:
        status, reason = "skipped", _nothing_estimated(filter_pass.rejected(), pipeline.accepted)
    frame = estimates_frame(steps if status == "ok" else [], flight_id=flight.flight_id,
                            icao24=flight.icao24, callsign=flight.callsign, datum=pipeline.datum,
                            projection=model.projection, mode_names=pipeline.mode_names)
    summary = summary_row(flight, samples, row_counts, filter_pass, estimates)
    summary.update(status=status, reason=reason, wall_s=time.perf_counter() - wall0)
    return FlightResult(frame, summary)


def _nothing_estimated(rejected: Counter, used: Counter) -> str:
    if not used.get("fix"):
        why = ", ".join(f"{k} {v}" for k, v in rejected.items())
        return "no usable fix" + (f" ({why})" if why else "")
    if rejected:
        why, count = max(rejected.items(), key=lambda kv: kv[1])
        return f"no estimate: mostly {why} ({count} samples)"
    return "no estimate: the flight ended before the filter could start"


def summary_row(flight: Flight, samples: list, row_counts: Counter, filter_pass: FilterPass,
                estimates: list) -> dict:
    """The flight's summary row (module docstring) without ``status``, ``reason``, ``wall_s``."""
    pipeline = filter_pass.pipeline
    t_rows = flight.rows["t_s"].to_numpy()  # (R,) [s]
    t_est = np.array([e.t for e in estimates])  # (T,) [s], increasing
    restarts = pipeline.restarts
    row = {
        "flight_id": flight.flight_id, "icao24": flight.icao24, "callsign": flight.callsign,
        "start": pd.Timestamp(flight.start_s, unit="s", tz="UTC"),
        "end": pd.Timestamp(flight.end_s, unit="s", tz="UTC"),
        "span_s": flight.end_s - flight.start_s,
        "rows": int(flight.counts.get("rows", len(flight.rows))),
        "fixes": sum(isinstance(s, FixSample) for s in samples),
        "fixes_used": int(pipeline.accepted.get("fix", 0)),
        "estimates": len(estimates),
        "coverage": _coverage(t_rows, t_est),
        "restarts": int(sum(restarts.values())),
        "restart_reasons": ", ".join(f"{k} {v}" for k, v in sorted(restarts.items())),
        "estimates_withheld": len(filter_pass.withheld_t),  # of refuted starts (FilterPass)
        "datum": "" if pipeline.datum is None else
        f"{pipeline.datum.lat_deg:.7f} {pipeline.datum.lon_deg:.7f} {pipeline.datum.h_m:.2f}",
    }
    shares = _mode_shares(estimates, len(pipeline.mode_names))
    row.update({f"share_{m}": float(s) for m, s in zip(pipeline.mode_names, shares, strict=True)})
    counts = Counter({k: v for k, v in flight.counts.items() if k != "rows"}) + row_counts
    row.update({f"rows_{k}": int(v) for k, v in sorted(counts.items())})
    row.update({f"rejected_{k}": int(v) for k, v in sorted(filter_pass.rejected().items())})
    return row


def _coverage(t_rows: np.ndarray, t_est: np.ndarray) -> float:
    """Share of the row stamps (R,) with an estimate (T,) within :data:`COVERED_WITHIN_S`."""
    if not t_rows.size or not t_est.size:
        return 0.0
    j = np.searchsorted(t_est, t_rows)  # (R,) the first estimate at or after each row
    after, before = t_est[np.minimum(j, t_est.size - 1)], t_est[np.maximum(j - 1, 0)]
    nearest = np.minimum(np.abs(after - t_rows), np.abs(before - t_rows))
    return float(np.mean(nearest <= COVERED_WITHIN_S))


def _mode_shares(estimates: list, modes: int) -> np.ndarray:
    """(M,) share of the time between the first and the last estimate spent in each MAP mode
    (each interval counted to the mode of the estimate that begins it); NaN with < 2 estimates."""
    if len(estimates) < 2:
        return np.full(modes, np.nan)
    t = np.array([e.t for e in estimates])
    mode = np.array([e.map_mode for e in estimates[:-1]])
    dt = np.diff(t)  # (T-1,)
    return np.bincount(mode, weights=dt, minlength=modes) / dt.sum()


def run_flights(flights: Iterable[Flight], params: EstimatorParams, model, dataset: FlightDataset,
                smooth: bool = False, bar=None) -> None:
    """Each flight in turn into ``dataset`` (estimates unless it failed, and its summary row);
    ``bar`` (tqdm-like, optional) advances by one per flight."""
    for flight in flights:
        result = estimate_flight(flight, params, model, smooth)
        if result.summary["status"] != "failed":  # a failed flight is tried again on a rerun
            dataset.write(flight.flight_id, result.frame)
        dataset.add_summary(result.summary)
        if bar is not None:
            bar.update(1)
