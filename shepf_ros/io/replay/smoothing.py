"""``shepf-replay --smooth``: the whole recording smoothed after the forward pass.

During the pass every estimate's step record goes into a :class:`core.smoother.SmoothingRecorder`
(bounded per-step summaries, float32 kernels). After it, the backward pass runs once and its
results go to the output bag (``/shepf/smoothed_pose`` PoseWithCovarianceStamped in the estimates'
frame, ``/shepf/smoothed_mode_probabilities`` Float64MultiArray, one of each per estimate, at the
estimate's stamp), to extra ``smoothed_*`` columns of ``estimates.csv`` (rewritten in one
streamed pass) and to ``track.png``. The summary gets the smoother's numbers and the process's
peak memory.
"""
from __future__ import annotations

import csv
import math
import os
import resource
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shepf_ros.core.hold_bridge import bridge_holds
from shepf_ros.core.smoother import SmoothedEstimate, SmoothingRecorder
from shepf_ros.core.state import BASE_STATES
from shepf_ros.io import messages
from shepf_ros.io.bag import jazzy_typestore, seconds_to_ns
from shepf_ros.io.replay.outputs import OUT_SMOOTHED_POSE, OUT_SMOOTHED_PROBS


def peak_memory_mb() -> float:
    """Peak resident memory of this process [MB] (``ru_maxrss``, kB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@dataclass
class SmoothedTrack:
    """The smoothed estimates of a whole recording as arrays over its steps, in time order (the
    columns of ``estimates.csv`` and the metrics; :meth:`steps` gives them one step at a time):
    ``t`` (T,) [s], ``x`` (T, 4) n, e, d [m], psi [rad], ``P`` (T, 4, 4), ``alpha`` (T, M) mode
    probabilities."""

    t: np.ndarray
    x: np.ndarray
    P: np.ndarray
    alpha: np.ndarray
    mode_names: tuple[str, ...]

    @property
    def map_mode(self) -> np.ndarray:
        return np.argmax(self.alpha, axis=1)

    def steps(self) -> list[SmoothedEstimate]:
        """Each smoothed step as the core's record of one (x (4,), P (4, 4): the base states),
        what the message builders and ``io.tables.output.estimates_frame`` read."""
        return [SmoothedEstimate(self.t[i], self.x[i], self.P[i], self.alpha[i], self.mode_names, BASE_STATES)
                for i in range(self.t.size)]


class ReplaySmoothing:
    """The recorder hook of a replay and the smoothed outputs."""

    def __init__(self, model, frame_id: str):
        self.recorder = SmoothingRecorder(model.layout, model.mode_names)
        self.frame_id = frame_id
        self.types = messages.MessageTypes.rosbags(jazzy_typestore())
        self.backward_s = math.nan
        self.holds = HoldRecord()

    def add(self, est) -> None:
        self.recorder.add_estimate(est)
        self.holds.add(est, len(self.recorder.segments))

    def finish(self, bag) -> SmoothedTrack | None:
        """Run the backward pass and write the smoothed messages to ``bag``; None without steps."""
        track = self.smoothed()
        if track is not None:
            for est in track.steps():
                stamp = seconds_to_ns(est.t)
                bag.write(OUT_SMOOTHED_POSE, stamp, messages.pose_msg(est, self.types, self.frame_id))
                bag.write(OUT_SMOOTHED_PROBS, stamp, messages.mode_probabilities_msg(est, self.types))
        return track

    def smoothed(self) -> SmoothedTrack | None:
        """Run the backward pass over the recorded steps; None without steps."""
        t0 = time.perf_counter()
        track = smoothed_track(self.recorder)
        if track is not None:
            track.x = self.holds.bridge(track.t, track.x)
        self.backward_s = time.perf_counter() - t0
        return track

    def summary(self, track: SmoothedTrack | None) -> dict:
        return {"steps": self.recorder.steps, "segments": len(self.recorder.segments),
                "stored_mb": self.recorder.nbytes / 2**20, "backward_s": self.backward_s,
                "peak_memory_mb": peak_memory_mb(), "estimates": 0 if track is None else int(track.t.size)}


class HoldRecord:
    """What :func:`core.hold_bridge.bridge_holds` needs of each step, in step order: how long its
    velocity was held, whether it used a fix, its filter run, the velocity it read."""

    def __init__(self):
        self.held_s: list[float] = []
        self.fix_used: list[bool] = []
        self.segment: list[int] = []
        self.v_read: list[np.ndarray] = []

    def add(self, est, segment: int) -> None:
        diag = est.diagnostics
        self.held_s.append(float(diag.get("held_s", 0.0)))
        used = "fix" in diag.get("source", "").split("+") and "fix" not in diag.get("refused", ())
        self.fix_used.append(used)
        self.segment.append(segment)
        self.v_read.append(np.asarray(est.v_ned, dtype=float)[:3])

    def bridge(self, t: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``x`` (T, 4) smoothed n, e, d, psi at the steps ``t`` (T,), bridged over the holds."""
        if len(self.held_s) != t.size:
            raise ValueError(f"{len(self.held_s)} steps recorded for {t.size} smoothed")
        return bridge_holds(t, x, np.array(self.v_read).reshape(-1, 3), np.array(self.held_s),
                            np.array(self.fix_used, dtype=bool), np.array(self.segment))


def smoothed_track(recorder: SmoothingRecorder) -> SmoothedTrack | None:
    """The backward pass over the steps ``recorder`` holds, in time order; None without steps."""
    T = recorder.steps
    if T == 0:
        return None
    M = len(recorder.mode_names)
    t, x, P, alpha = np.empty(T), np.empty((T, 4)), np.empty((T, 4, 4)), np.empty((T, M))
    for i, (ti, xi, Pi, ai) in zip(range(T - 1, -1, -1), recorder.iter_smoothed(), strict=True):
        t[i], x[i], P[i], alpha[i] = ti, xi[:4], Pi[:4, :4], ai
    return SmoothedTrack(t, x, P, alpha, recorder.mode_names)


def add_smoothed_columns(path: Path, track: SmoothedTrack) -> None:
    """Rewrite ``estimates.csv`` with the smoothed columns appended (row i: the i-th estimate;
    the rows and the smoothed estimates are the same steps, in the same order)."""
    names = ["smoothed_n_m", "smoothed_e_m", "smoothed_d_m", "smoothed_psi_deg", "smoothed_sigma_n_m",
             "smoothed_sigma_e_m", "smoothed_sigma_d_m", "smoothed_sigma_psi_deg", "smoothed_map_mode",
             *[f"smoothed_p_{m}" for m in track.mode_names]]
    tmp = path.with_suffix(".csv.tmp")
    with open(path, newline="") as src, open(tmp, "w", newline="") as dst:
        reader, writer = csv.reader(src), csv.writer(dst)
        writer.writerow(next(reader) + names)
        for i, row in enumerate(reader):
            if i >= track.t.size or abs(float(row[0]) - track.t[i]) > 1e-6:
                raise ValueError(f"estimates.csv row {i + 2} is not the smoothed step {i}")
            sig = np.sqrt(np.clip(np.diag(track.P[i]), 0.0, None))
            writer.writerow(row + [*(f"{v:.4f}" for v in track.x[i, :3]),
                                   f"{math.degrees(track.x[i, 3]):.4f}",
                                   *(f"{v:.4f}" for v in sig[:3]), f"{math.degrees(sig[3]):.4f}",
                                   track.mode_names[int(track.map_mode[i])],
                                   *(f"{p:.6f}" for p in track.alpha[i])])
    os.replace(tmp, path)
