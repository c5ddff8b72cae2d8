"""The Beast binary format (dump1090 / readsb ``--net-bo-port``, TCP 30005), incremental.

A message is ``0x1a``, a type byte (``'1'`` Mode A/C: 2 data bytes, ``'2'`` Mode S short:
7, ``'3'`` Mode S long: 14), a 6-byte big-endian 12 MHz counter (the receiver's reception
time), a signal byte, then the data; every ``0x1a`` after the type byte is sent twice.
:class:`BeastReader` takes the bytes as they come (a TCP read may end anywhere, even between
the two bytes of an escape) and returns the complete messages; a message cut short by an
unescaped ``0x1a`` or with an unknown type byte is skipped and counted in :attr:`corrupt`.
:func:`encode` is the inverse (a replay sends recorded frames as a receiver would).
"""
from __future__ import annotations

from dataclasses import dataclass

ESCAPE = 0x1A
MODE_AC, MODE_S_SHORT, MODE_S_LONG = 0x31, 0x32, 0x33  # '1', '2', '3'
DATA_BYTES = {MODE_AC: 2, MODE_S_SHORT: 7, MODE_S_LONG: 14}
HEADER_BYTES = 7  # 6 counter + 1 signal
COUNTER_HZ = 12_000_000
COUNTER_MODULUS = 1 << 48


@dataclass(frozen=True)
class BeastMessage:
    """One Beast message: ``kind`` the type byte, ``counter`` the 12 MHz reception counter
    (48 bits), ``signal`` (0-255), ``data`` the frame's bytes (2, 7 or 14)."""

    kind: int
    counter: int
    signal: int
    data: bytes


class BeastReader:
    """Incremental Beast parser; :meth:`feed` bytes, get messages. :attr:`corrupt` counts the
    messages skipped (unknown type byte, cut short by an unescaped ``0x1a``), :attr:`skipped`
    the bytes outside any message (a stream joined mid-message)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.corrupt = 0
        self.skipped = 0

    def feed(self, data: bytes) -> list[BeastMessage]:
        """Append ``data`` and return every message now complete, in order."""
        buf = self._buf
        buf += data
        out: list[BeastMessage] = []
        i, n = 0, len(buf)
        while True:
            start = buf.find(ESCAPE, i)
            if start < 0:
                self.skipped += n - i
                i = n
                break
            self.skipped += start - i
            if start + 1 >= n:
                i = start
                break
            kind = buf[start + 1]
            if kind == ESCAPE:  # an escaped data byte outside a message: not a start
                self.skipped += 2
                i = start + 2
                continue
            size = DATA_BYTES.get(kind)
            if size is None:
                self.corrupt += 1
                i = start + 1
                continue
            payload, end = _unescape(buf, start + 2, HEADER_BYTES + size)
            if payload is None:
                if end < 0:  # incomplete: wait for more bytes
                    i = start
                    break
                self.corrupt += 1  # a new message started inside this one
                i = end
                continue
            out.append(BeastMessage(kind, int.from_bytes(payload[:6], "big"), payload[6], bytes(payload[7:])))
            i = end
        del buf[:i]
        return out


def _unescape(buf: bytearray, j: int, size: int) -> tuple[bytearray | None, int]:
    """``size`` unescaped bytes of ``buf`` from ``j``: (payload, index after it); (None, -1) if
    the buffer ends first; (None, index of the unescaped ``0x1a``) if a new message starts."""
    chunk = buf[j:j + size]
    if len(chunk) == size and ESCAPE not in chunk:  # the common case: nothing escaped
        return chunk, j + size
    payload = bytearray()
    n = len(buf)
    while len(payload) < size:
        if j >= n:
            return None, -1
        b = buf[j]
        if b == ESCAPE:
            if j + 1 >= n:
                return None, -1
            if buf[j + 1] != ESCAPE:
                return None, j
            j += 1
        payload.append(b)
        j += 1
    return payload, j


def encode(data: bytes, counter: int, signal: int = 0) -> bytes:
    """One Beast message of the Mode S (7 / 14 bytes) or Mode A/C (2 bytes) frame ``data``,
    with the 12 MHz ``counter`` (taken modulo 2^48) and ``signal`` (0-255), escaped."""
    kind = {size: kind for kind, size in DATA_BYTES.items()}.get(len(data))
    if kind is None:
        raise ValueError(f"a Beast frame has 2, 7 or 14 bytes, got {len(data)}")
    body = (counter % COUNTER_MODULUS).to_bytes(6, "big") + bytes([signal & 0xFF]) + bytes(data)
    return bytes([ESCAPE, kind]) + body.replace(b"\x1a", b"\x1a\x1a")
