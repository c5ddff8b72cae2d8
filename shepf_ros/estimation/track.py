"""When a track is lost: the rule that restarts the filter from a fix the outlier gate refuses.

A track is *lost* when ``track_loss_fixes`` fixes in a row are refused by the outlier gate, or
when refused fixes in a row (at least two) span ``track_loss_s`` seconds (sparse fixes); 0
turns either rule off. The pipeline then restarts the filter from the fix that showed the loss.
"""
from __future__ import annotations


class TrackLoss:
    """Counts the fixes refused by the outlier gate in a row.

    ``fixes``: refused fixes in a row that lose the track (0 = never); ``span_s`` [s]: the span
    of refused fixes in a row that loses it (0 = never).
    """

    def __init__(self, fixes: int, span_s: float):
        self.fixes = fixes
        self.span_s = span_s
        self._gated = 0  # consecutive fixes refused by the gate
        self._gated_since = 0.0  # stamp [s] of the first of them

    def lost(self, t: float, gated: bool) -> bool:
        """Record the fix of the step at ``t`` [s], refused by the gate or not; True when it
        shows that the track is lost."""
        self._gated = self._gated + 1 if gated else 0
        if self._gated == 1:
            self._gated_since = t
        by_count = self.fixes and self._gated >= self.fixes
        by_time = self.span_s and self._gated >= 2 and t - self._gated_since >= self.span_s
        return bool(by_count or by_time)

    def clear(self) -> None:
        """Forget the refused fixes (the filter stopped)."""
        self._gated = 0
