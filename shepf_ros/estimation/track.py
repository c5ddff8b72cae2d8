"""When a track is lost: the rule that restarts the filter from a fix the outlier gate refuses.

A track is *lost* when ``track_loss_fixes`` fixes in a row are refused by the outlier gate, or
when refused fixes in a row (at least two) span ``track_loss_s`` seconds (sparse fixes); 0
turns either rule off. The pipeline then restarts the filter from the fix that showed the loss.

A start is *refuted* (``confirm_start``) when the first fix after it is refused: a filter that
has seen one fix cannot tell which of two fixes that disagree is the outlier, so it takes the
newer one (a restart from it) instead of keeping its start and refusing every fix until the
uncertainty has grown to reach them. Measured: the first state vector of a Swiss-day flight is
often a stale position, 1.4 km behind; kept, it held the track there for two rows (20 s)
(decisions.md E15).
"""
from __future__ import annotations


class TrackLoss:
    """Counts the fixes refused by the outlier gate in a row.

    ``fixes``: refused fixes in a row that lose the track (0 = never); ``span_s`` [s]: the span
    of refused fixes in a row that loses it (0 = never).
    """

    def __init__(self, fixes: int, span_s: float, confirm_start: bool = False):
        self.fixes = fixes
        self.span_s = span_s
        self.confirm_start = confirm_start
        self._gated = 0  # consecutive fixes refused by the gate
        self._gated_since = 0.0  # stamp [s] of the first of them
        self._confirmed = False  # a fix since the start was fused
        self.refuted = False  # the last loss was a start refuted by its first fix

    @property
    def confirmed(self) -> bool:
        """A fix since the start was fused."""
        return self._confirmed

    def lost(self, t: float, gated: bool) -> bool:
        """Record the fix of the step at ``t`` [s], refused by the gate or not; True when it
        shows that the track is lost (``refuted``: because the start was not confirmed)."""
        self.refuted = self.confirm_start and gated and not self._confirmed
        self._confirmed = self._confirmed or not gated
        self._gated = self._gated + 1 if gated else 0
        if self._gated == 1:
            self._gated_since = t
        by_count = self.fixes and self._gated >= self.fixes
        by_time = self.span_s and self._gated >= 2 and t - self._gated_since >= self.span_s
        return bool(self.refuted or by_count or by_time)

    def clear(self) -> None:
        """Forget the refused fixes and the confirmation (the filter stopped)."""
        self._gated = 0
        self._confirmed = False
