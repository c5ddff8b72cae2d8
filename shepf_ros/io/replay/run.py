"""The replay job: a source's samples through the estimation pipeline into the outputs.

:func:`replay` reads the source once, in record order (:class:`RecordingPass`), drives the
pipeline with its own offline loop (:meth:`EstimationPipeline.iter_run`), writes each estimate
as it comes (output bag, ``estimates.csv``), then compares with the truth and writes
``track.png`` and ``summary.json``. Ctrl-C ends the pass; the outputs are closed and valid.
"""
from __future__ import annotations

import json
import math
import sys
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.samples import FixSample, Sample
from shepf_ros.io.bag import BagError, BagWriter, seconds_to_ns
from shepf_ros.io.replay.outputs import (
    OUTPUT_TOPICS,
    EstimateLog,
    OutputMessages,
    fix_follow_rms,
    plot_track,
    to_model_ned,
    truth_in_model_frame,
    truth_metrics,
)
from shepf_ros.io.replay.smoothing import ReplaySmoothing, add_smoothed_columns, estimator_factory
from shepf_ros.io.replay.sources import Event, FixVelocity

FAR_DATUM_M = 200e3  # a first fix farther than this from the datum gets a warning


@dataclass
class ReplayResult:
    summary: dict
    interrupted: bool


class RecordingPass:
    """One pass over ``source``'s events, in record order.

    :meth:`samples` yields the estimator inputs (before each fix, the velocity derived from the
    fixes when the recording has no velocity topic), copies every message to the output bag,
    and keeps on the way the fixes, the truth, the inputs used by role and the warnings."""

    def __init__(self, source, bar):
        self.source = source
        self.bar = bar
        self.derive = None if "velocity" in source.roles else FixVelocity()
        self.read: Counter[str] = Counter()
        self.fixes: list[tuple[float, float, float, float]] = []
        self.truth_t: list[float] = []
        self.truth_x: list[tuple] = []
        self.mode_t: list[float] = []
        self.mode_v: list[str] = []
        self.uncopied: set[str] = set()
        self.warnings: list[str] = []
        self.first_fix_t: float | None = None  # stamps [s] of the first fix and the last sample
        self.last_t: float | None = None

    def samples(self, bag: BagWriter) -> Iterator[Sample]:
        for ev in self.source.events():
            self.bar.update(1)
            if ev.copy is not None and ev.copy[0] not in self.uncopied:
                if ev.copy[0] in OUTPUT_TOPICS:  # a previous replay's estimates
                    self.uncopied.add(ev.copy[0])
                    self.warnings.append(f"{ev.copy[0]} of the input not copied: replaced by "
                                         f"this replay's")
                else:
                    self._copy(bag, ev)
            if ev.role == "truth":
                kind, t, value = ev.sample
                if kind == "pose":
                    self.truth_t.append(t)
                    self.truth_x.append(value)
                else:
                    self.mode_t.append(t)
                    self.mode_v.append(value)
                continue
            if ev.role is None or ev.sample is None:
                continue
            self.read[ev.role] += 1
            self.last_t = ev.sample.stamp if self.last_t is None else max(self.last_t, ev.sample.stamp)
            if isinstance(ev.sample, FixSample):
                if self.first_fix_t is None:
                    self.first_fix_t = ev.sample.stamp
                self.fixes.append((ev.sample.stamp, ev.sample.lat_deg, ev.sample.lon_deg, ev.sample.alt_m))
                if self.derive is not None:
                    v = self.derive.update(ev.sample)
                    if v is not None:
                        yield v
            yield ev.sample

    def _copy(self, bag: BagWriter, ev: Event) -> None:
        topic, msgtype, msg = ev.copy
        try:
            bag.write(topic, ev.log_ns, msg, msgtype=msgtype)
        except (BagError, AttributeError, KeyError, TypeError, ValueError) as exc:
            self.uncopied.add(topic)
            self.warnings.append(f"{topic} [{msgtype}] not copied to the output bag ({type(exc).__name__})")


def replay(source, params: EstimatorParams, out_dir: Path, storage: str = "sqlite3",
           progress: bool = True, plot: bool = True, model=None, smooth: bool = False) -> ReplayResult:
    """Run the pipeline over ``source`` events and write every output into ``out_dir``;
    ``smooth``: also the smoothed track (``smoothing.py``)."""
    from shepf_ros.estimation.pipeline import EstimationPipeline, load_configured_model

    model = model if model is not None else load_configured_model(params)
    pipeline = EstimationPipeline(params, model, estimator_factory() if smooth else None)
    smoothing = ReplaySmoothing(model, params.frame_id) if smooth else None
    track = None
    builder = OutputMessages(params)
    out_dir.mkdir(parents=True, exist_ok=True)
    log = EstimateLog(out_dir / "estimates.csv", pipeline.mode_names)
    interrupted = False
    wall0 = time.perf_counter()
    bar = _progress_bar(source.total, progress)
    rec = RecordingPass(source, bar)
    try:
        with BagWriter(out_dir / "bag", storage=storage) as bag:
            try:
                for est in pipeline.iter_run(rec.samples(bag)):
                    if smoothing is not None:
                        smoothing.add(est)
                    log.add(est)
                    for topic, msg in builder.build(est):
                        bag.write(topic, seconds_to_ns(est.t), msg)
            except KeyboardInterrupt:
                interrupted = True
            if smoothing is not None and not interrupted:
                track = smoothing.finish(bag)
    except KeyboardInterrupt:  # a second Ctrl-C while closing: the writer's close still ran
        interrupted = True
    finally:
        bar.close()
        log.close()
        source.close()
    if track is not None:
        add_smoothed_columns(out_dir / "estimates.csv", track)
    wall = time.perf_counter() - wall0
    datum = pipeline.datum
    fixes_ned = np.empty((0, 4))
    if rec.fixes and datum is not None:
        f = np.asarray(rec.fixes)
        n, e, d = to_model_ned(f[:, 1], f[:, 2], f[:, 3], datum, model.projection)
        fixes_ned = np.column_stack([f[:, 0], n, e, d])
        dist0 = math.hypot(float(n[0]), float(e[0]))
        if dist0 > FAR_DATUM_M:
            rec.warnings.append(f"the first fix is {dist0 / 1e3:.0f} km from the datum: pass a datum "
                                f"(--params) or a model file without one (--model)")
    tx = np.asarray(rec.truth_x, dtype=float).reshape(-1, 4)
    truth_datum = getattr(source, "truth_datum", None) or datum
    if len(tx) and datum is not None:
        tx = truth_in_model_frame(np.asarray(rec.truth_t), tx, truth_datum, datum, model.projection)
    metrics = truth_metrics(log.t, log.x, log.map_mode, pipeline.mode_names, rec.truth_t, tx,
                            rec.mode_t, rec.mode_v)
    if log.t and fixes_ned.size:
        est_x = np.asarray(log.x)
        metrics["fix_follow_rms_m"] = fix_follow_rms(np.asarray(log.t), est_x, fixes_ned)
    duration = source.duration_s
    not_rejections = ("initializations", "resets", "started_on_baro_height", "track_lost")
    rejected = Counter(source.rejected) + Counter({k: v for k, v in pipeline.stats.items()
                                                   if k not in not_rejections})
    if smoothing is not None:
        metrics_smoothed = {} if track is None else truth_metrics(
            track.t, track.x, track.map_mode, pipeline.mode_names, rec.truth_t, tx, rec.mode_t, rec.mode_v)
    summary = {
        "input": str(getattr(source, "path", "")) or str(getattr(source.reader, "path", "")),
        "topics": source.roles,
        "notes": source.notes + rec.warnings,
        "duration_s": duration,
        "span_s": [rec.first_fix_t, rec.last_t],  # first fix, last sample (stamps)
        "wall_s": wall,
        "speedup": duration / wall if wall > 0 else None,
        "messages_read": dict(rec.read),
        "messages_used": dict(pipeline.accepted),
        "rejected": {k: int(v) for k, v in sorted(rejected.items())},
        "corrupt_skipped": {k: int(v) for k, v in source.corrupt.items()},
        "initializations": int(pipeline.stats.get("initializations", 0)),
        "restarts": {k: int(v) for k, v in sorted(pipeline.restarts.items())},
        "fatal": pipeline.fatal,
        "estimates": len(log.t),
        "method": params.method,
        "particles": params.particles,
        "model": model.name,
        "datum": None if datum is None else [datum.lat_deg, datum.lon_deg, datum.h_m],
        "truth": metrics,
        "interrupted": interrupted,
        "outputs": {"bag": str(out_dir / "bag"), "csv": str(out_dir / "estimates.csv"),
                    "plot": str(out_dir / "track.png") if plot and log.t else None},
    }
    if smoothing is not None:
        summary["smoothing"] = {**smoothing.summary(track), "truth": metrics_smoothed}
    if plot and log.t:
        plot_track(out_dir / "track.png", log, fixes_ned, np.asarray(rec.truth_t), tx,
                   f"{model.name}: {params.method} ({Path(summary['input']).name})", track)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return ReplayResult(summary, interrupted)


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _progress_bar(total: int, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="msg", desc="shepf-replay", file=sys.stderr, mininterval=0.5,
                disable=None if total > 2000 else True)
