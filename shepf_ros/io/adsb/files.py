"""Recorded frames from a file: ``.jsonl`` / ``.jsonl.gz`` (one JSON object a line with
``timestamp``, UTC epoch [s], and ``frame``, hex: the traffic / rs1090 sample format), AVR
text dumps (``.avr``, ``.txt``, optionally ``.gz``) and Beast binary dumps (``.bin``,
``.beast``, optionally ``.gz``).

Stamps: a JSON line's ``timestamp``; in AVR / Beast dumps the 12 MHz counter, anchored at the
wall-clock time the replay starts (a dump holds no UTC); AVR ``*...;`` lines carry no time
and are counted in ``untimed``, not used. Unreadable files raise :class:`SourceError` (one line).
"""
from __future__ import annotations

import gzip
import json
import time
from collections.abc import Iterator
from pathlib import Path

from .avr import AvrReader
from .beast import MODE_AC, BeastReader
from .clock import CounterClock
from .frames import Frame, frame_hex

JSONL = (".jsonl", ".jsonl.gz")
AVR = (".avr", ".txt", ".avr.gz", ".txt.gz")
BEAST = (".bin", ".beast", ".bin.gz", ".beast.gz")
SUFFIXES = JSONL + AVR + BEAST
CHUNK = 1 << 16


class SourceError(ValueError):
    """A source that cannot be opened or read (the message is one line)."""


class FileSource:
    """Frames of a recording (module docstring), in file order. Counts: ``corrupt`` lines or
    messages that are not frames, ``untimed`` frames without a time, ``mode_ac`` Mode A/C
    replies (no address: not used)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        name = self.path.name.lower()
        kinds = (("jsonl", JSONL), ("avr", AVR), ("beast", BEAST))
        self.kind = next((kind for kind, suffixes in kinds if name.endswith(suffixes)), None)
        if self.kind is None:
            raise SourceError(f"{path}: unknown recording type (expected one of {', '.join(SUFFIXES)})")
        if not self.path.is_file():
            raise SourceError(f"{path}: no such file")
        self.description = f"{self.kind} file {self.path}"
        self.corrupt = 0
        self.untimed = 0
        self.mode_ac = 0

    def _open(self):
        try:
            if self.path.name.lower().endswith(".gz"):
                return gzip.open(self.path, "rb")
            return self.path.open("rb")
        except OSError as exc:
            raise SourceError(f"cannot read {self.path}: {exc.strerror}") from None

    def frames(self) -> Iterator[Frame]:
        """The recording's frames in file order; :class:`SourceError` if it cannot be read."""
        try:
            with self._open() as f:
                if self.kind == "jsonl":
                    yield from self._jsonl(f)
                else:
                    yield from self._stream(f)
        except (OSError, EOFError, gzip.BadGzipFile) as exc:
            raise SourceError(f"cannot read {self.path}: {exc}") from None

    def _jsonl(self, f) -> Iterator[Frame]:
        for raw in f:
            if not raw.strip():
                continue
            try:
                row = json.loads(raw)
                stamp = float(row["timestamp"])
                hex_ = frame_hex(str(row["frame"]))
            except (ValueError, KeyError, TypeError):
                hex_ = None
            if hex_ is None:
                self.corrupt += 1
                continue
            yield Frame(stamp, hex_)

    def _stream(self, f) -> Iterator[Frame]:
        reader = AvrReader() if self.kind == "avr" else BeastReader()
        clock = CounterClock()
        start = time.time()
        while chunk := f.read(CHUNK):
            for msg in reader.feed(chunk):
                if getattr(msg, "kind", None) == MODE_AC:
                    self.mode_ac += 1
                    continue
                if msg.counter is None:
                    self.untimed += 1
                    continue
                hex_ = msg.hex if self.kind == "avr" else msg.data.hex()
                yield Frame(clock.stamp(msg.counter, start), hex_, getattr(msg, "signal", None))
            self.corrupt = reader.corrupt


def paced(frames, rate: float, sleep=time.sleep, monotonic=time.monotonic) -> Iterator[Frame]:
    """``frames`` released at ``rate`` times their recorded speed (stamp differences / rate of
    wall time); ``rate`` 0: as fast as they come."""
    if rate <= 0:
        yield from frames
        return
    t0 = wall0 = None
    for frame in frames:
        if t0 is None:
            t0, wall0 = frame.stamp, monotonic()
        wait = wall0 + (frame.stamp - t0) / rate - monotonic()
        if wait > 0:
            sleep(wait)
        yield frame
