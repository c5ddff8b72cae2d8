"""The live loop of the tracker without ROS: the node runs it, and the benchmark measures it.

:class:`LiveFeed` reads a source in a thread (frames into an inbox, with their arrival time);
:meth:`LiveFeed.cycle` feeds the inbox to the :class:`~.tracker.AdsbTracker` for at most a
time budget (a flood leaves the caller responsive; the rest waits for the next cycle), then
advances every track to the newest reception time carried on by the wall clock since that
frame arrived (times ``rate`` for a paced recording; not at all for one read as fast as
possible), and returns the new estimates. :meth:`LiveFeed.delivered` records, for an estimate
of a fix, the time from its frame's arrival to its delivery [s] (:attr:`latencies`).
"""
from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Callable

from .files import FileSource, SourceError, paced
from .tracker import AdsbTracker, TrackEstimate

LATENCY_WINDOW = 2000  # latencies kept [count]


class LiveFeed:
    """Source -> inbox (thread) -> tracker (:meth:`cycle`); see the module docstring."""

    def __init__(self, tracker: AdsbTracker, source, rate: float, log: Callable[[str], None],
                 stop: threading.Event) -> None:
        self.tracker, self.source, self.rate, self.log = tracker, source, rate, log
        self.stop = stop
        self.inbox: collections.deque = collections.deque()  # (frame, arrival monotonic [s])
        self.latencies: collections.deque = collections.deque(maxlen=LATENCY_WINDOW)
        self.source_error: str | None = None
        self.finished = False  # a recording's end was read
        self._arrivals: dict[float, float] = {}  # frame stamp -> arrival monotonic [s]
        self._newest_wall = time.monotonic()
        self._thread = threading.Thread(target=self._read, name="adsb-reader", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self.stop.set()
        self._thread.join(timeout=1.0)

    def _read(self) -> None:
        frames = self.source.frames()
        if isinstance(self.source, FileSource):
            frames = paced(frames, self.rate)
        try:
            for frame in frames:
                if frame is not None:
                    self.inbox.append((frame, time.monotonic()))
                if self.stop.is_set():
                    return
        except SourceError as exc:
            self.source_error = str(exc)
            self.log(self.source_error)
            return
        self.finished = True

    def cycle(self, budget_s: float) -> list[TrackEstimate]:
        """Feed the inbox for at most ``budget_s`` [s], advance, return the new estimates."""
        tracker, out = self.tracker, []
        deadline = time.monotonic() + budget_s
        while self.inbox and time.monotonic() < deadline:
            frame, arrival = self.inbox.popleft()
            self._arrivals[frame.stamp] = arrival
            self._newest_wall = arrival
            out += tracker.process(frame)
        if math.isfinite(tracker.newest) and not self.inbox:
            paced_file = isinstance(self.source, FileSource)
            carry = 0.0 if paced_file and self.rate == 0 else (time.monotonic() - self._newest_wall) * (
                self.rate if paced_file else 1.0)
            out += tracker.advance(tracker.newest + carry)
        if len(self._arrivals) > 10 * LATENCY_WINDOW:  # stamps that gave no estimate of a fix
            horizon = tracker.newest - 2.0 * (tracker.params.latency_s + 1.0)
            self._arrivals = {t: a for t, a in self._arrivals.items() if t >= horizon}
        return out

    def delivered(self, item: TrackEstimate) -> float | None:
        """Record the latency [s] of an estimate just delivered (published), if it is a fix's."""
        arrival = self._arrivals.pop(item.estimate.t, None)
        if arrival is None or "fix" not in item.estimate.diagnostics.get("source", ""):
            return None
        latency = time.monotonic() - arrival
        self.latencies.append(latency)
        return latency
