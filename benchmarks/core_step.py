"""Speed of one hybrid ASR-UPF step: the batched core against a naive per-particle loop.

    python benchmarks/core_step.py                     # 300 particles x 4 modes, full table
    python benchmarks/core_step.py --particles 100 --naive-steps 1
    python benchmarks/core_step.py --no-naive --profile-top 25

One step = transitions, mixing, SR-UKF time update, adaptive R, measurement update, adaptive
Q, importance sampling and weights, resampling when due, mode estimates and fusion, for M = 4
modes x N particles with a GNSS fix at every step (the worst case) and ALL modes active:

* ``const rates``: the base-turn model with every mode connected to every other by a constant
  rate (0.05 /s) and ``constant_transitions``, so every mode keeps a probability;
* ``guards``: the base-turn model's state-dependent guards (eq. 16-17), with the mode
  probabilities reset to uniform before each step (the guards alone would leave m2 idle).

The naive reference is what the batching replaces: one FilterPy ``UnscentedKalmanFilter`` per
particle per mode (M x N of them), each doing predict + update with a per-point process model
and the core's measurement model; it does not even include mixing, weights or resampling, so
the ratio is a lower bound. Everything runs in one process pinned to one core with one BLAS
thread (set before numpy is imported). Times are wall-clock medians (and minima) over the timed steps.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import copy  # noqa: E402
import cProfile  # noqa: E402
import io  # noqa: E402
import math  # noqa: E402
import pstats  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import yaml  # noqa: E402
from shepf_ros.core.hybrid import FilterConfig, HybridFilter  # noqa: E402
from shepf_ros.core.measurement import MeasurementModel  # noqa: E402
from shepf_ros.core.process import derived_inputs, state_residual, weighted_state_mean  # noqa: E402

from shepf_ros.core.model_file import default_model_path, parse_model  # noqa: E402
from shepf_ros.core.types import Measurement  # noqa: E402

DT = 0.1  # s
TARGET_MS = 2.0  # the product's target per step
RATE = 0.05  # 1/s between every pair of modes in the "const rates" variant


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="Prints a table (ms per step, ratio) and a cProfile summary.")
    p.add_argument("--particles", type=int, default=300, help="particles per mode (default 300)")
    p.add_argument("--steps", type=int, default=200, help="timed steps of the batched core (default 200)")
    p.add_argument("--warmup", type=int, default=10, help="untimed steps before timing (default 10)")
    p.add_argument("--naive-steps", type=int, default=3, help="timed steps of the naive loop (default 3)")
    p.add_argument("--no-naive", action="store_true", help="skip the naive FilterPy loop")
    p.add_argument("--profile-top", type=int, default=15, help="functions listed in the profile (default 15)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    args = p.parse_args(argv)
    for name in ("particles", "steps", "naive_steps"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.warmup < 0 or args.profile_top < 1:
        p.error("--warmup must be >= 0 and --profile-top >= 1")
    return args


def pin_to_one_core() -> str:
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"pinned to CPU {cpu}"
    except (AttributeError, OSError):
        return "not pinned (no sched_setaffinity)"


def models():
    """(base-turn model, the same with constant rates between all modes)."""
    doc = yaml.safe_load(default_model_path().read_text())
    base = parse_model(doc)
    full = copy.deepcopy(doc)
    names = [m["name"] for m in doc["modes"]]
    full["imm_rates"] = {a: {b: RATE for b in names if b != a} for a in names}
    return base, parse_model(full)


def flight(model, steps, seed):
    """A descending right turn near the IAF: list of (u (6,), Measurement) at 10 Hz."""
    rng = np.random.default_rng(seed)
    meas = MeasurementModel(model.datum, model.projection)
    x = np.array([0.0, 0.0, -3632.5, math.radians(107.0)])
    out = []
    for _ in range(steps):
        V, w = 120.0, math.radians(1.5)
        u = np.array([V * math.cos(x[3]), V * math.sin(x[3]), 5.0,
                      -V * w * math.sin(x[3]), V * w * math.cos(x[3]), 0.0])
        x = x + DT * np.array([u[0], u[1], u[2], w])
        lat, lon, h = meas.geodetic(x + np.append(rng.normal(0.0, 1.0, 3), 0.0))
        out.append((u, Measurement.fix(float(lat), float(lon), float(h))))
    return out


def start_state(model):
    return np.array([0.0, 0.0, -3632.5, math.radians(107.0)]), np.diag(model.P0)


def make_filter(model, N, seed, constant):
    cfg = FilterConfig(particles=N, adaptive=True, sampling=True, constant_transitions=constant,
                       forgetting_factor=model.forgetting_factor, resample_threshold=model.resample_threshold,
                       resampling=model.resampling)
    meas = MeasurementModel(model.datum, model.projection)
    hf = HybridFilter(model, meas, cfg, np.random.default_rng(seed))
    hf.initialize(*start_state(model))
    return hf


def time_core(model, N, data, warmup, constant, reset_uniform):
    """Median / mean ms per step of the batched core and the fraction of steps with all modes active."""
    hf = make_filter(model, N, 1, constant)
    M = len(model.modes)
    times, all_active = [], 0
    for k, (u, y) in enumerate(data):
        if reset_uniform:
            hf.alpha[:] = 1.0 / M
            hf.was_active[:] = True
        t0 = time.perf_counter()
        hf.step(u, DT, y, None)
        dt = time.perf_counter() - t0
        if k >= warmup:
            times.append(dt)
            all_active += bool(hf.was_active.all())
    times = np.array(times) * 1e3
    return float(np.median(times)), float(times.min()), all_active / len(times)


def profile_core(model, N, data, top):
    hf = make_filter(model, N, 2, True)
    for u, y in data[:5]:
        hf.step(u, DT, y, None)
    prof = cProfile.Profile()
    prof.enable()
    for u, y in data[5:]:
        hf.step(u, DT, y, None)
    prof.disable()
    out = io.StringIO()
    stats = pstats.Stats(prof, stream=out)
    stats.sort_stats("tottime").print_stats(top)
    text = out.getvalue()
    total = sum(v[2] for v in stats.stats.values())  # total internal time [s]
    names = {k: f"{os.path.basename(k[0])}:{k[2]}" for k in stats.stats}
    by_func = sorted(((v[2], names[k]) for k, v in stats.stats.items()), reverse=True)
    phases = {names[k]: v[3] for k, v in stats.stats.items() if names[k] in PHASES}  # cumulative [s]
    return text, total, by_func[:top], phases


PHASES = ("transitions.py:constant_rate_matrix", "transitions.py:guard_matrix", "hybrid.py:_mix",
          "hybrid.py:_time_update", "hybrid.py:_measurement_update", "hybrid.py:_maybe_resample",
          "hybrid.py:_mode_estimates", "hybrid.py:_fuse")


# ------------------------------------------------------------------ naive reference
def naive_bank(model, N, seed):
    """M x N FilterPy UKFs (one per particle per mode) with per-point process / measurement."""
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    meas = MeasurementModel(model.datum, model.projection)
    x0, P0 = start_state(model)
    rng = np.random.default_rng(seed)
    bank = []
    for mode in model.modes:
        turning, descending = mode.lateral == "turning", mode.vertical == "descent"

        def fx(s, dt, u, turning=turning, descending=descending):
            V, a_t, w = derived_inputs(u)
            step = V * dt + 0.5 * a_t * dt * dt
            head = s[3] + (0.5 * w * dt if turning else 0.0)
            return np.array([s[0] + step * math.cos(head), s[1] + step * math.sin(head),
                             s[2] + ((u[2] * dt + 0.5 * u[5] * dt * dt) if descending else 0.0),
                             (s[3] + (w * dt if turning else 0.0)) % (2 * math.pi)])

        def hx(s, y):
            return meas.metric(s, y)

        for _ in range(N):
            pts = MerweScaledSigmaPoints(4, model.alpha, model.beta, model.kappa)
            ukf = UnscentedKalmanFilter(4, 3, DT, hx, fx, pts, residual_x=state_residual,
                                        x_mean_fn=lambda S, W: weighted_state_mean(S, W, axis=0))
            ukf.x = x0 + rng.multivariate_normal(np.zeros(4), P0)
            ukf.P = P0.copy()
            ukf.Q = np.diag(model.Q0)
            ukf.R = np.diag(model.R0[:3])
            bank.append(ukf)
    return bank, meas


def time_naive(model, N, data, steps):
    bank, meas = naive_bank(model, N, 3)
    times = []
    for k, (u, y) in enumerate(data[: steps + 1]):
        t0 = time.perf_counter()
        z = meas.metric_value(y)
        for ukf in bank:
            ukf.predict(u=u)
            ukf.update(z, y=y)
        dt = time.perf_counter() - t0
        if k >= 1:  # the first step warms up
            times.append(dt)
            print(f"  naive step {k}/{steps}: {dt * 1e3:.0f} ms", file=sys.stderr, flush=True)
    times = np.array(times) * 1e3
    return float(np.median(times)), float(times.min())


def main(argv=None) -> int:
    args = parse_args(argv)
    pinned = pin_to_one_core()
    base, full = models()
    M, N = len(full.modes), args.particles
    data = flight(full, args.warmup + args.steps, args.seed)
    print(f"core step benchmark: {M} modes x {N} particles, GNSS fix every step, dt = {DT} s")
    print(f"numpy {np.__version__}, BLAS threads = 1, {pinned}, python {sys.version.split()[0]}")
    print("timing the batched core ...", file=sys.stderr, flush=True)
    rows = []
    med, best, act = time_core(full, N, data, args.warmup, constant=True, reset_uniform=False)
    rows.append((f"batched HybridFilter, const rates ({act:.0%} steps all {M} active)", med, best))
    med, best, act = time_core(base, N, data, args.warmup, constant=False, reset_uniform=True)
    rows.append((f"batched HybridFilter, guards ({act:.0%} steps all {M} active)", med, best))
    if not args.no_naive:
        print(f"timing the naive loop ({M * N} FilterPy UKFs) ...", file=sys.stderr, flush=True)
        med, best = time_naive(full, N, data, args.naive_steps)
        rows.append((f"naive loop: {M * N} FilterPy UKFs, predict+update", med, best))
    ref_med, ref = rows[0][1], rows[0][2]
    width = max(len(r[0]) for r in rows) + 2
    print(f"load average (1 min) {os.getloadavg()[0]:.1f}: the minimum is the least disturbed step")
    print()
    print(f"{'implementation':<{width}}{'median ms/step':>16}{'min ms/step':>13}{'ratio (min)':>13}")
    for name, med, best in rows:
        print(f"{name:<{width}}{med:>16.2f}{best:>13.2f}{best / ref:>13.1f}")
    print(f"{'target (product)':<{width}}{TARGET_MS:>16.2f}{TARGET_MS:>13.2f}{TARGET_MS / ref:>13.2f}")
    print(f"\nbatched core (const rates) vs target: {ref_med / TARGET_MS:.1f}x (median), "
          f"{ref / TARGET_MS:.1f}x (min) the {TARGET_MS} ms budget")

    print(f"\nprofile of {len(data) - 5} batched steps (const rates), top {args.profile_top} by own time:")
    n_prof = len(data) - 5
    text, total, top, phases = profile_core(full, N, data, args.profile_top)
    for own, name in top:
        print(f"  {100 * own / total:5.1f} %  {own / n_prof * 1e3:7.3f} ms/step  {name}")
    print("\nphases of the hybrid step (cumulative, under the profiler):")
    for name in PHASES:
        if name in phases:
            cum = phases[name]
            print(f"  {100 * cum / total:5.1f} %  {cum / n_prof * 1e3:7.3f} ms/step  {name}")
    if os.environ.get("CORE_STEP_FULL_PROFILE"):
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
