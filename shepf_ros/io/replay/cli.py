"""``shepf-replay`` arguments and entry point (``main``).

Exit status: 0 done; 2 an error (one line: bad arguments, unreadable input, a model for another
place); 3 nothing was estimated (one line naming the dominant rejection); 130 interrupted.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from shepf_ros.estimation.params import SETTINGS, EstimatorParams
from shepf_ros.io.bag import BagError
from shepf_ros.io.interrupt import sigterm_as_interrupt
from shepf_ros.io.replay.outputs import format_summary
from shepf_ros.io.replay.run import replay
from shepf_ros.io.replay.sources import (
    ReplayError,
    embedded_recording,
    open_source,
    parse_topic_map,
    recording_defaults,
)
from shepf_ros.io.tables import cli as table_cli
from shepf_ros.io.tables.columns import TableError
from shepf_ros.io.tables.reading import is_table_path
from shepf_ros.io.tables.run import table_defaults

OVERRIDES = ("method", "particles", "seed", "fix_delay_s", "velocity_delay_s")


class _Parser(argparse.ArgumentParser):
    """Argument errors as one line (``shepf-replay: error: ...``, exit 2), like every other error."""

    def error(self, message):
        raise ReplayError(message)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="shepf-replay",
        description="Replay a recording through the shepf_ros estimator (same buffer, estimator and "
                    "parameter file as the node, no ROS runtime) and write a rosbag2 with the estimates, "
                    "estimates.csv, track.png and summary.json.")
    p.add_argument("input", nargs="?", type=Path,
                   help="rosbag2 directory, .db3, .mcap, ROS 1 .bag, MAVLink .tlog, or a trajectory "
                        "table (.parquet, .csv, .jsonl; traffic / OpenSky columns, many aircraft: "
                        "one Parquet dataset of estimates by flight) (default: the embedded "
                        "simulated base-turn recording)")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default ./shepf_replay_<input name>); must not hold a "
                        "previous replay unless --force")
    add_estimator_arguments(p)
    p.add_argument("--topic-map", default=None, metavar="ROLE=TOPIC,...",
                   help="input topics by role: fix, altitude, pressure, velocity, imu "
                        "(e.g. fix=/gps/fix,imu=/imu/data)")
    p.add_argument("--format", choices=("sqlite3", "mcap"), default="sqlite3", help="output bag storage")
    p.add_argument("--force", action="store_true", help="replace the outputs of a previous replay in --out")
    p.add_argument("--smooth", action="store_true",
                   help="also smooth the whole recording (after the pass): /shepf/smoothed_pose and "
                        "/shepf/smoothed_mode_probabilities in the bag, smoothed_* columns in "
                        "estimates.csv, the smoothed track in track.png; prints the peak memory")
    p.add_argument("--no-plot", action="store_true", help="do not draw track.png")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    table_cli.add_arguments(p)
    return p


def add_estimator_arguments(p: argparse.ArgumentParser) -> None:
    """--params, --model and the overrides of the parameter file (shared with ``shepf-fleet``)."""
    p.add_argument("--params", type=Path, default=None,
                   help="estimator parameter file (ROS 2 format, as config/estimator.yaml; "
                        "default: the packaged one, on a 1 Hz grid for a table input, and for a "
                        "recording on a grid of twice its fastest input's rate, 2-10 Hz)")
    p.add_argument("--model", default=None,
                   help="hybrid model file or packaged model name: aircraft (the general model, the "
                        "default), base_turn (the paper's procedure; the default for the embedded "
                        "recording), base_turn_paper, ground_vehicle (overrides the parameter file's "
                        "model_file)")
    for name in OVERRIDES:  # the parameter file's settings these options override (the schema's help)
        s = SETTINGS[name]
        p.add_argument(f"--{name}", type=s.cli_type(), default=None, metavar=name.upper(),
                       help=f"override the parameter file's {name}: {s.help()}")


def load_params(args, table: bool = False) -> EstimatorParams:
    """The parameter file of ``args.params`` (else the packaged one, for a ``table`` input as
    :func:`~shepf_ros.io.tables.run.table_defaults` has it) with the overrides given; raises
    :class:`ReplayError` (one line)."""
    try:
        params = EstimatorParams.from_yaml(args.params or EstimatorParams.default_yaml_path())
        if table and not args.params:
            params = table_defaults(params)
        overrides = {name: getattr(args, name) for name in OVERRIDES if getattr(args, name) is not None}
        if args.model is not None:
            overrides["model_file"] = str(_model_path(args.model))
        params = replace(params, **overrides)
        params.validate()
    except ValueError as exc:
        raise ReplayError(" ".join(str(exc).split())) from None
    return params


def _model_path(name: str) -> Path:
    """A model file path, or the packaged model of that name (``aircraft``, ``base_turn``, ...)."""
    from shepf_ros.core.model_file import data_path

    packaged = data_path(f"{name}.yaml")
    return packaged if "/" not in name and not name.endswith((".yaml", ".yml")) and packaged.is_file() \
        else Path(name)


def _prepare_out(out: Path, force: bool) -> None:
    names = ("bag", "estimates.csv", "track.png", "summary.json")
    if out.exists() and not out.is_dir():
        raise ReplayError(f"--out {out} is a file, not a directory")
    present = [n for n in names if (out / n).exists()]
    if present and not force:
        raise ReplayError(f"--out {out} already holds a replay ({', '.join(present)}); "
                          f"use --force or another --out")
    if present:
        import shutil

        for n in present:
            target = out / n
            shutil.rmtree(target) if target.is_dir() else target.unlink()


@sigterm_as_interrupt
def main(argv=None) -> int:
    """Entry point of ``shepf-replay``; returns the exit status."""
    try:
        args = _parser().parse_args(argv)
        path = args.input if args.input is not None else embedded_recording()
        params = load_params(args, table=is_table_path(path))
        from shepf_ros.core.model_file import ModelFileError
        from shepf_ros.estimation.model_and_datum import DEFAULT_MODEL, load_configured_model

        # the embedded recording is the simulated base turn: its procedure model by default
        default = DEFAULT_MODEL if args.input is not None else "base_turn"
        try:
            model = load_configured_model(params, default)
        except ModelFileError as exc:
            raise ReplayError(" ".join(str(exc).split())) from None
        out = args.out or Path(f"shepf_replay_{path.stem or 'input'}")
        if is_table_path(path):
            return table_cli.run(args, params, model, path, out)
        if table_cli.table_only_options(args):
            raise ReplayError(f"{', '.join(table_cli.table_only_options(args))}: for table inputs only")
        source = open_source(path, params, parse_topic_map(args.topic_map))
        if not args.params:
            params = recording_defaults(params, source)
        _prepare_out(out, args.force)
        result = replay(source, params, out, storage=args.format, progress=not args.no_progress,
                        plot=not args.no_plot, model=model, smooth=args.smooth)
    except (ReplayError, TableError) as exc:
        print(f"shepf-replay: error: {exc}", file=sys.stderr)
        return 2
    except BagError as exc:
        print(f"shepf-replay: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nshepf-replay: interrupted before the replay started", file=sys.stderr)
        return 130
    summary = result.summary
    if summary.get("fatal"):
        print(f"shepf-replay: error: {summary['fatal']}", file=sys.stderr)
        return 2
    print(format_summary(summary))
    if result.interrupted:
        return 130
    if not summary["estimates"]:
        print(f"shepf-replay: error: no estimate: {nothing_estimated_reason(summary)}", file=sys.stderr)
        return EXIT_NOTHING_ESTIMATED
    return 0


EXIT_NOTHING_ESTIMATED = 3


def nothing_estimated_reason(summary: dict) -> str:
    """One line naming why a replay gave no estimate: the dominant rejection, or what was missing."""
    rejected = summary["rejected"]
    used = summary["messages_used"]
    if "fix" not in used:
        why = ", ".join(f"{k} {v}" for k, v in rejected.items()) or "no fix topic"
        return f"no usable fix ({why})"
    if "velocity" not in used:
        return "no velocity (no velocity topic, and none could be derived from the fixes)"
    if rejected:
        reason, count = max(rejected.items(), key=lambda kv: kv[1])
        return f"mostly {reason} ({count} samples)"
    return "the recording ended before the filter could start"


if __name__ == "__main__":
    sys.exit(main())
