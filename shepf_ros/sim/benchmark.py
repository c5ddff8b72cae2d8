"""``shepf-bench``: seeded Monte-Carlo benchmark of the estimators on the simulated base turn.

Every run simulates one flight per regime (seed ``S + run``, :mod:`shepf_ros.sim.regimes`) and
runs every method on the same samples: the raw fix conversion, the hybrid SR-UKF (the paper's
baseline), the adaptive SR-UKF (``asr_ukf``), the IMM-UKF (constant transition rates) and the
hybrid ASR-UPF per particle count, plus the reference rows:

* ``matched`` / ``misspecified``: "limit: filter" and "limit: smoother", a Kalman filter and RTS
  smoother from the simulator's true statistics (:mod:`shepf_ros.sim.limit`, written apart from
  the product's filter code);
* ``surveillance``: "limit: known mode", the product's SR-UKF told the true mode sequence (the
  usual bound for hybrid systems, :mod:`shepf_ros.sim.known_mode`), and one single-mode SR-UKF
  per mode the procedure uses ("single: NAME"), with the same noise;
* in every regime, "SR-UKF + smoother" and "ASR-UPF-N + smoother" (each particle budget): the
  same filter on the same samples and seed, run again with its steps recorded and smoothed over
  the whole flight (``core/smoother.py``), to compare with "limit: smoother" (the filter's own
  row comes from the run without recording, so its timing is the compiled path's).

``--sweep`` adds the misspecified regime with the paper's Q0 and R0 each scaled by 0.01, 0.1,
10, 100, alone and together, for the adaptive methods. Metrics: :mod:`shepf_ros.sim.runner`
(``score``); aggregation and tables: :mod:`shepf_ros.sim.tables`. The RMSE over runs is the
pooled ``sqrt(mean_runs(MSE))``. Errors are taken against the truth in the model's frame (the
tangent plane, or the paper's great circle for the ``base_turn_paper`` preset).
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
from shepf_ros.estimation.params import SETTINGS
from shepf_ros.sim import runner, tables
from shepf_ros.sim.known_mode import known_mode_factory
from shepf_ros.sim.metrics import state_errors
from shepf_ros.sim.regimes import REGIMES, regime_model, sim_config
from shepf_ros.sim.simulator import simulate_flight

BASE_METHODS = (("raw fix", "raw", 0), ("SR-UKF", "sr_ukf", 0), ("ASR-UKF", "asr_ukf", 0),
                ("IMM-UKF", "imm_ukf", 0))
SWEEP_SCALES = (0.01, 0.1, 10.0, 100.0)
QUICK = {"runs": 2, "particles": [300], "duration_scale": 0.5}
SMOOTHED = ("sr_ukf", "asr_upf")  # methods whose rows also get a "... + smoother" row (not in the sweep)


def method_list(particles: list[int]) -> list[tuple[str, str, int]]:
    """(label, method, particles) of every benchmarked estimator, table order."""
    return [*BASE_METHODS, *((f"ASR-UPF-{n}", "asr_upf", n) for n in particles)]


def sweep_points() -> list[tuple[str, float, float]]:
    """(label, q_scale, r_scale) of the --sweep: each scale on Q0 alone, on R0 alone, on both."""
    pts = [("Q0, R0", 1.0, 1.0)]
    for s in SWEEP_SCALES:
        pts += [(f"Q0 x {s:g}", s, 1.0), (f"R0 x {s:g}", 1.0, s), (f"both x {s:g}", s, s)]
    return pts


def run_unit(job: dict) -> dict:
    """One Monte-Carlo run of one regime (or sweep point): simulate, run, score (worker process)."""
    base = load_model(job["model"])
    cfg = sim_config(job["regime"], job["duration_scale"])
    flight = simulate_flight(cfg, seed=job["seed"])
    model = regime_model(job["regime"], base, flight.config, job["q_scale"], job["r_scale"])
    scores, example = {}, {}

    def record(label, trace, mode_model):
        scores[label] = runner.score(trace, flight, model.projection, mode_model, job["conv_threshold"],
                                     job["conv_hold"])
        if job["keep_example"]:
            example[label] = {"t": trace.t, "x": trace.x, "map_mode": trace.map_mode, "alpha": trace.alpha,
                              "err": state_errors(trace.x, flight.truth_at(trace.t, model.projection))}

    for k, (label, method, n) in enumerate(job["methods"]):
        seed = int(np.random.SeedSequence([job["seed"], k]).generate_state(1)[0])
        try:
            if method == "raw":
                record(label, runner.run_raw(flight, model.projection), None)
            elif method == "limit":
                for lab, trace in runner.run_limits(flight).items():
                    record(lab, trace, None)
            elif method == "known":
                factory = known_mode_factory(lambda t, m=model: _true_mode_index(flight, m, t))
                record(label, runner.run_estimator(flight, model, "sr_ukf", 0, seed, factory), model)
            elif method.startswith("single:"):
                single = _single_mode_model(model, method.split(":", 1)[1])
                record(label, runner.run_estimator(flight, single, "sr_ukf", 0, seed), single)
            else:
                record(label, runner.run_estimator(flight, model, method, n, seed), model)
                if method in SMOOTHED and job["point"] is None:
                    smoothed_label = f"{label} + smoother"
                    try:
                        _, smoothed = runner.run_estimator_smoothed(flight, model, method, n, seed)
                        record(smoothed_label, smoothed, model)
                    except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
                        scores[smoothed_label] = {"failed": f"{type(exc).__name__}: {exc}"}
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            scores[label] = {"failed": f"{type(exc).__name__}: {exc}"}
    out = {"regime": job["regime"], "point": job["point"], "run": job["run"], "seed": job["seed"],
           "scores": scores, "switch_times": flight.switch_times.tolist()}
    if job["keep_example"]:
        out["example"] = {"t_true": flight.t, "mode_true": flight.mode_true,
                          "ne_true": flight.x_in(model.projection)[:, :2],
                          "switch_times": flight.switch_times, "mode_names": flight.mode_names,
                          "methods": example}
    return out


def _true_mode_index(flight, model, t: float) -> int:
    """The model's mode with the kinds (turning, level) of the flight's true mode at t."""
    kinds = runner.mode_kinds(flight.mode_names)[flight.mode_at([t])[0]]
    matches = np.flatnonzero((runner.mode_kinds(model.modes) == kinds).all(axis=1))
    return int(matches[0])


def _single_mode_model(model, name: str):
    i = model.mode_names.index(name)
    return dataclasses.replace(model, modes=(model.modes[i],), initial_mode=0, guards=(), lateral_guards=(),
                               vertical_guards=(), imm_rates=None, terminal_modes=(), unused_modes=())


def regime_methods(regime: str, model, particles: list[int], sweep: bool) -> list[tuple[str, str, int]]:
    """The rows run in ``regime`` (the sweep runs only the adaptive methods and the limit)."""
    if sweep:
        return [("ASR-UKF", "asr_ukf", 0), *((f"ASR-UPF-{n}", "asr_upf", n) for n in particles),
                ("limit", "limit", 0)]
    rows = method_list(particles)
    if regime == "surveillance":
        used = [m for i, m in enumerate(model.mode_names) if i not in model.unused_modes]
        return [*rows, ("limit: known mode", "known", 0), *((f"single: {m}", f"single:{m}", 0) for m in used)]
    return [*rows, ("limit", "limit", 0)]


def _versions() -> dict:
    import matplotlib
    import scipy

    out = {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
           "matplotlib": matplotlib.__version__}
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


def _none_to_nan(obj):
    """In place: JSON nulls back to NaN (inverse of ``_jsonable``)."""
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for k, v in items:
        if v is None:
            obj[k] = math.nan
        else:
            _none_to_nan(v)


def _particles(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}")
    for n in values:  # the estimator's particles setting (estimation/params.py) decides what is valid
        problem = SETTINGS["particles"].problem(n)
        if problem is not None:
            raise argparse.ArgumentTypeError(problem)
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
                    "hybrid ASR-UPF on the simulated base-turn approach, against the accuracy limit.",
        epilog="Example: shepf-bench --quick --out bench_out   |   shepf-bench --runs 50 --out results/")
    p.add_argument("--runs", type=_positive(int), default=50, help="Monte-Carlo runs per regime (default 50)")
    p.add_argument("--particles", type=_particles, default=[100, 300, 500],
                   help="ASR-UPF particle budgets, comma-separated (default 100,300,500); each "
                        f"{SETTINGS['particles'].constraints_text()}")
    p.add_argument("--regime", choices=[*REGIMES, "all"], default="all",
                   help="which regime(s) to run (default all: " + ", ".join(REGIMES) + ")")
    p.add_argument("--sweep", action="store_true",
                   help="also the misspecified regime with Q0 and R0 scaled by 0.01, 0.1, 10, 100 "
                        "(alone and together), adaptive methods only")
    p.add_argument("--sweep-runs", type=_positive(int), help="runs per sweep point (default: --runs)")
    p.add_argument("--seed", type=int, default=0, help="seed of run 0; run r uses seed+r (default 0)")
    p.add_argument("--out", type=Path, help="write results.json, runs.jsonl, table.md and figures here")
    p.add_argument("--quick", action="store_true",
                   help=f"preset: {QUICK['runs']} runs, ASR-UPF-{QUICK['particles'][0]} only, flight "
                        f"shortened by --duration-scale {QUICK['duration_scale']}")
    p.add_argument("--workers", type=_positive(int), default=min(2, os.cpu_count() or 1),
                   help="worker processes (default: 2 or the CPU count if smaller)")
    p.add_argument("--duration-scale", type=_positive(float), default=1.0,
                   help="shorten the flight by this factor in (0, 1] (default 1: the ~700 s flight)")
    p.add_argument("--model", help="model file or packaged name (default base_turn; base_turn_paper is the "
                                   "paper's preset)")
    p.add_argument("--conv-threshold", type=_positive(float), default=15.0,
                   help="convergence: 3-D position error threshold [m] (default 15)")
    p.add_argument("--conv-hold", type=_positive(float), default=10.0,
                   help="convergence: the error must stay below the threshold this long [s] (default 10)")
    p.add_argument("--tabulate", type=Path, metavar="RUNS_JSONL",
                   help="only aggregate and print the runs of an earlier (possibly interrupted) runs.jsonl")
    return p


def make_jobs(args, model) -> list[dict]:
    regimes = list(REGIMES) if args.regime == "all" else [args.regime]
    common = {"model": args.model, "duration_scale": args.duration_scale,
              "conv_threshold": args.conv_threshold, "conv_hold": args.conv_hold}
    jobs = []
    for r in range(args.runs):  # interleaved: a partial run covers every regime
        for regime in regimes:
            jobs.append({**common, "regime": regime, "point": None, "run": r, "seed": args.seed + r,
                         "q_scale": 1.0, "r_scale": 1.0, "keep_example": r == 0 and args.out is not None,
                         "methods": regime_methods(regime, model, args.particles, sweep=False)})
    if args.sweep:
        sweep_particles = [n for n in args.particles if n == 300] or args.particles[:1]
        for r in range(args.sweep_runs or args.runs):
            for label, q, s in sweep_points():
                jobs.append({**common, "regime": "misspecified", "point": label, "run": r,
                             "seed": args.seed + r, "q_scale": q, "r_scale": s, "keep_example": False,
                             "methods": regime_methods("misspecified", model, sweep_particles, sweep=True)})
    return jobs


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
        model = load_model(args.model)
    except ModelFileError as exc:
        parser.error(str(exc))
    if args.out is not None:
        try:
            args.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            parser.error(f"--out {args.out}: {exc.strerror}")
    jobs = make_jobs(args, model)
    sweep = ", sweep" if args.sweep else ""
    print(f"shepf-bench: {len(jobs)} job(s) ({args.runs} run(s) per regime{sweep}), model {model.name}, "
          f"{args.workers} worker(s)", file=sys.stderr)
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
    title = (f"# shepf-bench: {args.runs} runs per regime, seeds {args.seed}..{args.seed + args.runs - 1}, "
             f"model {model.name}, wall time {wall:.0f} s on {args.workers} worker(s)")
    report, aggs = tables.report(title, results)
    print(report)
    if args.out is not None:
        _write_outputs(args, model, results, aggs, report, wall)
    return 0


def _tabulate(parser: argparse.ArgumentParser, args) -> int:
    try:
        runs = [json.loads(line) for line in args.tabulate.read_text().splitlines() if line.strip()]
    except OSError as exc:
        parser.error(f"--tabulate {args.tabulate}: {exc.strerror}")
    except json.JSONDecodeError as exc:
        parser.error(f"--tabulate {args.tabulate}: not a runs.jsonl file ({exc})")
    if not runs:
        parser.error(f"--tabulate {args.tabulate}: no runs")
    _none_to_nan(runs)
    title = f"# shepf-bench (tabulated from {args.tabulate.name}): {len(runs)} job(s)"
    report, aggs = tables.report(title, runs)
    print(report)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "table.md").write_text(report + "\n")
        doc = {"source": str(args.tabulate), "versions": _versions(), "aggregate": aggs}
        (args.out / "results.json").write_text(json.dumps(_jsonable(doc), indent=1))
    return 0


def _run_jobs(jobs: list[dict], workers: int, sink=None) -> list[dict]:
    """Run the jobs (in ``workers`` processes); each finished run goes to ``sink`` (one JSON line
    per run) as it arrives, so that an interrupted benchmark keeps them."""
    from tqdm import tqdm

    out = []

    def done(result: dict) -> None:
        out.append(result)
        if sink is not None:
            sink.write(json.dumps(_jsonable({k: v for k, v in result.items() if k != "example"})) + "\n")
            sink.flush()
        bar.update()

    with tqdm(total=len(jobs), desc="runs", unit="run", file=sys.stderr) as bar:
        if workers == 1:
            for job in jobs:
                done(run_unit(job))
            return out
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for fut in as_completed([pool.submit(run_unit, job) for job in jobs]):
                done(fut.result())
    return out


def _write_outputs(args, model, results, aggs, report, wall) -> None:
    from shepf_ros.sim.figures import write_figures

    figures = []
    for r in results:
        if "example" in r:
            figures += [p.name for p in write_figures(r.pop("example"), args.out, r["regime"], "ASR-UPF-300")]
    doc = {
        "config": {"runs": args.runs, "particles": args.particles, "regime": args.regime, "sweep": args.sweep,
                   "seed": args.seed, "model": model.name, "workers": args.workers,
                   "duration_scale": args.duration_scale, "conv_threshold_m": args.conv_threshold,
                   "conv_hold_s": args.conv_hold},
        "versions": _versions(), "wall_time_s": wall, "paper_table3": tables.PAPER_TABLE3,
        "aggregate": aggs,
    }
    (args.out / "results.json").write_text(json.dumps(_jsonable(doc), indent=1))
    (args.out / "table.md").write_text(report + "\n")
    print(f"shepf-bench: wrote {args.out}/results.json, runs.jsonl, table.md and {len(figures)} figures",
          file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
