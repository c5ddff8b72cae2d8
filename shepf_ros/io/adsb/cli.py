"""``shepf-adsb SOURCE --out DIR``: the ADS-B tracker without ROS.

Reads frames from a receiver (``beast://HOST:PORT``, ``avr://HOST:PORT``, ``HOST:PORT``) or a
recording (``.jsonl[.gz]``, ``.avr``, ``.bin``; replayed at ``--rate``, 0 = as fast as
possible), refines every aircraft's track (``tracker.py``) and writes the tracks as a Parquet
dataset (``table.py``): a flight is written when its aircraft falls silent, and every
remaining one at the end (end of the recording, Ctrl-C). A status line on the terminal counts
the aircraft, frames and positions. Exit codes: 0 done or interrupted, 2 bad arguments or an
unusable source (one line, no traceback), 3 a recording that gave no track (as ``shepf-replay``
and ``shepf-fleet`` with a table that gave no estimate); unreadable lines or messages are
counted on the last line.
"""
from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from pathlib import Path

from shepf_ros.io.interrupt import sigterm_as_interrupt
from shepf_ros.io.tables.cli import EXIT_NOTHING_ESTIMATED

from .files import FileSource, SourceError, paced
from .params import NODE_ONLY, SETTINGS, AdsbParams
from .sources import open_source
from .table import TrackTable
from .tracker import AdsbTracker

PROG = "shepf-adsb"
ADVANCE_S = 1.0  # stamp time between two advances of every track (drops, flushes) [s]
STATUS_S = 1.0  # wall time between two status lines [s]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[1],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", help=SETTINGS["source"].describe())
    parser.add_argument("--out", required=True, type=Path, help="output directory of the Parquet dataset")
    parser.add_argument("--params-file", type=Path,
                        help="a ROS 2 parameter file with an adsb_tracker section "
                             "(config/adsb_tracker.yaml); "
                             "options override it")
    parser.add_argument("--quiet", action="store_true", help="no status line")
    parser.add_argument("--smooth", action="store_true",
                        help="write each track smoothed (the whole track, when it ends; memory grows "
                             "with the track's length)")
    for name, s in SETTINGS.items():
        if name == "rate":
            parser.add_argument("--rate", type=s.cli_type(), default=None, metavar="X",
                                help="replay speed of a recording: 1 = as recorded, 0 = as fast as possible "
                                     "(the default here)")
        elif name not in ("source", *NODE_ONLY):
            metavar = "[LAT,LON,ALT]" if s.kind is list else s.kind.__name__.upper()
            parser.add_argument("--" + name.replace("_", "-"), dest=name, type=s.cli_type(), help=s.help(),
                                default=None, metavar=metavar)
    return parser


def _params(args: argparse.Namespace) -> AdsbParams:
    values = AdsbParams.from_yaml(args.params_file).to_dict() if args.params_file else {}
    values.update({k: getattr(args, k) for k in SETTINGS if getattr(args, k, None) is not None})
    values["source"] = args.source
    values["rate"] = args.rate if args.rate is not None else 0.0  # offline: as fast as possible unless asked
    return AdsbParams.from_dict(values)


class Status:
    """The live line on the terminal (stderr): aircraft tracked, frames/s, positions."""

    def __init__(self, tracker: AdsbTracker, quiet: bool) -> None:
        self.tracker = tracker
        self.show = not quiet and sys.stderr.isatty()
        self._last = time.monotonic()
        self._frames = 0

    def update(self, final: bool = False) -> None:
        now = time.monotonic()
        if not (final or now - self._last >= STATUS_S):
            return
        st = self.tracker.receiver.stats
        rate = (st["frames"] - self._frames) / max(now - self._last, 1e-9)
        self._last, self._frames = now, st["frames"]
        line = (f"aircraft {len(self.tracker.tracks):4d} | frames {st['frames']} ({rate:.0f}/s) | "
                f"positions {st['positions']} rejected {st['positions_rejected']} | "
                f"decode failures {st['decode_failures']}")
        if self.show and not final:
            print("\r" + line, end="", file=sys.stderr, flush=True)
        elif final:
            print(("\r" if self.show else "") + line, file=sys.stderr, flush=True)


def run(params: AdsbParams, out_dir: Path, quiet: bool = False, stop: threading.Event | None = None,
        smooth: bool = False) -> dict:
    """Track every aircraft of ``params.source`` and write the tables to ``out_dir`` (``smooth``:
    the smoothed tracks); returns the counts. ``SourceError`` for an unusable source."""
    stop = stop or threading.Event()

    def log(message: str) -> None:
        print(f"\n{PROG}: {message}", file=sys.stderr, flush=True)

    source = open_source(params.source, log=log, stop=stop, clock_resync_s=params.clock_resync_s,
                         backoff_max_s=params.reconnect_max_s)
    tracker = AdsbTracker(params, smooth=smooth)
    table = TrackTable(out_dir, lambda: tracker.datum, tracker.model.projection, tracker.mode_names,
                       smoothed=smooth)
    status = Status(tracker, quiet)
    frames = paced(source.frames(), params.rate) if isinstance(source, FileSource) else source.frames()
    last_advance = -math.inf
    newest_wall = time.monotonic()
    try:
        for frame in frames:
            if frame is None:  # a receiver's quiet spell: carry the stamp clock on with the wall clock
                if math.isfinite(tracker.newest):
                    _collect(table, tracker.advance(tracker.newest + time.monotonic() - newest_wall))
            else:
                newest_wall = time.monotonic()
                _collect(table, tracker.process(frame))
                if tracker.newest - last_advance >= ADVANCE_S:
                    _collect(table, tracker.advance(tracker.newest))
                    last_advance = tracker.newest
            for track in tracker.ended:
                table.write(track)
            tracker.ended.clear()
            status.update()
            if stop.is_set():
                break
    except KeyboardInterrupt:
        stop.set()
    _collect(table, tracker.finish())
    for track in [*tracker.ended, *tracker.tracks.values()]:
        table.write(track)
    table.close()
    status.update(final=True)
    return {"flights": table.written, **tracker.receiver.stats, "corrupt": source.corrupt,
            "stopped": stop.is_set()}


def _collect(table: TrackTable, estimates) -> None:
    for item in estimates:
        table.add(item.icao24, item.estimate)


@sigterm_as_interrupt
def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        params = _params(args)
        counts = run(params, args.out, args.quiet, smooth=args.smooth)
    except (SourceError, ValueError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{PROG}: error: {exc.strerror or exc}: {getattr(exc, 'filename', '') or ''}", file=sys.stderr)
        return 2
    unreadable = f" ({counts['corrupt']} unreadable lines or messages skipped)" if counts["corrupt"] else ""
    if not counts["flights"] and not counts["stopped"]:
        print(f"{PROG}: error: no aircraft gave a track: {counts.get('frames', 0)} frames read, "
              f"{counts.get('positions', 0)} positions decoded{unreadable}", file=sys.stderr)
        return EXIT_NOTHING_ESTIMATED
    if not args.quiet:
        print(f"{PROG}: {counts['flights']} flights written to {args.out}{unreadable}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
