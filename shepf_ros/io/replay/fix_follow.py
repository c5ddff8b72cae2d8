"""The online comparison of the estimates with the fixes (:mod:`shepf_ros.io.replay.metrics`)."""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from shepf_ros.io.replay.incremental_math import HORIZON_S, RunningSum, interp

RECENT_ESTIMATES = 8192  # estimates kept for late fixes (FixFollow), ~14 min at 10 Hz


class FixFollow:
    """Horizontal RMS distance [m] between the fixes and the estimates interpolated at their
    stamps (:func:`~.outputs.fix_follow_rms`), online. A fix waits for the next estimate; the
    last :data:`RECENT_ESTIMATES` estimates are kept (a preallocated ring) for a fix that comes
    after them (a stamp older than the record order, e.g. a late receiver); a fix older still
    is not compared. ``to_ned`` puts a fix, ``estimate_ne`` an estimate interpolated at its stamp,
    into the frame they are compared in (set by the caller with the datum; per fix, not per
    estimate: estimates come ~10x as often)."""

    def __init__(self):
        self.pending: deque[tuple] = deque()  # fixes (t, lat, lon, alt) after the last estimate
        self.ring = np.empty((RECENT_ESTIMATES, 4))  # estimates (t, n, e, d), in time order from head
        self.head = 0  # the next row to write
        self.count_est = 0
        self.last: tuple[float, float, float, float] | None = None
        self.first_t: float | None = None  # the first estimate's stamp
        self.sq = RunningSum()
        self.count = 0
        self.to_ned = None  # (lat, lon, alt) -> (n, e) in the frame of the comparison, with the datum
        self.estimate_ne = _horizontal_as_is  # (n, e, d) of an estimate -> (n, e) in that frame

    def add_fix(self, t: float, lat: float, lon: float, alt: float) -> None:
        f = (float(t), lat, lon, alt)
        if self.last is None or f[0] >= self.last[0]:
            self.pending.append(f)
            if self.last is not None:
                while len(self.pending) > 1 and self.pending[0][0] < self.pending[-1][0] - HORIZON_S:
                    self.pending.popleft()  # a stalled estimator: bounded
            return
        if f[0] < self.first_t:
            return  # before the first estimate: not compared
        rows = self._recent()  # a late fix: the estimates around it
        k = int(np.searchsorted(rows[:, 0], f[0], side="right")) - 1
        if k >= 0:
            self._between(f, tuple(rows[k]), tuple(rows[k + 1]))

    def _recent(self) -> np.ndarray:
        if self.count_est < RECENT_ESTIMATES:
            return self.ring[:self.count_est]
        return np.concatenate([self.ring[self.head:], self.ring[:self.head]])

    def add_estimate(self, t: float, n: float, e: float, d: float = 0.0) -> None:
        est = (float(t), float(n), float(e), float(d))
        if self.last is None:
            self.first_t = est[0]
            while self.pending and self.pending[0][0] < est[0]:
                self.pending.popleft()  # before the first estimate: not compared
        else:
            while self.pending and self.pending[0][0] < est[0]:
                self._between(self.pending.popleft(), self.last, est)
        self.last = est
        self.ring[self.head] = est
        self.head = (self.head + 1) % RECENT_ESTIMATES
        self.count_est += 1

    def _between(self, f, a, b) -> None:
        """Fix ``f`` against the estimates ``a``, ``b`` around it (``np.interp``)."""
        if a[0] == b[0] or f[0] < a[0]:
            return
        self._add(f, *(interp(f[0], a[0], b[0], a[k], b[k]) for k in (1, 2, 3)))

    def _add(self, f, n: float, e: float, d: float) -> None:
        fn, fe = self.to_ned(f[1], f[2], f[3])
        n, e = self.estimate_ne(n, e, d)
        self.sq.add((n - fn) ** 2 + (e - fe) ** 2)
        self.count += 1

    def result(self) -> float:
        if self.last is not None:
            t, n, e, d = self.last
            while self.pending:  # a fix at the last estimate's stamp takes its value
                f = self.pending.popleft()
                if f[0] == t:
                    self._add(f, n, e, d)
        return math.sqrt(self.sq.value / self.count) if self.count else float("nan")


def _horizontal_as_is(n: float, e: float, d: float) -> tuple[float, float]:
    return n, e
