"""The frame record shared by every source: one Mode S downlink frame and its reception time."""
from __future__ import annotations

from dataclasses import dataclass

SHORT_HEX = 14  # 56-bit Mode S frame
LONG_HEX = 28  # 112-bit Mode S frame
_HEX = frozenset("0123456789abcdef")


@dataclass(frozen=True)
class Frame:
    """A Mode S frame: ``stamp`` the reception time (UTC epoch [s]; the receiver's, never the
    time this process read it, except for AVR ``*...;`` lines, which carry none), ``hex`` the
    frame in lowercase hex (14 or 28 digits), ``signal`` the receiver's signal byte (0-255) or
    None."""

    stamp: float
    hex: str
    signal: int | None = None


def frame_hex(text: str) -> str | None:
    """``text`` as a Mode S frame's lowercase hex, or None unless it is 14 or 28 hex digits."""
    text = text.strip().lower()
    if len(text) not in (SHORT_HEX, LONG_HEX) or not set(text) <= _HEX:
        return None
    return text
