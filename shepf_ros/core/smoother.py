"""Smoothing the hybrid estimate: a recorder of the forward pass and the backward pass, for a whole
recording (:meth:`SmoothingRecorder.smooth`) or a sliding window (:class:`FixedLagSmoother`).
Numpy only; the same backward pass serves the Gaussian methods and the particle method.

The forward pass gives a :class:`~.smoother_forward.Transition` per step (:mod:`.smoother_forward`);
the backward pass is in :mod:`.smoother_backward`.

**Recorder.** Per step and propagated mode it keeps the backward kernel of the unscented RTS
smoother (Saerkkae 2008), ``G_q = C_q (P_q^-)^-1`` and the conditional covariance
``Sigma_q = P0_q - G_q C_q^T`` of ``x_{k-1}`` given ``x_k`` (as a Cholesky factor), with the
means ``x0_q``, ``x_q^-`` and the column ``Lambda_:q``: ``2n`` doubles, ``n^2 + n (n + 1) / 2``
numbers of the chosen ``dtype`` (float32 by default: a factor, so always a covariance) and M
doubles per mode, whatever the number of particles. The filtered per-mode moments are kept for
the last step only (the backward pass starts there). A filter restart (``Transition.start``)
opens a new segment; segments are smoothed apart.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from .smoother_backward import Packing, backward_step
from .smoother_forward import Transition, group_moments
from .state import StateLayout


@dataclass
class SmoothedEstimate:
    """Smoothed estimate at ``t`` [s]: ``x`` (n,), ``P`` (n, n) (frame and layout of the
    filter's estimate), ``mode_probabilities`` (M,) in model-file order."""

    t: float
    x: np.ndarray
    P: np.ndarray
    mode_probabilities: np.ndarray
    mode_names: tuple[str, ...]
    state_names: tuple[str, ...]

    @property
    def map_mode(self) -> int:
        return int(np.argmax(self.mode_probabilities))

    @property
    def map_mode_name(self) -> str:
        return self.mode_names[self.map_mode]


class _Segment:
    """The steps of one filter run (between restarts) and the filtered modes of its last step."""

    def __init__(self):
        self.steps: deque[tuple[np.ndarray, np.ndarray]] = deque()
        self.terminal: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.ended = False


class SmoothingRecorder:
    """Keeps what the backward pass needs of every step (module docstring) and runs it.

    ``layout``: the state layout (angles); ``mode_names``: the model's modes; ``dtype`` of the
    kernels' matrices (float32 halves the memory; float64 for exact comparisons). Feed it with
    :meth:`add` (a time and a :class:`Transition`) or :meth:`add_estimate` (an ``Estimate`` of an
    estimator with ``record_transitions`` on; its ``transition`` is taken off it).
    """

    def __init__(self, layout: StateLayout, mode_names: Sequence[str], dtype=np.float32):
        self.layout = layout
        self.mode_names = tuple(mode_names)
        self.dtype = np.dtype(dtype)
        self._pack = Packing(layout.dim, len(self.mode_names))
        self.segments: list[_Segment] = []

    # -------------------------------------------------------------------- input
    def add(self, t: float, tr: Transition) -> None:
        if tr.start or not self.segments or self.segments[-1].ended:
            if self.segments:
                self.segments[-1].ended = True
            self.segments.append(_Segment())
        seg = self.segments[-1]
        seg.steps.append(self._pack.pack(float(t), tr, self.dtype))
        seg.terminal = (tr.x.copy(), tr.P.copy(), tr.alpha.copy())

    def add_estimate(self, est) -> None:
        tr = getattr(est, "transition", None)
        if tr is None:
            raise ValueError("estimate has no transition record: create the estimator with "
                             "record_transitions=True")
        self.add(est.t, tr)
        est.transition = None

    def end_segment(self) -> None:
        """The running filter stopped (its next step will have ``start``)."""
        if self.segments:
            self.segments[-1].ended = True

    @property
    def steps(self) -> int:
        return sum(len(s.steps) for s in self.segments)

    @property
    def nbytes(self) -> int:
        """Bytes of the stored arrays (numpy's per-array overhead, ~100 bytes a step, not included)."""
        return sum(a.nbytes + b.nbytes for s in self.segments for a, b in s.steps)

    # ------------------------------------------------------------------- output
    def iter_smoothed(self) -> Iterator[tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
        """``(t, x (n,), P (n, n), alpha (M,))`` of every recorded step, newest first."""
        for seg in reversed(self.segments):
            yield from _backward(seg, self._pack, self.layout)

    def smooth(self) -> list[SmoothedEstimate]:
        """Smoothed estimates of every recorded step, in time order."""
        out = [SmoothedEstimate(t, x, P, a, self.mode_names, self.layout.names)
               for t, x, P, a in self.iter_smoothed()]
        out.reverse()
        return out


def _backward(seg: _Segment, pack: Packing, layout: StateLayout):
    """The backward pass over one segment, newest step first (:mod:`.smoother_backward`)."""
    steps = seg.steps
    if not steps or seg.terminal is None:
        return
    x, P, alpha = seg.terminal
    alpha = np.where(np.isfinite(alpha) & (alpha > 0), alpha, 0.0)
    alpha = alpha / alpha.sum()
    live = np.flatnonzero(alpha > 0)
    xf, Pf, _ = group_moments(layout, x[live], P[live], alpha[live], np.zeros(live.size, int), 1)
    yield pack.t(steps[-1][0]), xf[0], Pf[0], alpha
    for i in range(len(steps) - 1, 0, -1):
        x, P, alpha, xf, Pf = backward_step(layout, pack.unpack(*steps[i]), x, P, alpha)
        yield pack.t(steps[i - 1][0]), xf, Pf, alpha


class FixedLagSmoother:
    """A sliding-window smoother: every recorded step is returned smoothed once the newest step
    is ``lag_s`` [s] later (or its filter run has ended), from a backward pass over the steps
    not yet returned. Memory: the window (``lag_s`` of steps)."""

    def __init__(self, layout: StateLayout, mode_names: Sequence[str], lag_s: float, dtype=np.float64):
        if not lag_s > 0:
            raise ValueError(f"lag_s must be > 0, got {lag_s}")
        self.lag_s = float(lag_s)
        self._rec = SmoothingRecorder(layout, mode_names, dtype)

    def add_estimate(self, est) -> None:
        self._rec.add_estimate(est)

    def add(self, t: float, tr: Transition) -> None:
        self._rec.add(t, tr)

    def end_segment(self) -> None:
        self._rec.end_segment()

    @property
    def window(self) -> int:
        """Steps held."""
        return self._rec.steps

    def pop_due(self) -> list[SmoothedEstimate]:
        """The smoothed estimates now due, in time order (each step once)."""
        rec, out = self._rec, list[SmoothedEstimate]()
        segs = rec.segments
        if not segs:
            return out
        t_new = rec._pack.t(segs[-1].steps[-1][0]) if segs[-1].steps else -math.inf
        for seg in list(segs):
            if not seg.steps:
                continue
            last_t = rec._pack.t(seg.steps[-1][0])
            cut = last_t if seg.ended else t_new - self.lag_s
            due = sum(1 for f64, _ in seg.steps if rec._pack.t(f64) <= cut)
            if due == 0:
                continue
            skip = len(seg.steps) - due  # the newest ones, not due
            got = []
            for k, (t, x, P, a) in enumerate(_backward(seg, rec._pack, rec.layout)):
                if k >= skip:
                    got.append(SmoothedEstimate(t, x, P, a, rec.mode_names, rec.layout.names))
            got.reverse()
            out += got
            for _ in range(due):
                seg.steps.popleft()
        self._rec.segments = [s for s in segs if s.steps or not s.ended]
        return out
