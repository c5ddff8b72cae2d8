"""Online (streaming) replay metrics: the comparison with the truth and with the fixes, and the
decimated track kept for the plot, in memory that does not grow with the recording's length.

The batch functions of :mod:`shepf_ros.io.replay.outputs` (:func:`~.outputs.truth_metrics`,
:func:`~.outputs.fix_follow_rms`) are the reference: the classes here give the same numbers
within float rounding (running sums are compensated, Neumaier; the batch mean sums pairwise),
for estimates, truth and fixes in time order, as a replay gives them:

- :class:`TruthComparison`: RMSE of the estimates against the truth interpolated at their
  times (psi through the unwrapped truth azimuth, the error wrapped), the MAP-mode accuracy,
  the number compared. The truth is converted to the estimator's frame per sample
  (:func:`~.outputs.truth_in_model_frame`'s conversion; psi from the non-uniform central
  difference of ``np.gradient``, which for equally spaced samples differs from numpy's
  uniform formula by rounding only).
- :class:`~.fix_follow.FixFollow` (:mod:`.fix_follow`): horizontal RMS distance between each fix
  and the estimate interpolated at its stamp.
- :class:`~.decimated.Decimated` (:mod:`.decimated`): a bounded buffer of rows for ``track.png``.

What they share (the horizon, the running sum, numpy's formulas one sample at a time) is in
:mod:`.incremental_math`.

Memory: estimates wait (:attr:`TruthComparison.pending`) only until the truth has passed their
time, and the truth, mode and fix windows hold only what later estimates can still need, so
each holds a few samples while the streams interleave. When one stream stalls (no estimate or
no truth for a long time), :data:`~.incremental_math.HORIZON_S` bounds the windows: what is older than the
newest record time minus the horizon is settled with the data at hand (a pending estimate whose
truth has not come within the horizon is not compared; the batch comparison would have
interpolated the truth across that gap).
"""
from __future__ import annotations

import math
from collections import Counter, deque

import numpy as np

from shepf_ros.core import geodesy
from shepf_ros.core.frames import wrap_2pi
from shepf_ros.io.replay.incremental_math import HORIZON_S, RunningSum, gradient, interp, slope

TWO_PI = 2.0 * np.pi  # np.unwrap's period


class _Pose:
    """One truth sample: stamp, raw (truth frame) and model-frame values, unwrapped psi."""

    __slots__ = ("t", "raw", "ned", "psi", "up")

    def __init__(self, t, raw):
        self.t = t
        self.raw = raw  # (n, e, d, psi) in the truth's tangent plane
        self.ned = None  # (n, e, d) in the estimator's frame, once the frame is known
        self.psi = None  # psi in the estimator's frame (needs the next sample when converted)
        self.up = None  # psi unwrapped along the truth (np.unwrap), once psi is known


class TruthComparison:
    """The estimates against the recorded truth, accumulated online (see the module docstring).

    Feed :meth:`add_pose`, :meth:`add_mode`, :meth:`add_estimate` in arrival order, the record
    clocks with :meth:`advance`, the frame with :meth:`set_frame` once the datum is known
    (before the first estimate), then :meth:`result` gives :func:`~.outputs.truth_metrics`'s
    dict. Holds no per-estimate or per-sample containers beyond the bounded windows.
    ``wait_for_modes`` false (a recording without ``/truth/mode``): estimates need not wait
    for the record clock to pass them.
    """

    def __init__(self, mode_names: tuple[str, ...], wait_for_modes: bool = True):
        self.mode_names = mode_names  # the estimator's, indexed by the MAP mode
        self.poses: deque[_Pose] = deque()  # window: the left bracket of the next estimate on
        self.modes: deque[tuple[float, str]] = deque()  # window: the mode at the next estimate on
        self.pending: deque[tuple[float, float, float, float, float, int]] = deque()
        self.n_poses = 0
        self.first_pose_t: float | None = None
        self.first_mode: str | None = None
        self.truth_mode_names: set[str] = set()  # every mode name the recording's truth gave
        self.convert = None  # x_tp (4,) -> (n, e, d) in the model frame; None: the recorded frame
        self.framed = False
        self._unwrap_prev: _Pose | None = None  # the last pose whose unwrapped psi is known
        self._unwrap_c = 0.0  # np.unwrap's cumulative correction
        self.compared = 0
        self.sq = [RunningSum() for _ in range(4)]  # n, e, d [m^2], psi [deg^2]
        self.matches = 0
        self.waiting_mode: Counter[str] = Counter()  # estimated modes before the first true mode
        self.clock = -math.inf  # newest record time [s]
        self.stamp_clock = -math.inf  # newest input stamp [s]
        self.wait_for_modes = wait_for_modes
        self.done = False

    # ---------------------------------------------------------------------------- inputs
    def set_frame(self, truth_datum: geodesy.Datum | None, datum: geodesy.Datum, projection: str) -> None:
        """The estimator's frame (``datum``, ``projection``) and the truth's datum."""
        if self.framed:
            return
        truth_datum = truth_datum or datum
        self.framed = True
        if not (projection == "tangent_plane" and truth_datum == datum):
            from shepf_ros.io.replay.outputs import to_model_ned

            def convert(x):
                lat, lon, h = geodesy.ned_to_geodetic(x[0], x[1], x[2], truth_datum)
                n, e, d = to_model_ned(lat, lon, h, datum, projection)
                return float(n), float(e), float(d)

            self.convert = convert
        for i in range(len(self.poses)):
            self._frame_pose(i)
        self._settle()

    def add_pose(self, t: float, x_tp) -> None:
        p = _Pose(float(t), tuple(float(v) for v in x_tp))
        if self.first_pose_t is None:
            self.first_pose_t = p.t
        self.n_poses += 1
        self.poses.append(p)
        if self.framed:
            self._frame_pose(len(self.poses) - 1)
        self._settle()

    def add_mode(self, t: float, name: str) -> None:
        if self.first_mode is None:
            self.first_mode = name
            self.matches += self.waiting_mode[name]
            self.waiting_mode.clear()
        self.modes.append((float(t), name))
        self.truth_mode_names.add(name)
        self._settle()

    def add_estimate(self, t: float, x, map_mode: int) -> None:
        self.pending.append((float(t), float(x[0]), float(x[1]), float(x[2]), float(x[3]), int(map_mode)))
        self._settle()

    def advance(self, clock_s: float, stamp_s: float | None = None) -> None:
        """The newest record time [s] (every mode sample up to it has been given) and the
        newest input stamp [s] (the horizon's clock)."""
        if stamp_s is not None and stamp_s > self.stamp_clock:
            self.stamp_clock = stamp_s
            self._prune()
        if clock_s > self.clock:
            self.clock = clock_s
            if self.pending:
                self._settle()

    # ------------------------------------------------------------------------- the frame
    def _frame_pose(self, i: int) -> None:
        """Model-frame values of pose ``i`` of the window, and psi of ``i - 1`` when converting."""
        p = self.poses[i]
        if self.convert is None:
            p.ned, p.psi = p.raw[:3], p.raw[3]
            self._unwrap()
            return
        p.ned = self.convert(p.raw)
        if i >= 1:
            self._converted_psi(i - 1)

    def _converted_psi(self, i: int, last: bool = False) -> None:
        """psi of pose ``i``: the azimuth of the converted track (``np.gradient``)."""
        p = self.poses[i]
        if p.psi is not None:
            return
        prev = self.poses[i - 1] if i >= 1 else None
        nxt = None if last else self.poses[i + 1]
        if prev is not None and prev.ned is None:
            prev = None
        if nxt is None and prev is None:  # a single truth sample: psi as recorded
            p.psi = p.raw[3]
        elif nxt is None:
            dn = slope(prev.ned[0], p.ned[0], prev.t, p.t)
            de = slope(prev.ned[1], p.ned[1], prev.t, p.t)
            p.psi = float(wrap_2pi(np.arctan2(de, dn)))
        elif prev is None:
            dn = slope(p.ned[0], nxt.ned[0], p.t, nxt.t)
            de = slope(p.ned[1], nxt.ned[1], p.t, nxt.t)
            p.psi = float(wrap_2pi(np.arctan2(de, dn)))
        else:
            dn = gradient(prev.ned[0], p.ned[0], nxt.ned[0], prev.t, p.t, nxt.t)
            de = gradient(prev.ned[1], p.ned[1], nxt.ned[1], prev.t, p.t, nxt.t)
            p.psi = float(wrap_2pi(np.arctan2(de, dn)))
        self._unwrap()

    def _unwrap(self) -> None:
        """Unwrapped psi (``np.unwrap``'s arithmetic) of the poses whose psi became known."""
        for p in self.poses:
            if p.up is not None:
                continue
            if p.psi is None:
                return
            q = self._unwrap_prev
            if q is not None:
                dd = p.psi - q.psi
                ddmod = (dd + np.pi) % TWO_PI - np.pi
                if ddmod == -np.pi and dd > 0:
                    ddmod = np.pi
                corr = 0.0 if abs(dd) < np.pi else ddmod - dd
                self._unwrap_c += corr
            p.up = p.psi + self._unwrap_c if q is not None else p.psi
            self._unwrap_prev = p

    # ---------------------------------------------------------------------- comparisons
    def _settle(self, final: bool = False) -> None:
        """Compare the pending estimates whose truth and mode are known."""
        while self.pending:
            est = self.pending[0]
            t = est[0]
            if self.first_pose_t is not None and t < self.first_pose_t:
                self.pending.popleft()  # before the truth: not compared
                continue
            if not final and self.wait_for_modes and not self.clock > t:
                return  # a mode sample at or before t may still come
            if not self._compare(est, final):
                if not final:
                    return
            self.pending.popleft()

    def _compare(self, est, final: bool) -> bool:
        """Compare ``est`` if its truth bracket is known; False to wait (or, final, drop)."""
        t = est[0]
        poses = self.poses
        if not poses or not self.framed:
            return False
        j = 0  # the left bracket: the last pose at or before t
        while j + 1 < len(poses) and poses[j + 1].t <= t:
            j += 1
        while j >= 1 and poses[0].up is not None and poses[1].psi is not None:
            poses.popleft()  # no later estimate needs it (estimates come in time order)
            j -= 1
        left = poses[j]
        if j + 1 < len(poses):
            right = poses[j + 1]
            if right.psi is None and final:
                self._converted_psi(j + 1, last=j + 2 == len(poses))
            if left.up is None or right.up is None:
                return False
            ref = [interp(t, left.t, right.t, left.ned[i], right.ned[i]) for i in range(3)]
            ref.append(interp(t, left.t, right.t, left.up, right.up))
        elif final and t == left.t and self.n_poses >= 2 and left.up is not None:
            ref = [*left.ned, left.up]
        else:
            return False
        self.compared += 1
        for i in range(3):
            self.sq[i].add((est[1 + i] - ref[i]) ** 2)
        dpsi = math.degrees(float(np.angle(np.exp(1j * (est[4] - ref[3])))))
        self.sq[3].add(dpsi * dpsi)
        name = self.mode_names[est[5]]
        while len(self.modes) >= 2 and self.modes[1][0] <= t:
            self.modes.popleft()
        if self.modes and self.modes[0][0] <= t:  # else every mode sample is later: the first
            self.matches += self.modes[0][1] == name
        elif self.first_mode is not None:
            self.matches += self.first_mode == name
        else:
            self.waiting_mode[name] += 1
        return True

    def _prune(self) -> None:
        """Settle what is older than the horizon and drop the samples no estimate can need."""
        cut = self.stamp_clock - HORIZON_S
        while self.pending and self.pending[0][0] < cut:
            est = self.pending.popleft()
            if self.framed:
                self._compare(est, final=False)
        poses = self.poses
        while len(poses) >= 3 and poses[2].t <= cut and (poses[1].psi is not None or not self.framed):
            poses.popleft()  # unframed: the unwrap then starts later (a 2 pi multiple: rounding)
        while len(self.modes) >= 2 and self.modes[1][0] <= cut:
            self.modes.popleft()

    # ----------------------------------------------------------------------------- result
    def result(self) -> dict:
        """:func:`~.outputs.truth_metrics`'s dict (empty without at least two truth samples)."""
        if not self.done:
            self.done = True
            if self.framed and self.poses:
                last = len(self.poses) - 1
                if self.convert is not None:
                    self._converted_psi(last, last=True)
            self._settle(final=True)
        if self.n_poses < 2 or self.compared == 0:
            return {}
        k = self.compared
        rmse = [math.sqrt(s.value / k) for s in self.sq]
        out = {"compared": k, "rmse_n_m": rmse[0], "rmse_e_m": rmse[1], "rmse_d_m": rmse[2],
               "rmse_psi_deg": rmse[3]}
        if self.first_mode is not None:
            out.update(mode_agreement(self.matches / k, self.mode_names, self.truth_mode_names))
        return out


def mode_agreement(share: float, mode_names, truth_mode_names) -> dict:
    """``{"mode_accuracy": share}`` (the share of estimates whose MAP mode is the truth's), or
    ``{"modes_not_comparable": True}`` when no truth mode name is one of the model's (the demo
    replayed with ``--model aircraft``: its modes have other names, so every comparison fails)."""
    if not set(truth_mode_names) & set(mode_names):
        return {"modes_not_comparable": True}
    return {"mode_accuracy": share}
