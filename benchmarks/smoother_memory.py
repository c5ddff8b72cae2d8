"""Peak memory of smoothing a long flight: ``python benchmarks/smoother_memory.py [--hours 2]
[--rate 15] [--model aircraft] [--method asr_upf]``.

Records a few real steps of the estimator (simulated base-turn inputs, the chosen model and
method) and feeds their step records again and again, at ``--rate`` steps per second of flight,
into a ``SmoothingRecorder`` (float32 kernels, as ``shepf-replay --smooth``), then runs the
backward pass over all of them keeping the smoothed track as the replay does (t, x, P of the
four pose states, the mode probabilities). Prints the stored bytes per step and the process's
peak resident memory (``ru_maxrss``) before and after. A stand-in for a 2-hour replay: the
records are the real size (as many propagated modes and pairs as the steps had), their values
repeat.
"""
from __future__ import annotations

import argparse
import resource
import time

import numpy as np

from shepf_ros.core import smoother
from shepf_ros.core.estimators import make_estimator
from shepf_ros.core.model_file import load_model
from shepf_ros.sim.simulator import SimConfig, simulate_flight


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--hours", type=float, default=2.0)
    p.add_argument("--rate", type=float, default=15.0, help="estimator steps per second of flight")
    p.add_argument("--model", default="aircraft")
    p.add_argument("--method", default="asr_upf")
    args = p.parse_args(argv)
    import sys
    sys.path.insert(0, "test/unit/core")
    from core_helpers import run_estimator  # the tests' driver of an estimator over a flight

    model = load_model(args.model)
    flight = simulate_flight(SimConfig().scaled(0.3), 0)
    est = make_estimator(model, args.method, 300, seed=0, datum=flight.datum, record_transitions=True)
    ests = run_estimator(est, flight, t_end=flight.t[0] + 200.0)
    trs = [e.transition for e in ests[-500:]]  # after the start: the modes the flight uses
    steps = int(args.hours * 3600 * args.rate)
    base = rss_mb()
    rec = smoother.SmoothingRecorder(model.layout, model.mode_names)
    t0 = time.perf_counter()
    for k in range(steps):
        rec.add(k / args.rate, trs[k % len(trs)]._replace(start=k == 0))
    t_fwd = time.perf_counter() - t0
    after_record = rss_mb()
    M = len(model.mode_names)
    t, x, P, a = np.empty(steps), np.empty((steps, 4)), np.empty((steps, 4, 4)), np.empty((steps, M))
    t0 = time.perf_counter()
    for i, (ti, xi, Pi, ai) in zip(range(steps - 1, -1, -1), rec.iter_smoothed(), strict=True):
        t[i], x[i], P[i], a[i] = ti, xi[:4], Pi[:4, :4], ai
    t_bwd = time.perf_counter() - t0
    print(f"{args.model} / {args.method}: {steps} steps ({args.hours:g} h at {args.rate:g} Hz), "
          f"{rec.nbytes / steps:.0f} bytes stored per step ({rec.nbytes / 2**20:.0f} MB), "
          f"mean pairs per step {np.mean([tr.src.size for tr in trs]):.1f}, "
          f"modes per step {np.mean([tr.modes.size for tr in trs]):.1f}")
    print(f"peak RSS: {base:.0f} MB before recording, {after_record:.0f} MB after, {rss_mb():.0f} MB after "
          f"the backward pass (recording {t_fwd:.0f} s, backward pass {t_bwd:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
