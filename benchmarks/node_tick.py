"""Tick time of the estimator's pipeline on one core, per method and particle count.

    python benchmarks/node_tick.py [--particles 50,100,300,...] [--scale 0.3] [--rate 10]
                                   [--search] [--seed 0]

Replays a simulated base-turn flight (``shepf_ros.sim``; fix 1 Hz, baro 5 Hz, velocity and IMU
10 Hz, all transitions) through :class:`EstimationPipeline`, calling ``tick`` at ``rate`` Hz
in stamp time exactly as the node's timer does, and times every tick, BLAS limited to one
thread and the process pinned to one CPU: CPU time (``time.process_time``, what the tick costs)
and wall time (``time.perf_counter``, what it took on this machine, including preemption by
other processes). A tick *overruns* when its CPU time exceeds the tick period (the wall-time
maximum is shown too; on a loaded machine it is noisy). ``--search`` bisects the highest
ASR-UPF particle count with no overrun. The node adds message conversion and publishing
(a fraction of a millisecond per estimate) on top.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from shepf_ros.io.params import EstimatorParams  # noqa: E402
from shepf_ros.io.pipeline import EstimationPipeline  # noqa: E402
from shepf_ros.sim.simulator import SimConfig, simulate_flight  # noqa: E402


def run(samples, method: str, particles: int, rate_hz: float) -> dict:
    """Tick durations [ms] of one replay; the samples are pushed as they would arrive."""
    params = EstimatorParams(method=method, particles=particles, rate_hz=rate_hz)
    pipeline = EstimationPipeline(params)
    period = 1.0 / rate_hz
    samples = sorted(samples, key=lambda s: s.stamp)
    durations, walls, steps = [], [], []
    warm_up = None  # ticks before the filter has run 10 ticks (first-call costs) are not timed
    i, now = 0, samples[0].stamp
    while i < len(samples) or now < samples[-1].stamp + 2 * params.latency_s:
        while i < len(samples) and samples[i].stamp <= now:
            pipeline.push(samples[i], now=now)
            i += 1
        start, cpu = time.perf_counter(), time.process_time()
        out = pipeline.tick(now)
        durations.append(1e3 * (time.process_time() - cpu))
        walls.append(1e3 * (time.perf_counter() - start))
        steps.append(len(out))
        if warm_up is None and pipeline.initialized:
            warm_up = len(durations) + 10
        now += period
    d = np.array(durations[warm_up:])
    return {"mean": d.mean(), "p99": np.percentile(d, 99), "max": d.max(), "wall_max": max(walls[warm_up:]),
            "argmax_s": float(np.argmax(d) * period),
            "overruns": int(np.sum(d > 1e3 * period)), "ticks": len(d), "steps_per_tick": np.mean(steps)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", default="50,100,300,500,1000,2000",
                    help="ASR-UPF particle counts (comma-separated)")
    ap.add_argument("--scale", type=float, default=0.3, help="flight duration scale (0, 1] (default 0.3)")
    ap.add_argument("--rate", type=float, default=10.0, help="tick rate [Hz] (default 10)")
    ap.add_argument("--search", action="store_true", help="bisect the highest particle count without overrun")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        counts = [int(c) for c in args.particles.split(",")]
        flight = simulate_flight(SimConfig().scaled(args.scale), seed=args.seed)
    except ValueError as exc:
        print(f"node_tick: error: {exc}", file=sys.stderr)
        return 2
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    samples = flight.samples()
    print(f"flight {flight.t[-1]:.0f} s (scale {args.scale:g}), {len(samples)} samples, "
          f"tick {args.rate:g} Hz, one core", flush=True)
    header = ("method", "N", "cpu mean ms", "cpu p99 ms", "cpu max ms", "wall max ms", "overruns",
              "steps/tick")
    print("{:>8} {:>6} {:>11} {:>10} {:>10} {:>11} {:>9} {:>10}".format(*header))
    rows = [("sr_ukf", 2), ("asr_ukf", 2), ("imm_ukf", 2)] + [("asr_upf", n) for n in counts]
    best = None
    for method, n in rows:
        r = run(samples, method, n, args.rate)
        label = str(n) if method == "asr_upf" else "-"
        print(f"{method:>8} {label:>6} {r['mean']:11.2f} {r['p99']:10.2f} {r['max']:10.2f} "
              f"{r['wall_max']:11.2f} {r['overruns']:9d} {r['steps_per_tick']:10.2f}", flush=True)
        if method == "asr_upf" and r["overruns"] == 0:
            best = n if best is None else max(best, n)
    if args.search:
        ok = best or 2
        bad = next((n for n in sorted(counts) if n > ok), None) or 2 * ok
        while bad - ok > max(10, ok // 20):
            mid = (ok + bad) // 2
            r = run(samples, "asr_upf", mid, args.rate)
            print(f"  search N={mid}: cpu max {r['max']:.1f} ms, overruns {r['overruns']}", flush=True)
            ok, bad = (mid, bad) if r["overruns"] == 0 else (ok, mid)
        best = ok
    print(f"highest ASR-UPF particle count without overrun at {args.rate:g} Hz: {best}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
