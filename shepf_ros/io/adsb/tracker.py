"""One estimator per aircraft: the tracking engine of the node and of ``shepf-adsb``.

:class:`AdsbTracker` feeds frames through an :class:`~.receiver.AdsbReceiver` and gives each
aircraft (ICAO address) its own :class:`~shepf_ros.estimation.pipeline.EstimationPipeline` with
the packaged ``aircraft`` model (or ``model_file``; its ``process.timing`` replaced by
``position_timing``), created at the aircraft's first resolved position and dropped after
``silence_s`` without a frame. Every pipeline estimates in one frame, ``map_ned``: NED at the
receiver (``receiver``, else the first position seen, at its barometric altitude). Clock: stamp
time only. A frame ticks its own aircraft's pipeline at its reception time before its samples
are pushed (as ``EstimationPipeline.iter_run``), so an aircraft's track does not depend on the
other aircraft heard; :meth:`advance` ticks every pipeline (the newest reception time, carried
on by the caller between frames) and drops the silent ones (into :attr:`ended`); :meth:`finish`
flushes all. With ``smooth`` every track also records its steps for the smoother
(``Track.recorder``: memory grows with the track's length; ``shepf-adsb --smooth`` smooths a
track when it ends, the live node does not)."""
from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

from ...core.estimators import make_recording_estimator
from ...core.smoother import SmoothingRecorder
from ...core.types import Estimate
from ...estimation.model_and_datum import load_configured_model
from ...estimation.pipeline import EstimationPipeline
from ...estimation.samples import AltitudeSample, FixSample, VelocitySample
from .frames import Frame
from .params import AdsbParams
from .receiver import AdsbReceiver


@dataclass
class Track:
    """One aircraft's pipeline and what is known of it; stamps [s]."""

    icao24: str
    pipeline: EstimationPipeline
    callsign: str | None
    first_seen: float
    last_seen: float
    last_tick: float = -math.inf
    estimates: int = 0
    recorder: SmoothingRecorder | None = None  # the steps for the smoother (``smooth``)


@dataclass(frozen=True)
class TrackEstimate:
    """An estimate of aircraft ``icao24`` (``core.types.Estimate``, NED at the shared datum)."""

    icao24: str
    callsign: str | None
    estimate: Estimate


class AdsbTracker:
    """Frames in, per-aircraft estimates out (module docstring). ``stats`` counts tracks
    started / dropped; the receiver's counts are ``receiver.stats``."""

    def __init__(self, params: AdsbParams, model=None, smooth: bool = False) -> None:
        params.validate()
        self.params = params
        self.smooth = smooth
        model = model if model is not None else load_configured_model(params.estimator_params([0, 0, 0]))
        # frames are stamped at reception: the positions' age floor is the receiver's (params.py)
        self.model = dataclasses.replace(
            model, process=dataclasses.replace(model.process, timing=params.position_timing))
        ref = tuple(params.receiver[:2]) if params.receiver else None
        self.receiver = AdsbReceiver(params.position_rules(), ref, params.use_altitude_replies)
        self.datum: list[float] | None = list(params.receiver) if params.receiver else None
        self.tracks: dict[str, Track] = {}
        self.stats: Counter = Counter()
        self.newest = -math.inf  # newest reception time seen [s]
        self.ended: list[Track] = []  # tracks dropped since the caller last emptied this list
        self._waiting: dict[str, dict] = {}  # icao -> {kind: newest sample} before the first position

    @property
    def mode_names(self) -> tuple[str, ...]:
        return tuple(self.model.mode_names)

    def process(self, frame: Frame) -> list[TrackEstimate]:
        """Take one frame; the estimates its aircraft's pipeline gives at its stamp."""
        self.newest = max(self.newest, frame.stamp)
        decoded = self.receiver.receive(frame)
        if decoded is None:
            return []
        track = self.tracks.get(decoded.icao24)
        if track is None:
            if decoded.position is None:
                self._hold(decoded.icao24, decoded.samples)
                return []
            track = self._start(decoded.icao24, frame.stamp, decoded.samples)
        track.last_seen = max(track.last_seen, frame.stamp)
        track.callsign = decoded.callsign or track.callsign
        out = self._tick(track, frame.stamp)
        for sample in decoded.samples:
            track.pipeline.push(sample)
        return out

    def advance(self, now: float) -> list[TrackEstimate]:
        """Tick every pipeline at ``now`` [s] (stamp time); drop the aircraft silent for more
        than ``silence_s`` (after their last estimates)."""
        out: list[TrackEstimate] = []
        for icao, track in list(self.tracks.items()):
            out += self._tick(track, now)
            if now - track.last_seen > self.params.silence_s:
                self._drop(icao)
        for icao in [i for i, held in self._waiting.items() if now - held["seen"] > self.params.silence_s]:
            del self._waiting[icao]
            self.receiver.forget(icao)
        return out

    def finish(self) -> list[TrackEstimate]:
        """Flush every pipeline (the end of a recording); the tracks stay."""
        out: list[TrackEstimate] = []
        for track in self.tracks.values():
            out += self._tick(track, max(track.last_seen, track.last_tick) + self.params.latency_s)
        return out

    # ---------------------------------------------------------------------------------
    def _tick(self, track: Track, now: float) -> list[TrackEstimate]:
        if now <= track.last_tick:
            return []
        track.last_tick = now
        estimates = track.pipeline.tick(now)
        track.estimates += len(estimates)
        if track.recorder is not None:
            for estimate in estimates:
                track.recorder.add_estimate(estimate)
        return [TrackEstimate(track.icao24, track.callsign, e) for e in estimates]

    def _hold(self, icao: str, samples: Iterable) -> None:
        """Keep the newest velocity and altitude of an aircraft without a position yet: its
        pipeline starts with them (it needs a velocity, and a height for a surface fix)."""
        held = self._waiting.setdefault(icao, {"seen": -math.inf})
        for s in samples:
            held["velocity" if isinstance(s, VelocitySample) else "altitude"] = s
            held["seen"] = max(held["seen"], s.stamp)

    def _start(self, icao: str, stamp: float, samples: list) -> Track:
        if self.datum is None:
            fix = next(s for s in samples if isinstance(s, FixSample))
            alt = next((s.alt_m for s in samples if isinstance(s, AltitudeSample)), None)
            held_alt = self._waiting.get(icao, {}).get("altitude")
            if alt is None:
                alt = fix.alt_m if math.isfinite(fix.alt_m) else (held_alt.alt_m if held_alt else 0.0)
            self.datum = [fix.lat_deg, fix.lon_deg, float(alt)]
        factory = make_recording_estimator if self.smooth else None
        pipeline = EstimationPipeline(self.params.estimator_params(self.datum), self.model, factory)
        held = self._waiting.pop(icao, {})
        for kind in ("altitude", "velocity"):
            if kind in held and stamp - held[kind].stamp <= self.params.input_timeout_s:
                pipeline.push(held[kind])
        track = self.tracks[icao] = Track(icao, pipeline, None, stamp, stamp)
        if self.smooth:
            track.recorder = SmoothingRecorder(self.model.layout, self.model.mode_names)
        self.stats["tracks_started"] += 1
        return track

    def _drop(self, icao: str) -> None:
        self.ended.append(self.tracks.pop(icao))
        self.receiver.forget(icao)
        self.stats["tracks_dropped"] += 1
