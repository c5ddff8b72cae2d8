"""One aircraft's CPR positions: resolution (with rs1090) and the plausibility check.

A position frame (airborne BDS 0,5 or surface BDS 0,6) is resolved, in this order:

1. against the aircraft's last accepted position, if it is at most ``local_window_s`` old
   (CPR local decoding; that position is well within half a zone);
2. with the last frame of the other parity, if it is at most ``pair_window_s`` older
   (global decoding of the pair; a surface pair picks its quadrant with the reference);
3. against the receiver's position, if it is known (``reference``), for a surface frame
   (which has no global solution of its own) or when the receiver was configured.

A resolved position is *implausible* (rejected, counted) if reaching it from the last
accepted one needs more than ``max_speed_mps`` (plus ``slack_m`` for the CPR quantisation
and the reports' errors), or, without a last position, if it is further than
``max_range_m`` from the receiver. After :data:`REANCHOR_AFTER` rejections in a row the last
position is dropped (it was the wrong one) and the next pair starts afresh.
"""
from __future__ import annotations

from dataclasses import dataclass

from ...core.geodesy import great_circle_distance_m
from .decode import decode, decode_pair

REANCHOR_AFTER = 3


def distance_m(a: tuple[float, float], b: tuple[float, float]) -> float:
    """Great-circle distance [m] between (lat, lon) [deg] points (``geodesy.great_circle_distance_m``)."""
    return great_circle_distance_m(a[0], a[1], b[0], b[1])


@dataclass(frozen=True)
class PositionRules:
    """The resolution and plausibility settings (module docstring); lengths [m], times [s]."""

    pair_window_s: float = 10.0
    local_window_s: float = 30.0
    max_speed_mps: float = 400.0
    slack_m: float = 500.0
    max_range_m: float = 600e3
    receiver_configured: bool = False


class PositionResolver:
    """The CPR state of one aircraft. :meth:`resolve` gives ``(lat, lon)`` [deg], or the
    reason it gives none: "unresolved" (nothing to pair with yet) or "implausible"."""

    def __init__(self, rules: PositionRules) -> None:
        self.rules = rules
        self._last: tuple[float, float, float] | None = None  # (stamp, lat, lon) accepted
        self._frames: dict[str, tuple[float, str]] = {}  # parity -> (stamp, hex)
        self._rejected_in_row = 0

    def resolve(self, stamp: float, hex_: str, msg: dict,
                reference: tuple[float, float] | None) -> tuple[float, float] | str:
        """Resolve the position frame ``hex_`` (rs1090's reading ``msg``) received at ``stamp`` [s]
        (module docstring); ``reference`` is the receiver's (lat, lon) [deg] or None."""
        r = self.rules
        parity = msg.get("parity")
        surface = msg.get("bds") == "06"
        other = self._frames.get("odd" if parity == "even" else "even")
        self._frames[str(parity)] = (stamp, hex_)
        position = None
        if self._last is not None and stamp - self._last[0] <= r.local_window_s:
            position = _local(hex_, (self._last[1], self._last[2]))
        elif other is not None and 0.0 <= stamp - other[0] <= r.pair_window_s:
            position = decode_pair(other, (stamp, hex_), reference if surface else None)
        if position is None and reference is not None and (surface or r.receiver_configured):
            position = _local(hex_, reference)
        if position is None:
            return "unresolved"
        if not self._plausible(stamp, position, reference):
            self._rejected_in_row += 1
            if self._rejected_in_row >= REANCHOR_AFTER:
                self._last = None
                self._rejected_in_row = 0
            return "implausible"
        self._rejected_in_row = 0
        self._last = (stamp, position[0], position[1])
        return position

    def _plausible(self, stamp: float, position: tuple[float, float],
                   reference: tuple[float, float] | None) -> bool:
        r = self.rules
        if not (abs(position[0]) <= 90.0 and abs(position[1]) <= 180.0):
            return False
        if self._last is None:
            return reference is None or r.max_range_m <= 0 or distance_m(reference, position) <= r.max_range_m
        dt = max(0.0, stamp - self._last[0])
        return distance_m((self._last[1], self._last[2]), position) <= r.max_speed_mps * dt + r.slack_m


def _local(hex_: str, reference: tuple[float, float]) -> tuple[float, float] | None:
    msg = decode(hex_, reference)
    if msg is None or msg.get("latitude") is None or msg.get("longitude") is None:
        return None
    return float(msg["latitude"]), float(msg["longitude"])
