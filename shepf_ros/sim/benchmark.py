"""``shepf-bench``: seeded Monte-Carlo benchmark of the estimators on the simulated base turn.

Every run simulates one flight (seed ``S + run``) and runs every method on the same data: the
raw fix conversion (no filter), the hybrid SR-UKF (the paper's baseline), the adaptive hybrid
SR-UKF (adaptation without particles), the IMM-UKF (constant transition rates) and the hybrid
ASR-UPF with each particle count. Both noise regimes use the same flights (see
:mod:`shepf_ros.sim.regimes`). Metrics are defined in :mod:`shepf_ros.sim.metrics`; the RMSE
of a method over the runs is the pooled ``sqrt(mean_runs(MSE))``.

The paper's own Table 3 (its B737 flight-dynamics model, so compare ratios, not metres) is
printed beside the result, with the ratio ASR-UPF-300 / SR-UKF for both.

Frames. By default (``--earth curved``) the procedure is flown in altitude over the WGS-84
earth, as an aircraft flies it; the estimators' errors are taken against the truth expressed
in the model file's projection (``great_circle`` in the packaged base turn: ``d = h0 - h``, so
the guards on ``d`` are guards on height). ``--earth flat`` flies the procedure in the datum's
tangent plane instead (``d = -H`` there), the frame in which a ``tangent_plane`` model file is
exact; a level aircraft 45 km out is then ~160 m above the aerodrome-level sphere.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from shepf_ros.core.model_file import ModelFileError, load_model
from shepf_ros.sim import runner, tables
from shepf_ros.sim.metrics import state_errors
from shepf_ros.sim.regimes import REGIMES, filter_noise
from shepf_ros.sim.simulator import SimConfig, simulate_flight

BASE_METHODS = (("raw fix", "raw", 0), ("SR-UKF", "sr_ukf", 1), ("ASR-UKF", "asr_ukf", 1),
                ("IMM-UKF", "imm_ukf", 1))
QUICK = {"runs": 2, "particles": [300], "duration_scale": 0.5}


def method_list(particles: list[int]) -> list[tuple[str, str, int]]:
    """(label, method, particles) of every benchmarked method, table order."""
    return [*BASE_METHODS, *((f"ASR-UPF-{n}", "asr_upf", n) for n in particles)]


def _load(model_path: str | None, projection: str):
    model = load_model(model_path)
    if projection != "model":
        model = dataclasses.replace(model, projection=projection)
    return model


def run_unit(job: dict) -> dict:
    """One Monte-Carlo run of one regime: simulate, run every method, score (worker process)."""
    model = _load(job["model_path"], job["projection"])
    flight = simulate_flight(job["sim_config"], seed=job["seed"])
    noise = filter_noise(job["regime"], flight.config, model.dt_nominal)
    scores, example = {}, {}
    for k, (label, method, n) in enumerate(method_list(job["particles"])):
        est_seed = int(np.random.SeedSequence([job["seed"], k]).generate_state(1)[0])
        try:
            if method == "raw":
                trace = runner.run_raw(flight, model.projection)
            else:
                trace = runner.run_estimator(flight, model, method, n, est_seed, noise)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            scores[label] = {"failed": f"{type(exc).__name__}: {exc}"}
            continue
        scores[label] = runner.score(trace, flight, model.projection, job["conv_threshold"], job["conv_hold"])
        if job["keep_example"]:
            x_true = flight.truth_at(trace.t, model.projection)
            example[label] = {"t": trace.t, "x": trace.x, "err": state_errors(trace.x, x_true),
                              "map_mode": trace.map_mode, "alpha": trace.alpha}
    out = {"regime": job["regime"], "run": job["run"], "seed": job["seed"], "scores": scores,
           "switch_times": flight.switch_times.tolist()}
    if job["keep_example"]:
        out["example"] = {"t_true": flight.t, "mode_true": flight.mode_true,
                          "ne_true": flight.x_in(model.projection)[:, :2],
                          "switch_times": flight.switch_times, "mode_names": flight.mode_names,
                          "methods": example}
    return out


def _versions() -> dict:
    import matplotlib
    import scipy

    out = {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
           "matplotlib": matplotlib.__version__}
    try:
        from importlib.metadata import version

        out["shepf_ros"] = version("shepf_ros")
    except Exception:  # not installed as a distribution (source tree)
        out["shepf_ros"] = "source tree"
    try:
        out["git_commit"] = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, capture_output=True,
            text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        out["git_commit"] = None
    return out


def _jsonable(obj):
    """Replace NaN/inf by None and numpy scalars by Python ones, recursively."""
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _particles(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 2:
        raise argparse.ArgumentTypeError(f"particle counts must be integers >= 2, got {text!r}")
    return values


def _positive(kind):
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not v > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
        return v
    return parse


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="shepf-bench",
        description="Seeded Monte-Carlo benchmark of raw fixes, hybrid SR-UKF, adaptive SR-UKF, IMM-UKF and "
                    "hybrid ASR-UPF on the simulated base-turn approach (paper Table 3 layout).",
        epilog="Example: shepf-bench --quick --out bench_out   |   shepf-bench --runs 50 --out results/")
    p.add_argument("--runs", type=_positive(int), default=50, help="Monte-Carlo runs per regime (default 50)")
    p.add_argument("--particles", type=_particles, default=[100, 300, 500],
                   help="ASR-UPF particle counts, comma-separated (default 100,300,500)")
    p.add_argument("--regime", choices=[*REGIMES, "both"], default="both",
                   help="noise regime: filters told the true noise, or the paper's Q0/R0 (default both)")
    p.add_argument("--seed", type=int, default=0, help="seed of run 0; run r uses seed+r (default 0)")
    p.add_argument("--out", type=Path, help="write results.json, table.md and PNG figures to this directory")
    p.add_argument("--quick", action="store_true",
                   help=f"preset: {QUICK['runs']} runs, ASR-UPF with {QUICK['particles'][0]} particles only, "
                        f"flight shortened by --duration-scale {QUICK['duration_scale']}")
    p.add_argument("--workers", type=_positive(int), default=min(2, os.cpu_count() or 1),
                   help="worker processes (default: 2 or the CPU count if smaller)")
    p.add_argument("--duration-scale", type=_positive(float), default=1.0,
                   help="shorten the flight by this factor in (0, 1] for previews/tests (default 1 = the "
                        "paper's ~700 s flight); see SimConfig.scaled")
    p.add_argument("--earth", choices=("curved", "flat"), default="curved",
                   help="fly the procedure in altitude over the WGS-84 earth (default) or in the datum's "
                        "tangent plane")
    p.add_argument("--projection", choices=("model", "tangent_plane", "great_circle"), default="model",
                   help="measurement projection of the estimators (default: the model file's)")
    p.add_argument("--model", help="model file (default: the packaged base_turn.yaml)")
    p.add_argument("--conv-threshold", type=_positive(float), default=15.0,
                   help="convergence: 3-D position error threshold [m] (default 15)")
    p.add_argument("--conv-hold", type=_positive(float), default=10.0,
                   help="convergence: the error must stay below the threshold this long [s] (default 10)")
    p.add_argument("--tabulate", type=Path, metavar="RUNS_JSONL",
                   help="only print (and with --out write table.md / results.json of) the tables of an "
                        "earlier, possibly interrupted, benchmark's runs.jsonl")
    return p


def _tabulate(parser: argparse.ArgumentParser, args) -> int:
    """Aggregate and print the runs of a runs.jsonl file (no simulation)."""
    try:
        runs = [json.loads(line) for line in args.tabulate.read_text().splitlines() if line.strip()]
    except OSError as exc:
        parser.error(f"--tabulate {args.tabulate}: {exc.strerror}")
    except json.JSONDecodeError as exc:
        parser.error(f"--tabulate {args.tabulate}: not a runs.jsonl file ({exc})")
    if not runs:
        parser.error(f"--tabulate {args.tabulate}: no runs")
    _none_to_nan(runs)
    labels = list(runs[0]["scores"])
    regimes = [r for r in REGIMES if any(run["regime"] == r for run in runs)]
    by_regime = {g: sorted((r for r in runs if r["regime"] == g), key=lambda r: r["run"]) for g in regimes}
    aggs = {g: tables.aggregate(by_regime[g], labels) for g in regimes}
    particles = [int(lbl.rsplit("-", 1)[1]) for lbl in labels if lbl.startswith("ASR-UPF-")]
    title = (f"# shepf-bench (tabulated from {args.tabulate.name}): "
             + ", ".join(f"{g}: {len(by_regime[g])} runs" for g in regimes))
    runs_by_regime = {g: len(by_regime[g]) for g in regimes}
    report = tables.report(title, aggs, labels, runs_by_regime, tables.ratio_label(particles))
    print(report)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "table.md").write_text(report + "\n")
        doc = {"source": str(args.tabulate), "versions": _versions(), "paper_table3": tables.PAPER_TABLE3,
               "aggregate": aggs, "runs": by_regime}
        (args.out / "results.json").write_text(json.dumps(_jsonable(doc), indent=1))
    return 0


def _none_to_nan(obj):
    """In place: JSON nulls in score lists/dicts back to NaN (inverse of ``_jsonable``)."""
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for k, v in items:
        if v is None:
            obj[k] = math.nan
        else:
            _none_to_nan(v)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.tabulate is not None:
        return _tabulate(parser, args)
    if args.quick:
        args.runs, args.particles = QUICK["runs"], list(QUICK["particles"])
        args.duration_scale = QUICK["duration_scale"]
    if args.duration_scale > 1:
        parser.error("--duration-scale must be in (0, 1]")
    try:
        model = _load(args.model, args.projection)
    except ModelFileError as exc:
        parser.error(str(exc))
    sim_config = SimConfig(earth=args.earth)
    if args.duration_scale < 1:
        sim_config = sim_config.scaled(args.duration_scale)
    if args.out is not None:
        try:
            args.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            parser.error(f"--out {args.out}: {exc.strerror}")
    regimes = list(REGIMES) if args.regime == "both" else [args.regime]
    labels = [m[0] for m in method_list(args.particles)]
    jobs = [{"regime": regime, "run": r, "seed": args.seed + r, "sim_config": sim_config,
             "model_path": args.model, "projection": args.projection, "particles": args.particles,
             "conv_threshold": args.conv_threshold, "conv_hold": args.conv_hold,
             "keep_example": r == 0 and args.out is not None}
            for r in range(args.runs) for regime in regimes]  # interleaved: a partial run covers both
    print(f"shepf-bench: {args.runs} run(s) x {len(regimes)} regime(s), methods: {', '.join(labels)}; "
          f"earth={args.earth}, projection={model.projection}, {args.workers} worker(s)", file=sys.stderr)
    t0 = time.time()
    sink = None if args.out is None else (args.out / "runs.jsonl").open("w")
    try:
        results = _run_jobs(jobs, args.workers, sink)
    except KeyboardInterrupt:
        print("shepf-bench: interrupted (finished runs are in DIR/runs.jsonl with --out)", file=sys.stderr)
        return 130
    finally:
        if sink is not None:
            sink.close()
    wall = time.time() - t0
    by_regime = {regime: sorted((r for r in results if r["regime"] == regime), key=lambda r: r["run"])
                 for regime in regimes}
    aggs = {regime: tables.aggregate(runs, labels) for regime, runs in by_regime.items()}
    upf = tables.ratio_label(args.particles)
    title = (f"# shepf-bench: {args.runs} runs per regime, seeds {args.seed}..{args.seed + args.runs - 1}, "
             f"earth={args.earth}, projection={model.projection}, "
             f"wall time {wall:.0f} s on {args.workers} worker(s)")
    report = tables.report(title, aggs, labels, dict.fromkeys(regimes, args.runs), upf)
    print(report)
    if args.out is not None:
        _write_outputs(args, model, sim_config, by_regime, aggs, report, wall, upf)
    return 0


def _run_jobs(jobs: list[dict], workers: int, sink=None) -> list[dict]:
    """Run the jobs (in ``workers`` processes); each finished run's scores go to ``sink`` (a text
    file, one JSON line per run) as they arrive, so that an interrupted benchmark keeps them."""
    from tqdm import tqdm

    out = []

    def done(result: dict) -> None:
        out.append(result)
        if sink is not None:
            line = {k: v for k, v in result.items() if k != "example"}
            sink.write(json.dumps(_jsonable(line)) + "\n")
            sink.flush()
        bar.update()

    with tqdm(total=len(jobs), desc="runs", unit="run", file=sys.stderr) as bar:
        if workers == 1:
            for job in jobs:
                done(run_unit(job))
            return out
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(run_unit, job) for job in jobs]
            for fut in as_completed(futures):
                done(fut.result())
    return out


def _write_outputs(args, model, sim_config, by_regime, aggs, report, wall, upf) -> None:
    from shepf_ros.sim.figures import write_figures

    figures = []
    for regime, runs in by_regime.items():
        if runs and "example" in runs[0]:
            figures += [p.name for p in write_figures(runs[0].pop("example"), args.out, regime, upf)]
    doc = {
        "config": {"runs": args.runs, "particles": args.particles, "regimes": list(by_regime),
                   "seed": args.seed, "earth": args.earth, "projection": model.projection,
                   "model": args.model or "packaged base_turn.yaml", "workers": args.workers,
                   "duration_scale": args.duration_scale, "conv_threshold_m": args.conv_threshold,
                   "conv_hold_s": args.conv_hold, "sim_config": dataclasses.asdict(sim_config)},
        "versions": _versions(),
        "wall_time_s": wall,
        "paper_table3": tables.PAPER_TABLE3,
        "aggregate": aggs,
        "runs": by_regime,
        "figures": figures,
    }
    (args.out / "results.json").write_text(json.dumps(_jsonable(doc), indent=1))
    (args.out / "table.md").write_text(report + "\n")
    print(f"shepf-bench: wrote {args.out}/results.json, runs.jsonl, table.md and {len(figures)} figures",
          file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
