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
    """Time-sorted (stamp, value (3,), lag [s]) input samples; a sample's lag: how long before
    its stamp its value was the vehicle's (``samples.VelocitySample.lag_s``; 0 for a measurement)."""

    def __init__(self) -> None:
        self.stamps: list[float] = []
        self.values: list[np.ndarray] = []
        self.lags: list[float] = []

    def insert(self, stamp: float, value: np.ndarray, lag: float = 0.0) -> None:
        i = bisect.bisect_right(self.stamps, stamp)
        self.stamps.insert(i, stamp)
        self.values.insert(i, value)
        self.lags.insert(i, lag)

    def __len__(self) -> int:
        return len(self.stamps)

    def discard(self, stamp: float, value: np.ndarray) -> None:
        """Remove the sample of ``stamp`` whose value equals ``value`` (nothing if none)."""
        i = bisect.bisect_left(self.stamps, stamp)
        while i < len(self.stamps) and self.stamps[i] == stamp:
            if np.array_equal(self.values[i], value):
                del self.stamps[i], self.values[i], self.lags[i]
                return
            i += 1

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
        else:
            value = self._value_after(i, t_a, hi)
            j0, j1 = (i, i + 1) if i + 1 < hi else (i - 1, i)
        slope = np.zeros(3)
        while j0 > 0 and j1 < hi and self.stamps[j1] - self.stamps[j0] < MIN_SLOPE_SPAN_S:
            j0 -= 1
        if 0 <= j0 and j1 < hi:
            ds = self.stamps[j1] - self.stamps[j0]
            if MIN_SLOPE_SPAN_S <= ds <= max_gap:
                slope = (self.values[j1] - self.values[j0]) / ds
        return np.array(value, dtype=float), slope

    def lag_at(self, t_a: float, t_b: float) -> float:
        """Lag [s] of the value read at ``t_a`` from the samples stamped <= ``t_b`` (as
        :meth:`evaluate` reads the value: interpolated between the samples around t_a, else the
        held sample's); 0 without samples."""
        hi = bisect.bisect_right(self.stamps, t_b)
        if hi == 0:
            return 0.0
        i = bisect.bisect_right(self.stamps, t_a, 0, hi) - 1
        if i < 0:
            return self.lags[0]
        frac = self._share(i, t_a, hi)
        return self.lags[i] if frac == 0.0 else self.lags[i] + frac * (self.lags[i + 1] - self.lags[i])

    def integral(self, t0: float, t1: float, t_b: float, max_gap: float) -> np.ndarray | None:
        """Integral (3,) of the series from ``t0`` to ``t1`` (t0 <= t1) [value * s], from the
        samples stamped <= ``t_b``: trapezoids between samples, the last sample held after it.
        None unless the samples cover [t0, t1] without a hole: one at or before t0, none more
        than ``max_gap`` apart inside, and the last no more than ``max_gap`` before t1."""
        hi = bisect.bisect_right(self.stamps, t_b)
        i0 = bisect.bisect_right(self.stamps, t0, 0, hi) - 1  # the sample at or before t0
        i1 = bisect.bisect_right(self.stamps, t1, 0, hi)  # after the last sample at or before t1
        if i0 < 0 or t1 - self.stamps[i1 - 1] > max_gap:
            return None
        dt = np.diff([t0, *self.stamps[i0 + 1:i1], t1])  # (K-1,) between the knots
        if dt.max() > max_gap:
            return None
        ys = np.array([self._value_after(i0, t0, hi), *self.values[i0 + 1:i1],
                       self._value_after(i1 - 1, t1, hi)])  # (K, 3)
        return 0.5 * (dt[:, None] * (ys[1:] + ys[:-1])).sum(axis=0)

    def _value_after(self, i: int, t: float, hi: int) -> np.ndarray:
        """Value (3,) at ``t`` from sample ``i``, the last at or before it: interpolated to sample
        i + 1 when that is below ``hi``, else held."""
        frac = self._share(i, t, hi)
        if frac == 0.0:
            return self.values[i]
        return self.values[i] + frac * (self.values[i + 1] - self.values[i])

    def _share(self, i: int, t: float, hi: int) -> float:
        """How far ``t`` is from sample ``i`` towards sample i + 1 (0 to 1; 0 when i + 1 is not
        below ``hi``: the sample is held)."""
        if i + 1 >= hi:
            return 0.0
        ds = self.stamps[i + 1] - self.stamps[i]
        return (t - self.stamps[i]) / ds if ds > 0 else 1.0

    def prune_before(self, t: float) -> None:
        """Drop samples no longer needed by steps starting at or after ``t``: keep the two at or
        before it, and every sample back to the newest at or before ``MIN_SLOPE_SPAN_S`` before
        the last of them (a slope's pair widened back: :meth:`evaluate`), so that a step reads
        the same slope however often the samples were pruned."""
        hi = bisect.bisect_right(self.stamps, t)
        if hi == 0:
            return
        widened = bisect.bisect_right(self.stamps, self.stamps[hi - 1] - MIN_SLOPE_SPAN_S) - 1
        i = min(hi - 2, widened)
        if i > 0:
            del self.stamps[:i]
            del self.values[:i]
            del self.lags[:i]
