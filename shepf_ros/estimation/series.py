"""A time-sorted series of (stamp, value (3,)) input samples (velocity or IMU acceleration) and
how the pipeline reads it: interpolated between samples, held after the last one."""
from __future__ import annotations

import bisect

import numpy as np

# [s] the shortest time between the two samples a slope is taken from: a pair closer than this
# is widened back to an earlier sample. Two velocities from different sources (the receiver's
# and one derived from the fixes) can be stamped microseconds apart and disagree by metres per
# second; their quotient (1e5 m/s^2 on a real ADS-B climb) taken as the step's acceleration
# moved the track 38 km in one step. Over 0.2 s a 1 m/s disagreement is 5 m/s^2 at most.
MIN_SLOPE_SPAN_S = 0.2


class InputSeries:
    """Time-sorted (stamp, value (3,)) input samples."""

    def __init__(self) -> None:
        self.stamps: list[float] = []
        self.values: list[np.ndarray] = []

    def insert(self, stamp: float, value: np.ndarray) -> None:
        i = bisect.bisect_right(self.stamps, stamp)
        self.stamps.insert(i, stamp)
        self.values.insert(i, value)

    def __len__(self) -> int:
        return len(self.stamps)

    def latest_at(self, t: float) -> float | None:
        """Stamp of the newest sample at or before ``t``, None if none."""
        hi = bisect.bisect_right(self.stamps, t)
        return self.stamps[hi - 1] if hi else None

    def newest_value(self, t: float) -> np.ndarray | None:
        """Value (3,) of the newest sample at or before ``t``, None if none."""
        hi = bisect.bisect_right(self.stamps, t)
        return self.values[hi - 1] if hi else None

    def evaluate(self, t_a: float, t_b: float, max_gap: float):
        """Value at ``t_a`` and slope, from the samples stamped <= ``t_b`` (interpolate, else hold).

        Returns (value (3,), slope (3,)) or None without samples; the slope comes from the two
        samples around ``t_a`` (the last two when holding; the first of them moved back to an
        earlier sample while they are less than :data:`MIN_SLOPE_SPAN_S` apart; zero if they are
        more than ``max_gap`` or, with no earlier sample, less than that apart)."""
        hi = bisect.bisect_right(self.stamps, t_b)
        if hi == 0:
            return None
        i = bisect.bisect_right(self.stamps, t_a, 0, hi) - 1
        if i < 0:  # t_a before the first sample: hold it backwards
            j0, j1, value = 0, 1, self.values[0]
        elif i + 1 < hi:
            j0, j1 = i, i + 1
            ds = self.stamps[j1] - self.stamps[j0]
            frac = (t_a - self.stamps[j0]) / ds if ds > 0 else 1.0
            value = self.values[j0] + frac * (self.values[j1] - self.values[j0])
        else:
            j0, j1, value = i - 1, i, self.values[i]
        slope = np.zeros(3)
        while j0 > 0 and j1 < hi and self.stamps[j1] - self.stamps[j0] < MIN_SLOPE_SPAN_S:
            j0 -= 1
        if 0 <= j0 and j1 < hi:
            ds = self.stamps[j1] - self.stamps[j0]
            if MIN_SLOPE_SPAN_S <= ds <= max_gap:
                slope = (self.values[j1] - self.values[j0]) / ds
        return np.array(value, dtype=float), slope

    def prune_before(self, t: float) -> None:
        """Drop samples no longer needed by steps starting at or after ``t`` (keeps two before)."""
        i = bisect.bisect_right(self.stamps, t) - 2
        if i > 0:
            del self.stamps[:i]
            del self.values[:i]
