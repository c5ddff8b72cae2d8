"""Live ADS-B benchmark: the tracker's live loop (``shepf_ros/io/adsb/live.py``, the node's)
on a real flight replayed as a Beast stream over TCP loopback, and its load limit.

    .venv/bin/python benchmarks/adsb_live.py [--rate 10] [--load-aircraft 1000 --load-seconds 2]

1. The shared 40-minute flight (``shared/realdata/adsb_raw``, 25,374 frames of AFR34ZG from the
   gate at CDG through the climb) is sent by a loopback Beast server (127.0.0.1 only) at
   ``--rate`` times real time, its 12 MHz counter from the recorded reception times; every 5th
   decoded position (and its duplicates) is held out, not sent. The receiver (its position:
   the airport reference point; surface positions need one) reads it with ``TcpSource``
   (``clock_resync_s`` 0: a faster-than-real-time counter) and ``LiveFeed`` cycles every
   0.1 s as the node does. Printed: what became of every position the decoder resolved (used,
   or rejected and why); the held-out positions' horizontal error [m], predicted from the
   estimates linearly interpolated at their stamps, against the straight line between the
   neighbouring sent positions (both printed, whichever wins); the share of the climb
   (vertical rate > 300 ft/min in the velocity messages) whose MAP mode (the last estimate at
   or before) is a climbing one; the latency from a fix frame's arrival on the socket to its
   pose message (built as the node publishes it, DDS not included), median and p99.
2. The same frames offline (``--skip-offline``: not), straight into ``AdsbTracker(smooth=True)``
   as ``shepf-adsb --smooth`` runs them: the held-out error of the filter's estimates and of
   each track smoothed at its end, against the line.
3. Load: ``--load-aircraft`` synthetic aircraft (``test/adsb_synthetic.py``: straight flights,
   2 positions/s and 2 velocities/s each) for ``--load-seconds`` of reception time through
   the tracker as fast as possible on this one process: CPU seconds per second of traffic
   (live needs <= 1), for the decoder alone and for decoder + filters, and the number of
   aircraft one core keeps up with at the measured cost.
"""
from __future__ import annotations

import argparse
import collections
import gzip
import json
import math
import socket
import sys
import threading
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))

from adsb_synthetic import straight_flight  # noqa: E402

from shepf_ros.core.geodesy import Datum, model_ned_to_geodetic  # noqa: E402
from shepf_ros.core.methods import METHODS  # noqa: E402
from shepf_ros.io import messages  # noqa: E402
from shepf_ros.io.adsb.beast import COUNTER_HZ, encode  # noqa: E402
from shepf_ros.io.adsb.frames import Frame  # noqa: E402
from shepf_ros.io.adsb.live import LiveFeed  # noqa: E402
from shepf_ros.io.adsb.params import AdsbParams  # noqa: E402
from shepf_ros.io.adsb.positions import distance_m  # noqa: E402
from shepf_ros.io.adsb.tcp import TcpSource  # noqa: E402
from shepf_ros.io.adsb.tracker import AdsbTracker  # noqa: E402
from shepf_ros.io.replay.smoothing import smoothed_track  # noqa: E402

CDG = (49.0097, 2.5479, 119.0)  # airport reference point (lat, lon [deg], elevation [m])
FLIGHT = "adsb_raw/afr_cdg_tls_first40min.jsonl.gz"
HOLD_OUT_EVERY = 5
CLIMB_FPM = 300.0
LOCAL_FIT_S = 3.0  # [s] half window of the local quadratic through the positions


def _recording() -> Path:
    for parent in ROOT.parents:
        if (parent / "shared" / "realdata" / FLIGHT).is_file():
            return parent / "shared" / "realdata" / FLIGHT
    raise SystemExit(f"adsb_live: the shared recording {FLIGHT} is not beside the repository")


# ------------------------------------------------------------------------------- sender
def hold_out(rows: list[dict]) -> tuple[list[dict], list[dict], list[dict]]:
    """``(rows to send, their positions, held-out positions)``: every 5th decoded position (and
    its duplicates within 0.1 s) held out."""
    send, sent_positions, held_out = [], [], []
    k_pos, held = 0, (None, -math.inf)
    for row in rows:
        if "latitude" in row:
            if row["frame"] == held[0] and row["timestamp"] - held[1] < 0.1:
                continue  # a duplicate of a held-out frame
            k_pos += 1
            if k_pos % HOLD_OUT_EVERY == 0:
                held_out.append(row)
                held = (row["frame"], row["timestamp"])
                continue
            sent_positions.append(row)
        send.append(row)
    return send, sent_positions, held_out


class BeastSender:
    """Loopback Beast server sending the recording at ``rate``x, holding out every 5th position."""

    def __init__(self, rows: list[dict], rate: float):
        self.rows, self.rate = rows, rate
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.send, self.sent_positions, self.held_out = hold_out(rows)
        self.done = threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        conn, _ = self.server.accept()
        t0, wall0 = self.rows[0]["timestamp"], time.monotonic()
        with conn:
            for row in self.send:
                ts = row["timestamp"]
                wait = wall0 + (ts - t0) / self.rate - time.monotonic() if self.rate > 0 else 0.0
                if wait > 0:
                    time.sleep(wait)
                conn.sendall(encode(bytes.fromhex(row["frame"]), int(round((ts - t0 + 1.0) * COUNTER_HZ))))
            self.done.set()
            time.sleep(2.0)  # let the reader take the tail before the connection closes
        self.server.close()


# ----------------------------------------------------------------------------- the flight
def run_flight(rate: float, particles: int, start_s: float = 0.0, seconds: float = math.inf) -> dict:
    """The flight's frames from ``start_s`` for ``seconds`` [s] through the live loop."""
    with gzip.open(_recording(), "rt") as f:
        rows = [json.loads(line) for line in f]
    t0 = rows[0]["timestamp"] + start_s
    rows = [r for r in rows if t0 <= r["timestamp"] < t0 + seconds]
    sender = BeastSender(rows, rate)
    params = AdsbParams(receiver=list(CDG), clock_resync_s=0.0, particles=particles)
    tracker = AdsbTracker(params)
    stop = threading.Event()
    said: list[str] = []
    source = TcpSource("127.0.0.1", sender.port, "beast", log=said.append, stop=stop, clock_resync_s=0.0)
    feed = LiveFeed(tracker, source, 1.0, said.append, stop)
    types = messages.MessageTypes.ros()
    estimates, latencies = [], []
    wall0, cpu0 = time.monotonic(), time.process_time()
    feed.start()
    offset = None  # receiver stamp - file time [s]: the counter's anchor on the one connection
    while not (source.disconnects and not feed.inbox):  # the sender closes after the last frame
        cycle_start = time.monotonic()
        if offset is None and source.clock.utc_of_zero is not None:
            offset = source.clock.utc_of_zero - (rows[0]["timestamp"] - 1.0)
        for item in feed.cycle(0.1):
            messages.pose_msg(item.estimate, types, params.frame_id)
            messages.mode_probabilities_msg(item.estimate, types)
            latency = feed.delivered(item)
            if latency is not None:
                latencies.append(latency)
            estimates.append(item)
        time.sleep(max(0.0, 0.1 - (time.monotonic() - cycle_start)))
    estimates += tracker.finish()
    wall, cpu = time.monotonic() - wall0, time.process_time() - cpu0
    feed.close()
    return {"rows": rows, "sender": sender, "tracker": tracker, "estimates": estimates, "offset": offset,
            "latencies": latencies, "source": source, "wall": wall, "cpu": cpu, "said": said}


def run_offline(particles: int) -> dict:
    """The same frames (every 5th position held out) straight into ``AdsbTracker(smooth=True)``,
    as ``shepf-adsb --smooth`` runs them: the filter's estimates and each track smoothed at its end."""
    with gzip.open(_recording(), "rt") as f:
        rows = [json.loads(line) for line in f]
    send, sent_positions, held = hold_out(rows)
    params = AdsbParams(receiver=list(CDG), clock_resync_s=0.0, particles=particles)
    tracker = AdsbTracker(params, smooth=True)
    wall0 = time.perf_counter()
    estimates = []
    for row in send:
        estimates += tracker.process(Frame(row["timestamp"], row["frame"]))
    estimates += tracker.finish()
    wall_filter = time.perf_counter() - wall0
    smoothed = []
    for track in [*tracker.ended, *tracker.tracks.values()]:
        steps = smoothed_track(track.recorder)
        smoothed += [] if steps is None else [types.SimpleNamespace(estimate=s) for s in steps.steps()]
    wall_smoother = time.perf_counter() - wall0 - wall_filter
    smoothed.sort(key=lambda item: item.estimate.t)
    sender = types.SimpleNamespace(sent_positions=sent_positions, held_out=held)
    base = {"sender": sender, "tracker": tracker, "offset": 0.0}
    return {"filter": {**base, "estimates": estimates}, "smoother": {**base, "estimates": smoothed},
            "wall_filter": wall_filter, "wall_smoother": wall_smoother}


def error_row(name: str, err: np.ndarray, surface: np.ndarray) -> str:
    air, ground = err[~surface], err[surface]
    rms = lambda e: np.sqrt(np.mean(e ** 2))  # noqa: E731
    return (f"| {name} | {np.median(err):.1f} | {rms(err):.1f} | {np.percentile(err, 95):.1f} "
            f"| {np.median(air):.2f} | {rms(air):.2f} | {np.median(ground):.2f} | {rms(ground):.2f} |")


ERROR_HEADER = ("| horizontal error [m] | median | RMS | p95 | airborne median | airborne RMS "
                "| surface median | surface RMS |\n|---|---:|---:|---:|---:|---:|---:|---:|")


def accounting(run: dict) -> list[tuple[str, int]]:
    """Every position the decoder resolved: used by a filter, or rejected (and why)."""
    rx = run["tracker"].receiver.stats
    tracks = [*run["tracker"].tracks.values(), *run["tracker"].ended]
    fix_steps = [e.estimate for e in run["estimates"] if "fix" in e.estimate.diagnostics.get("source", "")]
    gated = sum(1 for e in fix_steps if "fix" in e.diagnostics.get("refused", ()))  # the horizontal rows
    stats = sum((t.pipeline.stats for t in tracks), start=collections.Counter())
    inits = stats["initializations"]
    lines = [("resolved by the decoder", rx["positions"] + rx["positions_rejected"]),
             ("  rejected: implausible jump / range", rx["positions_rejected"]),
             ("  used: fused in a step", len(fix_steps) - gated),
             ("  used: started a filter", inits),
             ("  rejected: outlier gate (the fix's horizontal rows)", gated)]
    fix_keys = sorted(k for k in stats if k.startswith("fix") and not k.endswith("_gated")
                      and k not in ("fix_from_velocity",))
    lines += [(f"  rejected: {k}", stats[k]) for k in fix_keys]
    accounted = sum(v for name, v in lines[1:])
    lines.append(("  unaccounted", lines[0][1] - accounted))
    lines.append(("not resolved (no pair / reference yet)", rx["positions_unresolved"]))
    return lines


def held_out_errors(run: dict) -> dict:
    """Horizontal distance [m] from each held-out position to the estimates' position (on the
    earth: the model's projection inverted at the datum) linearly interpolated at its stamp,
    to the straight line between the sent positions before and after it, and to a least-squares
    quadratic in time through the sent positions within ``LOCAL_FIT_S`` (no velocity: what the
    positions alone predict, the line where fewer than 4; no window or degree did better than the
    line, results file)."""
    datum = Datum(*CDG)
    ests = [e.estimate for e in run["estimates"]]
    t = np.array([e.t for e in ests]) - run["offset"]
    x = np.array([e.x[:3] for e in ests])
    lat, lon, _ = model_ned_to_geodetic(x[:, 0], x[:, 1], x[:, 2], datum, run["tracker"].model.projection)
    sent = run["sender"].sent_positions
    ts = np.array([r["timestamp"] for r in sent])
    s_lat, s_lon = np.array([r["latitude"] for r in sent]), np.array([r["longitude"] for r in sent])
    out: dict[str, list] = {"filter": [], "line": [], "local_fit": [], "surface": []}
    for row in run["sender"].held_out:
        tq, truth = row["timestamp"], (row["latitude"], row["longitude"])
        i, j = np.searchsorted(t, tq), np.searchsorted(ts, tq)
        if not (0 < i < len(t) and 0 < j < len(ts)) or t[i] - t[i - 1] > 5.0 or ts[j] - ts[j - 1] > 10.0:
            continue
        est = (np.interp(tq, t[i - 1:i + 1], lat[i - 1:i + 1]),
               np.interp(tq, t[i - 1:i + 1], lon[i - 1:i + 1]))
        line = (np.interp(tq, ts[j - 1:j + 1], s_lat[j - 1:j + 1]),
                np.interp(tq, ts[j - 1:j + 1], s_lon[j - 1:j + 1]))
        near = np.abs(ts - tq) < LOCAL_FIT_S
        fit = line if near.sum() < 4 else tuple(np.polyval(np.polyfit(ts[near] - tq, v[near], 2), 0.0)
                                                 for v in (s_lat, s_lon))
        out["filter"].append(distance_m(est, truth))
        out["line"].append(distance_m(line, truth))
        out["local_fit"].append(distance_m(fit, truth))
        out["surface"].append(row.get("bds") == "06")
    return {k: np.asarray(v) for k, v in out.items()}


def climb_share(run: dict) -> tuple[float, int]:
    ests = [e.estimate for e in run["estimates"]]
    t = np.array([e.t for e in ests]) - run["offset"]
    climbing = np.array(["CLIMB" in e.map_mode_name for e in ests])
    stamps = [r["timestamp"] for r in run["rows"] if r.get("bds") == "09"
              and (r.get("vertical_rate") or 0) > CLIMB_FPM]
    idx = np.searchsorted(t, stamps, side="right") - 1
    idx = idx[idx >= 0]
    return float(np.mean(climbing[idx])) if len(idx) else math.nan, len(idx)


# ------------------------------------------------------------------------------ the load
def load(aircraft: int, seconds: float, particles: int, filters: bool,
         method: str = "asr_upf") -> tuple[float, int]:
    """CPU seconds per second of traffic of ``aircraft`` synthetic aircraft (and frames)."""
    datum = Datum(48.7, 2.3, 100.0)
    rng = np.random.default_rng(0)
    frames = []
    for k in range(aircraft):
        start = (rng.uniform(-150e3, 150e3), rng.uniform(-150e3, 150e3), -rng.uniform(1e3, 11e3))
        heading = rng.uniform(0, 2 * math.pi)
        v = (200.0 * math.cos(heading), 200.0 * math.sin(heading), rng.choice([-5.0, 0.0, 5.0]))
        rows = straight_flight(0x100000 + k, datum, 1.7e9 + rng.uniform(0, 0.5), seconds + 1.0,
                               start_ned=start, v_ned=v)
        frames += [Frame(r.stamp, r.hex) for r in rows]
    frames.sort(key=lambda f: f.stamp)
    tracker = AdsbTracker(AdsbParams(receiver=[datum.lat_deg, datum.lon_deg, datum.h_m], particles=particles,
                                     method=method))
    warm = [f for f in frames if f.stamp < 1.7e9 + 1.0]  # every aircraft's start (first pairs, JIT)
    rest = frames[len(warm):]
    for f in warm:
        tracker.process(f) if filters else tracker.receiver.receive(f)
    cpu0 = time.process_time()
    for f in rest:
        tracker.process(f) if filters else tracker.receiver.receive(f)
    if filters:
        tracker.advance(tracker.newest)
    return (time.process_time() - cpu0) / seconds, len(rest)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=10.0, help="replay speed of the flight (10; 0 = as fast "
                                                             "as possible)")
    ap.add_argument("--particles", type=int, default=AdsbParams().particles)
    ap.add_argument("--load-method", default="asr_upf", choices=METHODS,
                    help="estimator of the load measurement (the flight sections use the default)")
    ap.add_argument("--load-aircraft", type=int, default=1000)
    ap.add_argument("--load-seconds", type=float, default=2.0)
    ap.add_argument("--load-filter-aircraft", type=int, default=50,
                    help="aircraft of the decoder + filters measurement (its cost is per aircraft)")
    ap.add_argument("--skip-flight", action="store_true")
    ap.add_argument("--skip-offline", action="store_true", help="no offline filter + smoother pass")
    ap.add_argument("--live-start", type=float, default=1200.0,
                    help="start [s into the flight] of the segment replayed at 1x for the live latency")
    ap.add_argument("--live-seconds", type=float, default=120.0, help="its length [s]; 0 = none")
    args = ap.parse_args(argv)
    if not args.skip_flight:
        run = run_flight(args.rate, args.particles)
        print(f"## Flight AFR34ZG, 40 min, Beast over TCP loopback at {args.rate:g}x "
              f"(asr_upf, {args.particles} particles)\n")
        replay = f"{2400 / args.rate:.0f} s" if args.rate > 0 else "as fast as possible"
        print(f"wall {run['wall']:.0f} s for {replay} of replay, CPU {run['cpu']:.0f} s; "
              f"connections {run['source'].connections}, clock resyncs {run['source'].clock.resyncs}, "
              f"corrupt {run['source'].corrupt}\n")
        print("| positions | count |\n|---|---:|")
        for name, value in accounting(run):
            print(f"| {name} | {value} |")
        err = held_out_errors(run)
        print(f"\nheld-out positions (every {HOLD_OUT_EVERY}th, not sent): {len(err['filter'])} scored\n")
        print(ERROR_HEADER)
        for key, name in (("filter", "refined track, interpolated"),
                          ("line", "straight line between neighbours")):
            print(error_row(name, err[key], err["surface"]))
        share, count = climb_share(run)
        lat = np.asarray(run["latencies"]) * 1e3
        print(f"\nMAP mode climbing while vertical rate > {CLIMB_FPM:g} ft/min: {100 * share:.1f} % "
              f"of {count} velocity messages")
        print(f"latency fix frame -> pose message [ms]: median {np.median(lat):.1f}, p99 "
              f"{np.percentile(lat, 99):.1f} ({len(lat)} fixes)\n")
    if not args.skip_offline:
        off = run_offline(args.particles)
        print(f"## The same frames offline, as `shepf-adsb --smooth` runs them "
              f"({args.particles} particles)\n")
        print(f"filter {off['wall_filter']:.0f} s, smoother {off['wall_smoother']:.0f} s "
              f"({2400 / (off['wall_filter'] + off['wall_smoother']):.0f}x real time)\n")
        filt, smooth = held_out_errors(off["filter"]), held_out_errors(off["smoother"])
        print(ERROR_HEADER)
        print(error_row("filter (the live track)", filt["filter"], filt["surface"]))
        print(error_row("smoother (`--smooth`)", smooth["filter"], smooth["surface"]))
        print(error_row("straight line between neighbours", filt["line"], filt["surface"]))
        print(error_row(f"quadratic through the positions +-{LOCAL_FIT_S:g} s", filt["local_fit"],
                        filt["surface"]))
        print()
    if args.live_seconds > 0:
        live = run_flight(1.0, args.particles, args.live_start, args.live_seconds)
        lat = np.asarray(live["latencies"]) * 1e3
        print(f"## Live latency: {args.live_seconds:g} s of the flight (from {args.live_start:g} s, "
              "climbing) "
              f"at 1x\n")
        print(f"fix frame arrival -> pose message [ms]: median {np.median(lat):.1f}, "
              f"p99 {np.percentile(lat, 99):.1f} "
              f"({len(lat)} fixes; latency_s {AdsbParams().latency_s:g} s of it is the pipeline's wait for "
              f"late frames)\n")
    dec, n_frames = load(args.load_aircraft, args.load_seconds, args.particles, filters=False)
    full, _ = load(args.load_filter_aircraft, args.load_seconds, args.particles, filters=True,
                   method=args.load_method)
    per_aircraft = full / args.load_filter_aircraft
    print("## Load: synthetic aircraft, 2 positions/s + 2 velocities/s each, one process\n")
    print("| what | aircraft | CPU s per s of traffic | live (<= 1) |\n|---|---:|---:|---|")
    print(f"| decoder + CPR ({n_frames / args.load_seconds:.0f} frames/s) | {args.load_aircraft} | {dec:.2f} "
          f"| {'yes' if dec <= 1 else 'no'} |")
    filters = f"asr_upf {args.particles}" if args.load_method == "asr_upf" else args.load_method
    print(f"| decoder + filters ({filters}) | {args.load_filter_aircraft} | {full:.2f} "
          f"| {'yes' if full <= 1 else 'no'} |")
    est = dec + per_aircraft * args.load_aircraft
    print(f"| extrapolated, filters at the measured per-aircraft cost | {args.load_aircraft} | {est:.1f} "
          f"| {'yes' if est <= 1 else 'no'} |")
    print(f"\none core keeps up with about {int(1.0 / per_aircraft)} aircraft with filters "
          f"({1e3 * per_aircraft:.1f} ms CPU per aircraft-second)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
