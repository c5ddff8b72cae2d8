"""The node's processing horizon under a simulated clock, held back in wall-clock time too.

``latency_s`` is how long a sample may arrive after its stamp. Live, the node clock is the
wall clock and the pipeline's horizon ``now - latency_s`` is the whole rule. Under
``use_sim_time`` at R times real speed (``ros2 bag play --clock -r 10``), ``latency_s`` of
sim time is only ``latency_s / R`` of wall time, while the delays a message meets on its way
(DDS, a busy CPU, the executor) are wall-clock delays: at 10x on a loaded machine samples
arrived "late" by the hundred and the filter restarted. :class:`WallClockHorizon` keeps the
recent (wall, sim) readings of the clock and gives the sim time the clock showed
``latency_s`` of wall time ago; the node processes up to the earlier of that and ``now -
latency_s``, so a sample gets ``latency_s`` in both clocks. The estimates are the same (they
depend on stamps only); they come out later in sim time at fast playback. A slower-than-real
playback keeps the sim-time wait, which is then the longer one.
"""
from __future__ import annotations

import math
from collections import deque


class WallClockHorizon:
    """Sim time as the clock showed it ``wait_s`` of wall time ago."""

    def __init__(self, wait_s: float):
        self.wait_s = wait_s
        self._readings: deque[tuple[float, float]] = deque()  # (wall [s], sim [s]), oldest first

    def observe(self, wall: float, sim: float) -> None:
        """Note that the clock read ``sim`` at wall time ``wall`` (monotonic)."""
        if self._readings and sim < self._readings[-1][1]:
            self._readings.clear()  # the clock went back (a bag loop): start again
        self._readings.append((wall, sim))
        # keep the newest reading at or before wall - wait_s, and everything after it
        while len(self._readings) >= 2 and self._readings[1][0] <= wall - self.wait_s:
            self._readings.popleft()

    def sim_at(self, wall: float) -> float:
        """The sim time the clock showed at ``wall - wait_s`` (the newest reading at or before
        it; readings come at or after the clock reached them, so this never runs ahead);
        -inf before the first reading that old."""
        if not self._readings or self._readings[0][0] > wall - self.wait_s:
            return -math.inf
        return self._readings[0][1]
