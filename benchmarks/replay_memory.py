"""Replay memory and speed against the flight's length (issue 11: streaming replay, flat memory).

    python benchmarks/replay_memory.py [--work DIR] [--method asr_upf] [--particles 300]
                                       [--lengths 600,7200] [--no-plot]

Simulates a base-turn flight per length (``shepf_ros.sim``: the default flight, 706 s, cut at
600 s for 10 minutes; longer flights lengthen the level leg after the turn,
``SimConfig.level_duration_s``, so 2 hours is 7,200 s of level flight at 100 m/s over a curved
earth), records it as a rosbag2 with ``record.write_rosbag`` (the demo bag's writer: inputs at
the simulator's rates, truth at 10 Hz, ``simulation.yaml`` beside it), and replays each in its
own ``shepf-replay`` process (the plot included unless ``--no-plot``). Printed, one table: the
recording's length, messages, estimates, the replay's peak RSS (``os.wait4`` of that process:
``ru_maxrss``), wall time, and speed (x real time, the summary's ``speedup``: the replay loop
alone, without the interpreter's start-up). Target: the 2-hour peak RSS within 10 MB of the
10-minute one.

Each bag is made in a child process too: a child's ``ru_maxrss`` counts the pages it shared
with its parent at the fork, so the parent stays small (no numpy, no simulator).

Bags are kept in ``--work`` (default a ``replay_memory`` directory in the system's temporary
directory) and reused by later runs with the same length and seed.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DEFAULT_LEVEL_S = 72.0  # SimConfig's level leg [s]; the default flight lasts 705.9 s


def bag_path(work: Path, length_s: float, seed: int) -> Path:
    return work / f"flight_{int(length_s)}s_seed{seed}"


def make_bag(work: Path, length_s: float, seed: int) -> Path:
    """A simulated flight of ``length_s`` seconds as a rosbag2 (cached in ``work``), in a child."""
    bag = bag_path(work, length_s, seed)
    if not (bag / "metadata.yaml").exists():
        subprocess.run([sys.executable, __file__, "--make-bag", str(length_s), "--seed", str(seed),
                        "--work", str(work)], check=True)
    return bag


def _make_bag(work: Path, length_s: float, seed: int) -> None:
    import yaml

    from shepf_ros.sim import record
    from shepf_ros.sim.simulator import SimConfig, simulate_flight

    bag = bag_path(work, length_s, seed)
    base = 705.9  # the default flight's length [s]
    level = DEFAULT_LEVEL_S + max(0.0, length_s - base)
    config = SimConfig(level_duration_s=level)
    flight = simulate_flight(config, seed=seed)
    duration = length_s if length_s < flight.t[-1] else None
    record.write_rosbag(flight, bag, duration_s=duration)
    d = flight.datum
    info = {"generator": "benchmarks/replay_memory.py", "seed": seed, "duration_s": duration,
            "level_duration_s": config.level_duration_s,
            "datum": {"lat_deg": d.lat_deg, "lon_deg": d.lon_deg, "h_m": d.h_m}}
    (bag / "simulation.yaml").write_text(yaml.safe_dump(info, sort_keys=False))


def replay(bag: Path, out: Path, extra: list[str]) -> dict:
    """One ``shepf-replay`` process: its summary plus peak RSS [MB] and wall time [s]."""
    cmd = [sys.executable, "-m", "shepf_ros.io.replay", str(bag), "--out", str(out), "--force",
           "--no-progress", "--model", "base_turn", *extra]
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as log:  # a file, not a pipe: the child never blocks on it
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, text=True)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        log.seek(0)
        stdout, stderr = log.read(), ""
    if proc.returncode != 0:
        raise SystemExit(f"replay of {bag} failed ({proc.returncode}):\n{stdout}\n{stderr}")
    summary = json.loads((out / "summary.json").read_text())
    summary["peak_rss_mb"] = usage.ru_maxrss / 1024.0  # Linux: kB
    summary["process_wall_s"] = wall
    return summary


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "replay_memory")
    p.add_argument("--lengths", default="600,7200", help="flight lengths [s], comma-separated")
    p.add_argument("--method", default="asr_upf")
    p.add_argument("--particles", type=int, default=300)
    p.add_argument("--seed", type=int, default=0, help="simulator seed")
    p.add_argument("--no-plot", action="store_true", help="replay without track.png")
    p.add_argument("--make-bag", type=float, default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)
    if args.make_bag is not None:
        _make_bag(args.work, args.make_bag, args.seed)
        return 0
    extra = ["--method", args.method, "--particles", str(args.particles)]
    extra += ["--no-plot"] if args.no_plot else []
    rows = []
    for length in (float(v) for v in args.lengths.split(",")):
        t0 = time.perf_counter()
        bag = make_bag(args.work, length, args.seed)
        made = time.perf_counter() - t0
        s = replay(bag, args.work / f"out_{int(length)}s", extra)
        rows.append((length, s, made))
        print(f"  {length:.0f} s: bag {made:.0f} s, replay {s['process_wall_s']:.0f} s, "
              f"peak RSS {s['peak_rss_mb']:.1f} MB", file=sys.stderr, flush=True)
    method = f"{args.method} ({args.particles} particles)" if args.method == "asr_upf" else args.method
    print(f"replay memory: {method}, model base_turn, plot {'off' if args.no_plot else 'on'}")
    print(f"{'flight':>10} {'inputs':>9} {'estimates':>9} {'peak RSS MB':>12} {'wall s':>7} "
          f"{'x real time':>12}")
    for length, s, _ in rows:
        msgs = sum(s["messages_read"].values())
        print(f"{length / 60:>8.0f} m {msgs:>9d} {s['estimates']:>9d} {s['peak_rss_mb']:>12.1f} "
              f"{s['process_wall_s']:>7.1f} {s['speedup']:>12.1f}")
    if len(rows) >= 2:
        d = rows[-1][1]["peak_rss_mb"] - rows[0][1]["peak_rss_mb"]
        print(f"peak RSS {rows[-1][0] / 60:.0f} min - {rows[0][0] / 60:.0f} min: {d:+.1f} MB "
              f"(target: within 10 MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
