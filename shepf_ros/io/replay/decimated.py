"""The bounded, evenly thinned row buffer behind ``track.png`` (:mod:`shepf_ros.io.replay.metrics`)."""
from __future__ import annotations

import numpy as np

PLOT_ROWS = 8192  # the plot buffers' capacity (rows): the demo's 7,059 estimates are kept whole


class Decimated:
    """At most ``capacity`` rows (tuples) for the plot, evenly thinned: when full, every second
    row is dropped and from then on only every ``stride``-th row is kept (the stride doubles).
    A recording shorter than ``capacity`` rows is kept whole; a longer one at a stride of
    2^k rows plus the last row, so a short excursion (under ``stride`` rows) may not show."""

    def __init__(self, capacity: int | None = None):
        self.capacity = capacity or PLOT_ROWS
        self.rows: list[tuple] = []
        self.stride = 1
        self.seen = 0
        self.last: tuple | None = None  # the newest row when it was not kept

    def add(self, row: tuple) -> None:
        if self.seen % self.stride == 0:
            self.rows.append(row)
            self.last = None
            if len(self.rows) >= self.capacity:
                self.rows = self.rows[::2]
                self.stride *= 2
                self.last = None if self.rows[-1] is row else row
        else:
            self.last = row
        self.seen += 1

    def array(self, width: int) -> np.ndarray:
        rows = self.rows if self.last is None else [*self.rows, self.last]
        return np.asarray(rows, dtype=float).reshape(-1, width)

    def __len__(self) -> int:
        return self.seen
