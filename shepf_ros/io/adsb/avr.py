"""The AVR text format (dump1090 / readsb raw output, TCP 30002), incremental.

One frame a line: ``*HEX;`` (no reception time), or ``@`` + 12 hex digits of the 12 MHz
counter + HEX + ``;`` (MLAT timestamps). Lines end in ``\\n`` or ``\\r\\n``. Other lines (or
a frame that is not 14 / 28 hex digits) are counted in :attr:`AvrReader.corrupt`.
"""
from __future__ import annotations

from dataclasses import dataclass

from .frames import frame_hex

MAX_LINE = 256  # longer "lines" are garbage (a binary stream on the AVR port)


@dataclass(frozen=True)
class AvrMessage:
    """One AVR line: ``hex`` the frame (lowercase), ``counter`` the 12 MHz counter or None."""

    hex: str
    counter: int | None


def parse_line(line: str) -> AvrMessage | None:
    """One AVR line (without its line end) -> message, or None if it is not a frame."""
    line = line.strip()
    if len(line) < 3 or not line.endswith(";"):
        return None
    body = line[1:-1]
    counter = None
    if line[0] == "@":
        try:
            counter = int(body[:12], 16)
        except ValueError:
            return None
        body = body[12:]
    elif line[0] != "*":
        return None
    hex_ = frame_hex(body)
    return None if hex_ is None else AvrMessage(hex_, counter)


class AvrReader:
    """Incremental AVR parser: :meth:`feed` bytes (any split), get the messages of the
    complete lines."""

    def __init__(self) -> None:
        self._rest = b""
        self.corrupt = 0

    def feed(self, data: bytes) -> list[AvrMessage]:
        """Append ``data``; the messages of every line now complete, in order."""
        lines = (self._rest + data).split(b"\n")
        self._rest = lines.pop()
        if len(self._rest) > MAX_LINE:
            self.corrupt += 1
            self._rest = b""
        out = []
        for raw in lines:
            if not raw.strip():
                continue
            msg = parse_line(raw.decode("ascii", errors="replace"))
            if msg is None:
                self.corrupt += 1
            else:
                out.append(msg)
        return out
