"""Real flights, measured on the fixes they were not given (issue 16's protocol), defaults only.

    python benchmarks/realdata_holdout.py [--realdata ../shared/realdata] [--swiss 50]
                                          [--protocol every5,gaps] [--traffic] [--only NAME]

For every ADS-B recording in ``--realdata`` (the three bags of ``adsb_opensky``, and ``--swiss``
flights of ``switzerland_2018-08-01.parquet`` read by the product's table reader; the bags' CSVs
also as tables, whose fixes are stamped at OpenSky's ``last_position``) and the PX4 log, with
the packaged parameter file and default model (what a user gets):

* ``every5``: every 5th measured fix held out (its position only: the baro and the velocity of
  its stamp stay); ``gaps``: 10 s of every 60 s removed (every input), the fixes inside asked
  for (:mod:`shepf_ros.evaluation`);
* predictors of a held-out fix: the product's filter and smoother (the estimate at the fix's
  stamp, linear between estimates; where the filter has no track, before its first estimate,
  after its last, in a hole longer than the input timeout where it restarted, or where the
  replay left out the estimates of a refuted start, the fix is left out for every predictor and
  counted as "no track"), the straight line in time between
  the neighbouring kept fixes, and with ``--traffic`` the traffic library's KalmanFilter6D /
  KalmanSmoother6D on the kept rows resampled to 1 s (ADS-B only; its own venv:
  ``benchmarks/baselines/setup_traffic.sh``);
* per recording and pooled: median / RMS / p99 horizontal distance [m], the ratio of the
  product's medians to the line's, the estimates more than 500 m from the fix nearest in time,
  restarts, and the speed (x real time, filter and smoother in one pass);
* the share of held-out fixes the line predicts within ``ON_LINE_M`` and within ``ON_LINE`` of
  the distance between the fixes it runs between (positions a source made by interpolating
  linearly between others, not measured: the line is exact there by construction); where that
  share is ``ON_LINE_SHARE`` or more, and for the pooled ADS-B, a second row on the others.

Prints one markdown table; ``--out FILE`` also writes it.
"""
from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from shepf_ros.core.methods import METHODS

HERE = Path(__file__).resolve().parent
ADSB_BAGS = ("rega_helicopter_zurich", "noisy_takeoff", "toulouse_vor_calibration")
PREDICTORS = ("filter", "smoother", "line", "traffic_kf", "traffic_ks")
ON_LINE_M = 0.05  # [m] a held-out fix this close to the line between its neighbours, and
ON_LINE = 1e-3  # this share of their distance (PX4's centimetre fixes 3 m apart), lies on it
ON_LINE_SHARE = 0.1  # recordings with this share of held-out fixes on the line get a row without them
PX4_GPS_DELAY_S = 0.11  # PX4's EKF2_GPS_DELAY default [s]: the fix is that much older than its stamp


def _params_and_model():
    from shepf_ros.estimation.model_and_datum import load_configured_model
    from shepf_ros.estimation.params import EstimatorParams

    params = EstimatorParams.from_yaml(EstimatorParams.default_yaml_path())
    return params, load_configured_model(params)


def bag_samples(path: Path, params) -> list:
    from shepf_ros.io.replay.sources import open_source

    src = open_source(path, params, {})
    try:
        return [ev.sample for ev in src.events() if ev.sample is not None and ev.role not in (None, "truth")]
    finally:
        src.close()


def bag_params(path: Path, params):
    """``params`` as ``shepf-replay BAG`` without ``--params`` uses them (the recording's grid)."""
    from shepf_ros.io.replay.sources import open_source, recording_defaults

    src = open_source(path, params, {})
    try:
        return recording_defaults(params, src)
    finally:
        src.close()


def table_flights(path: Path, count: int | None = None, min_rows: int = 30) -> list[tuple[str, list, object]]:
    """Flights of a trajectory table read by the product's table reader: (flight_id, samples,
    rows in the traffic convention); ``count`` of them spread over the table (None: all)."""
    from shepf_ros.io.tables.flights import split_flights
    from shepf_ros.io.tables.reading import read_table
    from shepf_ros.io.tables.samples import flight_samples

    flights = [f for f in split_flights(read_table(path)) if len(f.rows) >= min_rows]
    if count is not None:
        flights = flights[::max(1, len(flights) // max(count, 1))][:count]
    out = []
    for f in flights:
        rows = f.rows.copy()
        rows["timestamp"] = rows["t_s"].to_numpy(float)  # [s] epoch, as the traffic baseline reads it
        out.append((f.flight_id, flight_samples(f.rows)[0], rows))
    return out


def traffic_predictions(rows, held_t: np.ndarray, kept_mask_t, datum, projection) -> dict:
    """traffic's KF / KS predictions (Q, 2) n, e [m] at ``held_t``, from the rows whose stamps are
    kept (``kept_mask_t(t) -> bool array``); {} where the baseline's venv is absent."""
    import pandas as pd

    from shepf_ros.io.replay.outputs import horizontal_ne

    py = HERE / ".venv-traffic" / "bin" / "python"
    if not py.exists():
        return {}
    stamps = rows["timestamp"]
    t = stamps.astype("int64").to_numpy() / 1e9 if hasattr(stamps, "dt") else stamps.to_numpy(float)  # [s]
    keep = kept_mask_t(t)
    kept = rows[keep].copy()
    kept["timestamp"] = pd.to_datetime(t[keep], unit="s", utc=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        kept.to_parquet(tmp / "in.parquet")
        pd.DataFrame({"timestamp": pd.to_datetime(held_t, unit="s", utc=True)}).to_parquet(tmp / "q.parquet")
        proc = subprocess.run([str(py), str(HERE / "baselines" / "traffic_kf.py"), str(tmp / "in.parquet"),
                               str(tmp / "out.parquet"), "--query", str(tmp / "q.parquet")],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            print(f"realdata_holdout: traffic baseline failed: {proc.stderr.strip()[-200:]}", file=sys.stderr)
            return {}
        out = pd.read_parquet(tmp / "out.parquet")
    res = {}
    for k in ("kf", "ks"):
        lat, lon = out[f"{k}_latitude"].to_numpy(float), out[f"{k}_longitude"].to_numpy(float)
        n, e = horizontal_ne(lat, lon, datum, projection)
        res[f"traffic_{k}"] = np.column_stack([n, e])
    return res


def measure(name: str, samples: list, params, model, protocol: str, rows=None, traffic=False) -> dict:
    from shepf_ros.evaluation.holdout import periodic_gaps
    from shepf_ros.evaluation.protocol import run_holdout

    r = run_holdout(samples, params, model, protocol, smooth=True)
    preds = dict(r.predictions)
    if traffic and rows is not None:
        held = set(np.round(r.t, 3))
        t0 = min(s.stamp for s in samples)
        if protocol == "every5":
            def kept(t):
                return ~np.isin(np.round(t, 3), list(held))
        else:
            def kept(t):
                return ~periodic_gaps(t, t0)
        preds.update(traffic_predictions(rows, r.t, kept, r.datum, model.projection))
    span = max(s.stamp for s in samples) - min(s.stamp for s in samples)
    distances = {k: np.hypot(*(p - r.fixes_ne).T) for k, p in preds.items()}
    return {"name": name, "protocol": protocol, "fixes": r.fixes_ne, "distances": distances,
            "on_line": distances["line"] < np.minimum(ON_LINE_M, ON_LINE * r.line_span),
            "far": r.far_estimates, "estimates": r.estimates, "untracked": r.untracked,
            "restarts": sum(r.restarts.values()), "speed": span / r.wall_s if r.wall_s > 0 else math.nan}


def _stats(d: np.ndarray) -> tuple[float, float, float]:
    d = d[np.isfinite(d)]
    if not d.size:
        return math.nan, math.nan, math.nan
    return float(np.median(d)), float(np.sqrt(np.mean(d**2))), float(np.percentile(d, 99))


def off_the_line(result: dict) -> dict:
    """``result`` on its held-out fixes off the line (the estimates' counts stay the whole
    recording's)."""
    keep = ~result["on_line"]
    return {**result, "on_line": result["on_line"][keep],
            "distances": {k: d[keep] for k, d in result["distances"].items()}}


def table(results: list[dict]) -> str:
    present = [p for p in PREDICTORS if any(p in r["distances"] for r in results)]
    head = (["recording", "protocol", "held-out fixes", "no track"]
            + [f"{p} median / RMS / p99" for p in present]
            + ["filter / line", "smoother / line", "on the line %", "> 500 m", "restarts", "x real time"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def row(label, protocol, group):
        cells = [label, protocol, str(sum(int(np.isfinite(r["distances"]["line"]).sum()) for r in group)),
                 str(sum(r["untracked"] for r in group))]
        med = {}
        for p in present:
            d = np.concatenate([r["distances"].get(p, np.full(0, np.nan)) for r in group])
            m, rms, p99 = _stats(d)
            med[p] = m
            cells.append(f"{m:.1f} / {rms:.1f} / {p99:.0f}")
        on_line = 100 * np.mean(np.concatenate([r["on_line"] for r in group]))
        cells += [f"{med['filter'] / med['line']:.2f}", f"{med.get('smoother', math.nan) / med['line']:.2f}",
                  f"{on_line:.0f}", str(sum(r["far"] for r in group)), str(sum(r["restarts"] for r in group)),
                  f"{np.nanmedian([r['speed'] for r in group]):.0f}"]
        lines.append("| " + " | ".join(cells) + " |")

    for protocol in dict.fromkeys(r["protocol"] for r in results):
        group = [r for r in results if r["protocol"] == protocol]
        singles = [r for r in group if not r["name"].startswith("swiss/")]
        for r in singles:
            row(r["name"], protocol, [r])
            if np.mean(r["on_line"]) >= ON_LINE_SHARE:
                row(f"{r['name']}, fixes off the line", protocol, [off_the_line(r)])
        swiss = [r for r in group if r["name"].startswith("swiss/")]
        if swiss:
            row(f"swiss day, {len(swiss)} flights (pooled)", protocol, swiss)
        adsb = [r for r in group if not r["name"].startswith("px4_ulog_15864")]
        if len(adsb) > 1:
            row("ADS-B pooled", protocol, adsb)
            row("ADS-B pooled, fixes off the line", protocol, [off_the_line(r) for r in adsb])
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--realdata", type=Path, default=HERE.parent.parent / "shared" / "realdata")
    p.add_argument("--swiss", type=int, default=50, help="flights of the Swiss day (0: none)")
    p.add_argument("--protocol", default="every5,gaps", help="comma-separated: every5, gaps")
    p.add_argument("--traffic", action="store_true", help="also traffic's KalmanFilter6D / KalmanSmoother6D")
    p.add_argument("--only", help="only the recordings whose name contains this")
    p.add_argument("--skip", default="", help="comma-separated: leave out recordings whose name contains one")
    p.add_argument("--method", choices=METHODS,
                   help="estimator for every recording (default: the parameter file's)")
    p.add_argument("--particles", type=int, help="particles of asr_upf (default: the parameter file's)")
    p.add_argument("--out", type=Path, help="also write the table to this file")
    args = p.parse_args(argv)
    rd = args.realdata
    if not rd.is_dir():
        p.error(f"--realdata {rd}: no such directory")
    from shepf_ros.io.tables.run import table_defaults

    params, model = _params_and_model()
    chosen = {k: v for k, v in (("method", args.method), ("particles", args.particles)) if v is not None}
    params = replace(params, **chosen)
    table_params = table_defaults(params)  # what shepf-replay TABLE uses without --params
    cases = []  # (name, samples loader, rows loader, parameters)
    for name in ADSB_BAGS:
        bag, csv = rd / "adsb_opensky" / name, rd / "adsb_opensky" / f"{name}.csv"
        cases.append((name, lambda b=bag: bag_samples(b, params), lambda c=csv: _csv_rows(c),
                      bag_params(bag, params)))
    px4 = rd / "px4_ulog_15864" / "bag"
    cases.append(("px4_ulog_15864", lambda: bag_samples(px4, params), lambda: None, bag_params(px4, params)))
    cases.append((f"px4_ulog_15864, fix and velocity delay {PX4_GPS_DELAY_S} s",  # as a PX4 user sets it
                  lambda: bag_samples(px4, params), lambda: None,
                  replace(bag_params(px4, params), fix_delay_s=PX4_GPS_DELAY_S,
                          velocity_delay_s=PX4_GPS_DELAY_S)))
    for name in ADSB_BAGS:  # the same flights' rows as tables: fixes stamped at OpenSky's last_position
        csv = rd / "adsb_opensky" / f"{name}.csv"
        if csv.exists():
            (fid, samples, rows), = table_flights(csv, min_rows=2)[:1]
            cases.append((f"{name} (table)", lambda s=samples: s, lambda r=rows: r, table_params))
    swiss = rd / "adsb_opensky" / "switzerland_2018-08-01.parquet"
    results = []
    for protocol in args.protocol.split(","):
        for name, load, rows, case_params in cases:
            if (args.only and args.only not in name) or any(k and k in name for k in args.skip.split(",")):
                continue
            print(f"realdata_holdout: {name} {protocol} ...", file=sys.stderr, flush=True)
            results.append(measure(name, load(), case_params, model, protocol, rows(), args.traffic))
            _write(args.out, results, argv, done=False)
        if args.swiss and swiss.exists() and (not args.only or args.only in "swiss"):
            for fid, samples, rows in table_flights(swiss, args.swiss):
                print(f"realdata_holdout: swiss/{fid} {protocol} ...", file=sys.stderr, flush=True)
                try:
                    results.append(measure(f"swiss/{fid}", samples, table_params, model, protocol, rows,
                                           args.traffic))
                    _write(args.out, results, argv, done=False)
                except ValueError as exc:
                    print(f"realdata_holdout: swiss/{fid}: {exc}", file=sys.stderr)
    print(table(results))
    _write(args.out, results, argv, done=True)
    return 0


NOTES = """Defaults (the packaged parameter file and model; tables on their 1 Hz grid, as
`shepf-replay TABLE` without `--params`, bags on twice their fastest input's rate, 2-10 Hz, as
`shepf-replay BAG` without `--params`), 2 CPUs shared with other work. Distances are
horizontal [m] from each predictor to the held-out fixes, positions compared as latitude /
longitude; ratios are of medians. "> 500 m": estimates more than 500 m from the line between the
fixes around them (where those are <= 30 s apart). traffic's filters do not apply to PX4 (nan).
Pooled rows pool each predictor over the recordings it has. "(table)" rows read the bags' CSVs
with the product's table reader (fixes at OpenSky's last_position); the bags and the Swiss day
stamp fixes at the state vectors' timestamps. "on the line %": held-out fixes the line predicts
within 5 cm and within 1/1000 of the distance between the fixes it runs between (0-2 % of real
positions; 40 % of the Toulouse rows, which its source interpolated linearly between positions up
to 25 s apart: within 2 cm); "fixes off the line" rows leave those out."""


def _write(out: Path | None, results: list[dict], argv: list[str], done: bool) -> None:
    """The table so far to ``out`` (a long run can be read, or stopped, at any time)."""
    if out is None:
        return
    state = "" if done else f"(partial: {len(results)} measured so far)\n\n"
    command = f"python benchmarks/realdata_holdout.py {' '.join(argv)}"
    out.write_text(f"# Real flights, held-out fixes (`{command}`)\n\n{NOTES}\n\n{state}{table(results)}\n")


def _csv_rows(path: Path):
    import pandas as pd

    if not path.exists():
        return None
    df = pd.read_csv(path)
    df["timestamp"] = df["t"].astype(float)
    return df


if __name__ == "__main__":
    sys.exit(main())
