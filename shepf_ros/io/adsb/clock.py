"""The receiver's 12 MHz counter (Beast, AVR ``@`` lines) -> UTC reception time.

dump1090 / readsb count 12 MHz ticks from an arbitrary origin (the SDR's sample clock).
:class:`CounterClock` anchors the counter to UTC once, at the first frame (``utc =
arrival``), and from then on a frame's stamp is the anchor plus the counter's ticks since,
so the spacing of the stamps is the receiver's, not the network's. It re-anchors (counted in
:attr:`resyncs`) when the counter goes back (receiver restart, a new connection) and, with
``resync_s`` > 0, when the mapped time and the arrival time differ by more than that (the
SDR's oscillator drifts by tens of ppm). A replay faster than real time needs ``resync_s`` 0:
its counter runs slower than the wall clock by design. The 48-bit counter wraps after 271
days; a step back of more than half its range is a wrap.
"""
from __future__ import annotations

from .beast import COUNTER_HZ, COUNTER_MODULUS


class CounterClock:
    """12 MHz counter -> UTC epoch [s] (see the module docstring)."""

    def __init__(self, resync_s: float = 0.0) -> None:
        self.resync_s = resync_s
        self.resyncs = 0
        self._anchor_utc: float | None = None
        self._anchor_ticks = 0  # unwrapped ticks at the anchor
        self._last = 0  # last raw counter
        self._wraps = 0

    @property
    def utc_of_zero(self) -> float | None:
        """The UTC [s] the current anchor gives counter 0 (unwrapped), or None before the first frame."""
        if self._anchor_utc is None:
            return None
        return self._anchor_utc - self._anchor_ticks / COUNTER_HZ

    def reset(self) -> None:
        """Forget the anchor (a new connection: the receiver may have restarted)."""
        self._anchor_utc = None

    def stamp(self, counter: int, arrival_utc: float) -> float:
        """The reception time [s] of a frame with ``counter`` that arrived at ``arrival_utc`` [s]."""
        if self._anchor_utc is not None and counter < self._last:
            if self._last - counter > COUNTER_MODULUS // 2:
                self._wraps += 1
            else:
                self._anchor_utc = None  # went back: the receiver restarted
                self.resyncs += 1
        self._last = counter
        ticks = counter + self._wraps * COUNTER_MODULUS
        if self._anchor_utc is not None:
            utc = self._anchor_utc + (ticks - self._anchor_ticks) / COUNTER_HZ
            if not (self.resync_s > 0 and abs(utc - arrival_utc) > self.resync_s):
                return utc
            self.resyncs += 1
        self._anchor_utc, self._anchor_ticks = arrival_utc, ticks
        return arrival_utc
