"""Speed of one hybrid step of the core, every method, all modes active, against a naive loop.

    python benchmarks/core_step.py                        # the full table (a few minutes)
    python benchmarks/core_step.py --particles 100,300 --steps 20 --no-numpy
    python benchmarks/core_step.py --profile 300          # cProfile of the ASR-UPF-300 step

One step = transitions (guards), candidates, SR-UKF time update, measurement rows, NIS / gate,
VB noise update, SR-UKF measurement update, weights, selection, mixture moments; with every
measurement row at every step (GNSS fix with height, baro, track, turn rate: the worst case)
at 10 Hz, on the default 9-state base-turn model (n, e, d, psi, omega, 3 velocity biases, baro
bias) made *all active*: every mode switches to every other with a constant probability per
step (guards with b = 0, so ``asr_upf`` weighs all N x M candidates of its N mode histories
every step and thins them by their prior weights to ``rbpf.PRESELECT`` x N, which it updates),
and the IMM's rates likewise connect every pair of modes.

Columns: ``filters``, the SR-UKFs updated per step (min(N x M, PRESELECT x N) for asr_upf, M
for the Gaussian methods); median and minimum ms per step over ``--steps`` timed steps (after the
particle set has grown to its budget), for the compiled kernels (the default) and the numpy
reference (``SHEPF_KERNELS=numpy``), and a naive reference: one FilterPy
``UnscentedKalmanFilter`` per filter updated (the ``filters`` column) stepped in a Python loop with
the core's own process and measurement functions per sigma point (predict + update only: no
transitions, weights or selection, so its time is a lower bound). The naive loop is timed on
at most ``--naive-filters`` filters and scaled linearly to the count (it is a plain loop).
Ratio = naive / compiled (medians). The first-tick line comes from a fresh interpreter: the
import (kernels compiled or loaded from numba's cache), the first steps of an ASR-UPF-300, and
the same steps of an identical second estimator in the same (now warm) process.

Everything runs pinned to one CPU with one BLAS thread (set before numpy is imported); the
machine is shared, so compare ratios measured in one run.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
             "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import cProfile  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import pstats  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import yaml  # noqa: E402

DT = 0.1  # s
SWITCH_P = 0.01  # per step, every mode to every other (guards with a = SWITCH_P, b = 0)
RATE = 0.05  # 1/s, the IMM's rate between every pair of modes
TARGET_MS = 2.0


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--particles", default="100,300,1000,3000",
                   help="ASR-UPF budgets (default 100,300,1000,3000)")
    p.add_argument("--steps", type=int, default=30, help="timed steps per row (default 30)")
    p.add_argument("--naive-filters", type=int, default=200,
                   help="filters the naive loop is timed on (default 200)")
    p.add_argument("--naive-steps", type=int, default=2, help="timed steps of the naive loop (default 2)")
    p.add_argument("--no-numpy", action="store_true", help="skip the numpy-reference column")
    p.add_argument("--no-naive", action="store_true", help="skip the naive FilterPy loop")
    p.add_argument("--profile", type=int, default=0, metavar="N", help="only profile ASR-UPF-N (kernels)")
    p.add_argument("--first-tick-child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    args.particles = [int(v) for v in args.particles.split(",") if v]
    if args.steps < 3 or any(n < 2 for n in args.particles):
        p.error("--steps must be >= 3 and every particle count >= 2")
    return args


def pin_to_one_core() -> str:
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"pinned to CPU {cpu}"
    except (AttributeError, OSError):
        return "not pinned"


def all_active_model():
    """The packaged base-turn model with every mode switching to every other (module docstring)."""
    from shepf_ros.core.model_file import default_model_path, parse_model

    doc = yaml.safe_load(default_model_path().read_text())
    names = [m["name"] for m in doc["modes"]]
    doc["transitions"] = [{"from": a, "to": b, "L": [[0, 0, 1, 0]], "mu": [0.0], "Sigma": [[1.0]],
                           "a": SWITCH_P, "b": 0.0} for a in names for b in names if a != b]
    doc["imm_rates"] = {a: {b: RATE for b in names if b != a} for a in names}
    doc.pop("unused_modes", None)
    doc.pop("terminal_modes", None)
    return parse_model(doc)


def flight(model, steps, seed=0):
    """A descending right turn 40 km out: (u (6,), Measurement with every row) at 10 Hz."""
    from shepf_ros.core.geodesy import ned_to_geodetic
    from shepf_ros.core.types import Measurement

    rng = np.random.default_rng(seed)
    x = np.array([25e3, -31e3, -1800.0, math.radians(107.0)])
    out = []
    for _ in range(steps):
        V, w = 120.0, math.radians(1.5)
        v = np.array([V * math.cos(x[3]), V * math.sin(x[3]), 5.0])
        a = np.array([-V * w * math.sin(x[3]), V * w * math.cos(x[3]), 0.0])
        x = x + DT * np.array([v[0], v[1], v[2], w])
        p = x[:3] + rng.normal(0.0, 1.0, 3)
        lat, lon, h = (float(c) for c in ned_to_geodetic(p[0], p[1], p[2], model.datum))
        y = (Measurement.fix(lat, lon, h).merge(Measurement.baro(h + 30.0 + rng.normal()))
             .merge(Measurement.track(v + rng.normal(0, 0.1, 3))).merge(Measurement.imu(a)))
        out.append((np.concatenate([v, a]), y))
    return out


def start(est, data):
    u, y = data[0]
    est.initialize_from_fix(0.0, y, u)


def grow(est, data, budget):
    """Steps until the particle set has reached its budget; returns the next step index."""
    k = 1
    while k < len(data) - 1:
        est.step(k * DT, data[k - 1][0], data[k][1])
        k += 1
        if est.cfg.particles is None or est.state.bank.x.shape[0] >= budget:
            break
    return k


def time_steps(model, method, N, data, steps, backend):
    from shepf_ros.core import kernels
    from shepf_ros.core.estimators import make_estimator
    from shepf_ros.core.rbpf import PRESELECT

    with kernels.using(backend):
        est = make_estimator(model, method, particles=max(N, 2), seed=1)
        start(est, data)
        k0 = grow(est, data, N)
        times, cands = [], []
        M = len(model.modes)
        for k in range(k0, k0 + steps):
            n_prev = est.state.bank.x.shape[0]
            t0 = time.perf_counter()
            est.step(k * DT, data[k - 1][0], data[k][1])
            times.append(time.perf_counter() - t0)
            updated = M if est.cfg.particles is None else min(n_prev * M, PRESELECT * N)  # SR-UKFs updated
            cands.append(updated)
    t = np.array(times) * 1e3
    return float(np.median(t)), float(t.min()), float(np.mean(cands))


# ------------------------------------------------------------------ naive reference
def naive_bank(model, count, seed=3):
    """``count`` FilterPy UKFs cycling through the modes, with the core's per-point functions."""
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    from shepf_ros.core.dynamics import propagate

    layout, n = model.layout, model.layout.dim
    rng = np.random.default_rng(seed)
    x0 = np.zeros(n)
    x0[:4] = 25e3, -31e3, -1800.0, math.radians(107.0)
    filters = []
    for i in range(count):
        q = i % len(model.modes)
        kind = model.kinds[q:q + 1]

        def fx(s, dt, u=None, A=None, kind=kind):
            return propagate(s[None], u, dt, A, layout, kind)[0]

        fs = model.filter_defaults
        pts = MerweScaledSigmaPoints(n, fs.alpha, fs.beta, fs.kappa)
        f = UnscentedKalmanFilter(n, 6, DT, lambda s: s[:6], fx, pts, residual_x=layout.residual,
                                  x_mean_fn=lambda S, W: layout.mean(S, W, 0))
        f.x = x0 + rng.normal(0, 1, n) * np.sqrt(model.P0)
        f.P = np.diag(model.P0)
        f.Q = np.diag(np.full(n, 1e-4))
        f.R = np.diag([9.0, 9.0, 25.0, 4.0, 1e-6, 1e-7])
        filters.append(f)
    return filters


def time_naive(model, data, count, steps):
    """ms per step of ``count`` FilterPy UKFs (predict + update with every row)."""
    from shepf_ros.core.estimators import make_estimator, step_context
    from shepf_ros.core.observation import Observer

    obs = Observer(model.datum, model.projection, model.layout)
    est = make_estimator(model, "sr_ukf")
    start(est, data)
    filters = naive_bank(model, count)
    times = []
    for k in range(1, steps + 2):
        u, y = data[k - 1][0], data[k][1]
        ctx = step_context(model, obs, est.state, u, DT)
        rows = obs.rows(y, ctx.A_end, u[:3])
        z = obs.value(y, rows)

        def hx(s, y=y, rows=rows, ctx=ctx, u=u):
            return obs.predict(s[None], y, rows, ctx.A_end, u[:3])[0]

        t0 = time.perf_counter()
        for f in filters:
            f.predict(u=u, A=ctx.A_mid)
            f.update(z, hx=hx)
        if k > 1:  # the first step warms up
            times.append(time.perf_counter() - t0)
        est.step(k * DT, u, y)
    return 1e3 * float(np.median(times))


# ------------------------------------------------------------------ first tick
def first_tick_child() -> int:
    """In a fresh interpreter: import, then the first steps of an estimator, then the same steps
    of an identical second estimator (the same work in a warm process)."""
    t0 = time.perf_counter()
    from shepf_ros.core import kernels
    from shepf_ros.core.estimators import make_estimator
    t_import = time.perf_counter() - t0
    model = all_active_model()
    data = flight(model, 12)
    runs = []
    for _ in range(2):
        est = make_estimator(model, "asr_upf", particles=300, seed=1)
        start(est, data)
        times = []
        for k in range(1, 8):
            t1 = time.perf_counter()
            est.step(k * DT, data[k - 1][0], data[k][1])
            times.append(1e3 * (time.perf_counter() - t1))
        runs.append(times)
    print(json.dumps({"import_s": t_import, "compile_s": kernels.COMPILE_SECONDS,
                      "backend": kernels.backend(), "fresh_ms": runs[0], "warm_ms": runs[1]}))
    return 0


def first_tick():
    out = subprocess.run([sys.executable, __file__, "--first-tick-child"], capture_output=True, text=True,
                         check=True, env=dict(os.environ))
    return json.loads(out.stdout.strip().splitlines()[-1])


def profile(model, N):
    from shepf_ros.core.estimators import make_estimator

    data = flight(model, 80)
    est = make_estimator(model, "asr_upf", particles=N, seed=1)
    start(est, data)
    k0 = grow(est, data, N)
    prof = cProfile.Profile()
    prof.enable()
    for k in range(k0, min(k0 + 30, len(data))):
        est.step(k * DT, data[k - 1][0], data[k][1])
    prof.disable()
    pstats.Stats(prof).sort_stats("tottime").print_stats(25)


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.first_tick_child:
        return first_tick_child()
    pinned = pin_to_one_core()
    import numba

    from shepf_ros.core import kernels

    model = all_active_model()
    M, n = len(model.modes), model.layout.dim
    if args.profile:
        profile(model, args.profile)
        return 0
    data = flight(model, 60 + args.steps + max(args.particles) // 50)
    print(f"core step: model {model.name} (all modes active), state dim {n}, {M} modes, every row every "
          f"step, "
          f"dt {DT} s")
    print(f"numpy {np.__version__}, numba {numba.__version__}, kernels: {kernels.backend()}, one BLAS "
          f"thread, "
          f"{pinned}, python {sys.version.split()[0]}")
    rows = [("sr_ukf", 0), ("asr_ukf", 0), ("imm_ukf", 0)] + [("asr_upf", N) for N in args.particles]
    naive_per_filter = None
    if not args.no_naive:
        print(f"timing the naive loop on {args.naive_filters} FilterPy UKFs ...", file=sys.stderr, flush=True)
        naive_per_filter = time_naive(model, data, args.naive_filters, args.naive_steps) / args.naive_filters
    hdr = (f"{'method':<8} {'N':>5} {'filters':>8} {'kernels med':>11} {'min':>7} {'numpy med':>10} "
           f"{'min':>7} {'naive ms':>10} {'naive/kern':>10} {'numpy/kern':>10}")
    print()
    print(hdr)
    for method, N in rows:
        print(f"  {method} {N or ''} ...", file=sys.stderr, flush=True)
        med, best, cands = time_steps(model, method, N, data, args.steps, "numba")
        nmed = nbest = math.nan
        if not args.no_numpy:
            n_steps = max(3, args.steps // 3) if N >= 1000 else args.steps
            nmed, nbest, _ = time_steps(model, method, N, data, n_steps, "numpy")
        filters = cands
        naive = naive_per_filter * (N * M if method == "asr_upf" else M) if naive_per_filter else math.nan
        print(f"{method:<8} {N or '-':>5} {filters:>8.0f} {med:>11.2f} {best:>7.2f} {nmed:>10.2f} "
              f"{nbest:>7.2f} "
              f"{naive:>10.1f} {naive / med:>10.0f} {nmed / med:>10.1f}", flush=True)
    if naive_per_filter:
        print(f"naive: {1e3 * naive_per_filter:.0f} us per FilterPy UKF step (timed on {args.naive_filters} "
              f"filters x {args.naive_steps} steps, scaled to the filter count)")
    print(f"target: ASR-UPF 300 x {M} median <= {TARGET_MS} ms, >= 100x the naive loop")
    ft = first_tick()
    fresh, warm = ft["fresh_ms"], ft["warm_ms"]
    print(f"first tick (fresh interpreter, ASR-UPF-300, kernels {ft['backend']}): import "
          f"{ft['import_s']:.2f} s (kernels compiled / loaded {ft['compile_s']:.2f} s); steps 1-7 of the "
          f"first estimator {' '.join(f'{t:.2f}' for t in fresh)} ms, of an identical second one "
          f"{' '.join(f'{t:.2f}' for t in warm)} ms")
    print(f"load average (1 min) {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
