"""Tick time of the estimator's pipeline on one core, per method and particle count.

    python benchmarks/node_tick.py [--particles 50,100,300,...] [--scale 0.3] [--rate 10]
                                   [--search] [--repeat 2] [--offset 0.037] [--seed 0]

Replays a simulated base-turn flight (``shepf_ros.sim``; fix 1 Hz, baro 5 Hz, velocity and IMU
10 Hz, all transitions; stamps shifted off the tick grid as live stamps are) through
:class:`EstimationPipeline`, calling ``tick`` at ``rate`` Hz in stamp time exactly as the
node's timer does, and times every tick, BLAS limited to one
thread and the process pinned to one CPU: CPU time (``time.process_time``, what the tick costs)
and wall time (``time.perf_counter``, what it took on this machine, including preemption by
other processes). Each configuration is replayed ``--repeat`` times and each tick's CPU time is
its minimum over the repeats ("cpu" columns; the raw maximum and the wall maximum are shown
too: on a loaded virtual machine they carry random stalls). A tick *overruns* when its CPU
time exceeds the tick period. ``--search`` bisects the highest
ASR-UPF particle count with no overrun. The node adds message conversion and publishing
(a fraction of a millisecond per estimate) on top.

The core's compiled kernels are compiled, or loaded from numba's cache, when the pipeline is
built (it imports ``core.estimators``), and ``warm_up`` runs before the first replay, as in the
node's constructor; the
"start" columns are the CPU time of the tick in which the filter started (its first step
included) and the largest of the ten ticks after it (not in the other columns).
``--backend numpy`` runs the core's numpy reference instead.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402

import numpy as np  # noqa: E402

from shepf_ros.core.model_file import load_model  # noqa: E402
from shepf_ros.estimation.params import EstimatorParams  # noqa: E402
from shepf_ros.estimation.pipeline import EstimationPipeline  # noqa: E402
from shepf_ros.sim.simulator import SimConfig, simulate_flight  # noqa: E402


def replay_once(samples, params: EstimatorParams, model):
    """Per-tick CPU and wall times [ms] and estimate counts of one replay (samples pushed as
    they would arrive, one tick per period), and the index of the first timed tick."""
    pipeline = EstimationPipeline(params, model=model)
    period = 1.0 / params.rate_hz
    cpu_ms, wall_ms, steps = [], [], []
    warm_up = None  # the first 10 ticks of the running filter (first-call costs) are not timed
    first = None  # index of the tick in which the filter started
    i, now = 0, samples[0].stamp
    while i < len(samples) or now < samples[-1].stamp + 2 * params.latency_s:
        while i < len(samples) and samples[i].stamp <= now:
            pipeline.push(samples[i], now=now)
            i += 1
        start, cpu = time.perf_counter(), time.process_time()
        out = pipeline.tick(now)
        cpu_ms.append(1e3 * (time.process_time() - cpu))
        wall_ms.append(1e3 * (time.perf_counter() - start))
        steps.append(len(out))
        if warm_up is None and pipeline.initialized:
            warm_up = len(cpu_ms) + 10
            first = len(cpu_ms) - 1
        now += period
    return np.array(cpu_ms), np.array(wall_ms), np.array(steps), warm_up, first


def run(samples, model, method: str, particles: int, rate_hz: float, repeat: int) -> dict:
    """Tick statistics [ms] over ``repeat`` identical replays: each tick's CPU time is its
    minimum over the repeats (the work is deterministic, so this removes random stalls of a
    shared machine while keeping every reproducible slow tick)."""
    params = EstimatorParams(method=method, particles=particles, rate_hz=rate_hz)
    samples = sorted(samples, key=lambda s: s.stamp)
    runs = [replay_once(samples, params, model) for _ in range(repeat)]
    warm_up, start = runs[0][3], runs[0][4]
    cpu_all = np.min([r[0] for r in runs], axis=0)
    cpu = cpu_all[warm_up:]
    raw_max = max(r[0][warm_up:].max() for r in runs)
    wall_max = max(r[1][warm_up:].max() for r in runs)
    period_ms = 1e3 / rate_hz
    return {"mean": cpu.mean(), "p99": np.percentile(cpu, 99), "max": cpu.max(), "raw_max": raw_max,
            "wall_max": wall_max, "overruns": int(np.sum(cpu > period_ms)), "ticks": len(cpu),
            "steps_per_tick": runs[0][2].mean(), "start": cpu_all[start],
            "after_start": cpu_all[start + 1:warm_up].max()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", default="100,300,1000,3000",
                    help="ASR-UPF particle counts (comma-separated)")
    ap.add_argument("--scale", type=float, default=0.3, help="flight duration scale (0, 1] (default 0.3)")
    ap.add_argument("--rate", type=float, default=10.0, help="tick rate [Hz] (default 10)")
    ap.add_argument("--search", action="store_true", help="bisect the highest particle count without overrun")
    ap.add_argument("--repeat", type=int, default=2, help="identical replays per row (default 2)")
    ap.add_argument("--offset", type=float, default=0.037,
                    help="shift of every stamp [s] (default 0.037): live sensor stamps do not fall on "
                         "the tick grid, so fixes and altitudes are steps of their own")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--backend", choices=("numba", "numpy"), default="numba",
                    help="the core's compiled kernels (default) or its numpy reference")
    args = ap.parse_args(argv)
    try:
        counts = [int(c) for c in args.particles.split(",")]
        flight = simulate_flight(SimConfig().scaled(args.scale), seed=args.seed)
        model = load_model()
    except ValueError as exc:
        print(f"node_tick: error: {exc}", file=sys.stderr)
        return 2
    from shepf_ros.core import kernels

    kernels.set_backend(args.backend)
    from shepf_ros.core.estimators import warm_up

    warm_up()  # as the node's constructor does, so the "start" columns measure the same tick
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    samples = [replace(s, stamp=s.stamp + args.offset) for s in flight.samples()]
    print(f"flight {flight.t[-1]:.0f} s (scale {args.scale:g}), {len(samples)} samples, "
          f"tick {args.rate:g} Hz, one core, core kernels: {kernels.backend()}", flush=True)
    header = ("method", "N", "cpu mean ms", "cpu p99 ms", "cpu max ms", "raw cpu max", "wall max ms",
              "overruns", "steps/tick", "start ms", "next 10 max")
    print("{:>8} {:>6} {:>11} {:>10} {:>10} {:>11} {:>11} {:>9} {:>10} {:>9} {:>11}".format(*header))
    rows = [("sr_ukf", 2), ("asr_ukf", 2), ("imm_ukf", 2)] + [("asr_upf", n) for n in counts]
    best = None
    for method, n in rows:
        r = run(samples, model, method, n, args.rate, args.repeat)
        label = str(n) if method == "asr_upf" else "-"
        print(f"{method:>8} {label:>6} {r['mean']:11.2f} {r['p99']:10.2f} {r['max']:10.2f} "
              f"{r['raw_max']:11.2f} {r['wall_max']:11.2f} {r['overruns']:9d} {r['steps_per_tick']:10.2f} "
              f"{r['start']:9.2f} {r['after_start']:11.2f}", flush=True)
        if method == "asr_upf" and r["overruns"] == 0:
            best = n if best is None else max(best, n)
    if args.search:
        ok = best or 2
        bad = next((n for n in sorted(counts) if n > ok), None) or 2 * ok
        while bad - ok > max(10, ok // 20):
            mid = (ok + bad) // 2
            r = run(samples, model, "asr_upf", mid, args.rate, args.repeat)
            print(f"  search N={mid}: cpu max {r['max']:.1f} ms, overruns {r['overruns']}", flush=True)
            ok, bad = (mid, bad) if r["overruns"] == 0 else (ok, mid)
        best = ok
    print(f"highest ASR-UPF particle count without overrun at {args.rate:g} Hz: {best}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
