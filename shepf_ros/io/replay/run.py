"""The replay job: a source's samples through the estimation pipeline into the outputs.

:func:`replay` reads the source once, in record order (:class:`RecordingPass`), drives the
pipeline with its own offline loop (:meth:`EstimationPipeline.iter_run`), writes each estimate
as it comes (output bag, ``estimates.csv``) and compares it with the truth and the fixes online
(:mod:`~shepf_ros.io.replay.metrics`), then writes ``track.png`` (from decimated buffers) and
``summary.json``. Memory does not grow with the recording's length: no per-estimate or
per-sample list is kept. Ctrl-C ends the pass; the outputs are closed and valid.
"""
from __future__ import annotations

import json
import math
import sys
import time
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shepf_ros.core.estimators import make_recording_estimator
from shepf_ros.core.types import Estimate
from shepf_ros.estimation.model_and_datum import datum_distance_km, load_configured_model
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.samples import FixSample, Sample
from shepf_ros.io.bag import BagError, BagWriter, seconds_to_ns
from shepf_ros.io.replay.decimated import Decimated
from shepf_ros.io.replay.fix_follow import FixFollow
from shepf_ros.io.replay.metrics import TruthComparison
from shepf_ros.io.replay.outputs import (
    OUTPUT_TOPICS,
    EstimateLog,
    OutputMessages,
    estimate_horizontal_ne,
    fix_to_model_ned,
    horizontal_ne,
    plot_track,
    truth_in_model_frame,
    truth_metrics,
)
from shepf_ros.io.replay.smoothing import (
    ReplaySmoothing,
    SmoothedTrack,
    add_smoothed_columns,
)
from shepf_ros.io.replay.sources import TRUTH_MODE, TRUTH_POSE, Event

# pipeline.stats keys that count events, not refused samples
NOT_REJECTIONS = ("initializations", "resets", "started_on_baro_height", "track_lost", "start_refuted",
                  "height_lost", "velocity_from_fixes", "velocity_from_fixes_distrusted")


class FilterPass:
    """The estimation pipeline over one recording's samples, with the smoother's recorder when
    smoothing: the part every replay shares (a bag, a ``.tlog``, each flight of a table).

    :meth:`estimates` streams the pipeline's estimates (:meth:`EstimationPipeline.iter_run`, the
    samples in the order given), but those of a start that its first fix refutes; :meth:`smoothed`
    runs the backward pass after it; :meth:`rejected` counts the refused samples by reason.

    A start rests on one fix. When the next fix is refused (the pipeline restarts from it,
    ``start_refuted``: the first row of a table is often a stale position), the estimates since
    that start are dead reckoning from a position the data refuted; live they are published
    before the next fix comes, offline they are held until it comes and then given on
    (confirmed) or left out (refuted; their stamps in :attr:`withheld_t`). Held until then: one fix
    interval of estimates."""

    def __init__(self, params: EstimatorParams, model, smooth: bool = False):
        from shepf_ros.estimation.pipeline import EstimationPipeline

        self.model = model
        self.pipeline = EstimationPipeline(params, model, make_recording_estimator if smooth else None)
        self.smoothing = ReplaySmoothing(model, params.frame_id) if smooth else None
        self.withheld_t: list[float] = []  # stamps [s] of the estimates of refuted starts, left out

    def estimates(self, samples: Iterable[Sample]) -> Iterator[Estimate]:
        held: list[Estimate] = []  # in step order, the first of a start no fix has confirmed yet
        for est in self.pipeline.iter_run(samples):
            held.append(est)
            yield from self._release(held)
        yield from self._release(held, end=True)  # a start no fix came to refute

    def _release(self, held: list[Estimate], end: bool = False) -> Iterator[Estimate]:
        """Give on (or, of a refuted start, leave out) the estimates at the head of ``held``
        whose start the data have judged; all of them at the ``end``."""
        pipeline = self.pipeline
        while held:
            start = held[0].diagnostics["start_s"]
            if start in pipeline.refuted_starts:
                self.withheld_t.append(held.pop(0).t)
            elif end or not pipeline.start_pending(start):
                yield self._given(held.pop(0))
            else:
                return

    def _given(self, est: Estimate) -> Estimate:
        if self.smoothing is not None:
            self.smoothing.add(est)
        return est

    def smoothed(self) -> SmoothedTrack | None:
        """The smoothed track of the steps so far (None without smoothing or steps)."""
        return None if self.smoothing is None else self.smoothing.smoothed()

    def rejected(self, source_rejected: Counter | None = None) -> Counter:
        """Refused samples by reason: the source's (unreadable messages) and the pipeline's."""
        stats = self.pipeline.stats
        return Counter(source_rejected or {}) + Counter(
            {k: v for k, v in stats.items() if k not in NOT_REJECTIONS})


@dataclass
class ReplayResult:
    summary: dict
    interrupted: bool


class RecordingPass:
    """One pass over ``source``'s events, in record order.

    :meth:`samples` yields the estimator inputs, copies every message to the output bag, and on
    the way feeds the fixes and the truth to the online comparisons (:attr:`compare`,
    None without ``/truth/pose``; :attr:`follow`) and to the plot's decimated buffers, and
    counts the inputs used by role and keeps the warnings. :meth:`estimate` gives each estimate
    to the comparisons."""

    def __init__(self, source, bar, mode_names: tuple[str, ...] = ()):
        self.source = source
        self.bar = bar
        self.read: Counter[str] = Counter()
        topics = getattr(getattr(source, "reader", None), "topics", None) or {}
        self.compare = TruthComparison(mode_names, wait_for_modes=TRUTH_MODE in topics) \
            if TRUTH_POSE in topics else None
        self.follow = FixFollow()
        self.first_fix: tuple[float, float, float, float] | None = None  # t, lat, lon, alt
        self.fix_plot = Decimated()  # (t, lat, lon, alt)
        self.truth_plot = Decimated()  # (t, n, e, d, psi) in the truth's frame
        self.framed = False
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
            if self.compare is not None:
                self.compare.advance(ev.log_ns * 1e-9, self.last_t)
            if ev.role == "truth":
                kind, t, value = ev.sample
                if self.compare is None:
                    continue
                if kind == "pose":
                    self.compare.add_pose(t, value)
                    self.truth_plot.add((t, *value))
                else:
                    self.compare.add_mode(t, value)
                continue
            if ev.role is None or ev.sample is None:
                continue
            self.read[ev.role] += 1
            self.last_t = ev.sample.stamp if self.last_t is None else max(self.last_t, ev.sample.stamp)
            if isinstance(ev.sample, FixSample):
                if self.first_fix_t is None:
                    self.first_fix_t = ev.sample.stamp
                fix = (ev.sample.stamp, ev.sample.lat_deg, ev.sample.lon_deg, ev.sample.alt_m)
                if self.first_fix is None:
                    self.first_fix = fix
                self.fix_plot.add(fix)
                self.follow.add_fix(*fix)
            yield ev.sample

    def estimate(self, est, pipeline, model) -> None:
        """One estimate to the online comparisons (the frame set at the first: the datum)."""
        if not self.framed:
            self.framed = True
            datum, projection = pipeline.datum, model.projection
            truth_datum = getattr(self.source, "truth_datum", None) or datum
            if self.compare is not None:
                self.compare.set_frame(truth_datum, datum, projection)

            def fix_ne(lat, lon, alt):  # compared as latitude / longitude (horizontal_ne)
                n, e = horizontal_ne(lat, lon, datum, projection)
                return float(n), float(e)

            def estimate_ne(n, e, d):
                n, e = estimate_horizontal_ne(n, e, d, datum, projection)
                return float(n), float(e)

            self.follow.to_ned = fix_ne
            self.follow.estimate_ne = estimate_ne
        if self.compare is not None:
            self.compare.add_estimate(est.t, est.x, est.map_mode)
        self.follow.add_estimate(est.t, est.x[0], est.x[1], est.x[2])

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
    from shepf_ros.core.estimators import warm_up

    warm_up()  # first-call costs before the timed pass (not in its speed-up over real time)
    model = model if model is not None else load_configured_model(params)
    filter_pass = FilterPass(params, model, smooth)
    pipeline, smoothing = filter_pass.pipeline, filter_pass.smoothing
    track = None
    builder = OutputMessages(params)
    out_dir.mkdir(parents=True, exist_ok=True)
    log = EstimateLog(out_dir / "estimates.csv", pipeline.mode_names)
    interrupted = False
    wall0 = time.perf_counter()
    bar = _progress_bar(source.total, progress)
    rec = RecordingPass(source, bar, pipeline.mode_names)
    try:
        with BagWriter(out_dir / "bag", storage=storage) as bag:
            try:
                for est in filter_pass.estimates(rec.samples(bag)):
                    log.add(est, pipeline.datum, model.projection)
                    rec.estimate(est, pipeline, model)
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
    fixes_ned = np.empty((0, 4))  # the plot's (decimated) fixes
    if rec.first_fix is not None and datum is not None:
        f = rec.fix_plot.array(4)
        n, e, d = fix_to_model_ned(f[:, 1], f[:, 2], f[:, 3], datum, model.projection)
        fixes_ned = np.column_stack([f[:, 0], n, e, d])
        dist0_km = datum_distance_km(datum, *rec.first_fix[1:3])
        if dist0_km > params.max_datum_distance_km:  # the pipeline's own limit (model_and_datum.py)
            rec.warnings.append(f"the first fix is {dist0_km:.0f} km from the datum: pass a datum "
                                f"(--params) or a model file without one (--model)")
    truth = rec.truth_plot.array(5)
    tx = truth[:, 1:]
    truth_datum = getattr(source, "truth_datum", None) or datum
    if len(tx) and datum is not None:
        tx = truth_in_model_frame(truth[:, 0], tx, truth_datum, datum, model.projection)
    metrics = rec.compare.result() if rec.compare is not None else {}
    if log.count and rec.first_fix is not None and datum is not None:
        rms = rec.follow.result()
        if math.isfinite(rms):  # nan: no fix inside the estimates' span
            metrics["fix_follow_rms_m"] = rms
    duration = source.duration_s
    rejected = filter_pass.rejected(source.rejected)
    if smoothing is not None:
        # against the plot's truth (decimated beyond 8192 samples); no mode truth is kept for it
        metrics_smoothed = {} if track is None else truth_metrics(
            track.t, track.x, track.map_mode, pipeline.mode_names, truth[:, 0], tx, [], [])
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
        "velocity_from_fixes": int(pipeline.stats.get("velocity_from_fixes", 0)),  # derived, none recorded
        "velocity_from_fixes_distrusted": int(pipeline.stats.get("velocity_from_fixes_distrusted", 0)),
        "rejected": {k: int(v) for k, v in sorted(rejected.items())},
        "corrupt_skipped": {k: int(v) for k, v in source.corrupt.items()},
        "initializations": int(pipeline.stats.get("initializations", 0)),
        "restarts": {k: int(v) for k, v in sorted(pipeline.restarts.items())},
        "estimates_withheld": len(filter_pass.withheld_t),  # of refuted starts (FilterPass)
        "fatal": pipeline.fatal,
        "estimates": log.count,
        "method": params.method,
        "particles": params.particles,
        "rate_hz": params.rate_hz,
        "model": model.name,
        "datum": None if datum is None else [datum.lat_deg, datum.lon_deg, datum.h_m],
        "truth": metrics,
        "interrupted": interrupted,
        "outputs": {"bag": str(out_dir / "bag"), "csv": str(out_dir / "estimates.csv"),
                    "plot": str(out_dir / "track.png") if plot and log.count else None},
    }
    if smoothing is not None:
        summary["smoothing"] = {**smoothing.summary(track), "truth": metrics_smoothed}
    if plot and log.count:
        plot_track(out_dir / "track.png", log, fixes_ned, truth[:, 0], tx,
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
