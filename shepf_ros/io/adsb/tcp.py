"""Frames from a receiver over TCP (Beast on 30005, AVR on 30002), reconnecting with back-off.

:class:`TcpSource` connects, reads what comes, parses it with a fresh reader per connection
and stamps each frame with the 12 MHz counter mapped to UTC (:class:`.clock.CounterClock`, one
anchor per connection); AVR ``*...;`` lines carry no counter and get the arrival time. When
the receiver cannot be reached or closes the connection it says so once (``log``, one line,
never a traceback), retries after 0.5, 1, 2 ... ``backoff_max_s`` seconds, and says once when
it is back. A host name that does not resolve is a :class:`~.files.SourceError`.
"""
from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator

from .avr import AvrReader
from .beast import MODE_AC, BeastReader
from .clock import CounterClock
from .files import SourceError
from .frames import Frame

READ_TIMEOUT_S = 0.2  # a read waits this long before the caller gets a None (time to tick)
BACKOFF_MIN_S = 0.5


class TcpSource:
    """Frames of ``host:port`` in ``fmt`` ("beast" or "avr"); :meth:`frames` yields a Frame per
    frame and None when nothing came for :data:`READ_TIMEOUT_S` (or while reconnecting), until
    ``stop`` is set. Counts: ``corrupt`` (malformed messages), ``mode_ac``, ``connections``,
    ``disconnects``."""

    def __init__(self, host: str, port: int, fmt: str, *, log: Callable[[str], None],
                 stop: threading.Event | None = None, clock_resync_s: float = 0.0,
                 backoff_max_s: float = 10.0, wall=time.time) -> None:
        if fmt not in ("beast", "avr"):
            raise ValueError(f"unknown receiver format {fmt!r} (beast or avr)")
        self.host, self.port, self.fmt = host, port, fmt
        self.description = f"{fmt} receiver {host}:{port}"
        self.log = log
        self.stop = stop or threading.Event()
        self.clock = CounterClock(clock_resync_s)
        self.backoff_max_s = backoff_max_s
        self._wall = wall
        self._corrupt_before = 0
        self._reader: BeastReader | AvrReader | None = None
        self.mode_ac = 0
        self.connections = 0
        self.disconnects = 0
        self._outage = False  # said that the receiver is away; say when it is back

    @property
    def corrupt(self) -> int:
        return self._corrupt_before + (self._reader.corrupt if self._reader is not None else 0)

    def _connect(self) -> socket.socket | None:
        try:
            socket.getaddrinfo(self.host, self.port, type=socket.SOCK_STREAM)
        except socket.gaierror as exc:
            raise SourceError(f"cannot resolve receiver host {self.host!r}: {exc.strerror}") from None
        try:
            sock = socket.create_connection((self.host, self.port), timeout=2.0)
        except OSError as exc:
            return self._down(f"cannot connect to {self.description} ({exc.strerror or exc})")
        sock.settimeout(READ_TIMEOUT_S)
        return sock

    def _down(self, why: str) -> None:
        """Say ``why`` once per outage."""
        if not self._outage:
            self.log(f"{why}; retrying with back-off (up to {self.backoff_max_s:g} s)")
            self._outage = True
        return None

    def frames(self) -> Iterator[Frame | None]:
        """Frames until ``stop`` is set (module docstring)."""
        delay = BACKOFF_MIN_S
        while not self.stop.is_set():
            sock = self._connect()
            if sock is None:
                yield None
                self.stop.wait(delay)
                delay = min(2.0 * delay, self.backoff_max_s)
                continue
            if self._outage:
                self.log(f"connected to {self.description}")
            self._outage = False
            delay = BACKOFF_MIN_S
            self.connections += 1
            with sock:
                yield from self._read(sock)
            if not self.stop.is_set():
                self.disconnects += 1
                self._down(f"{self.description} closed the connection")

    def _read(self, sock: socket.socket) -> Iterator[Frame | None]:
        if self._reader is not None:
            self._corrupt_before += self._reader.corrupt
        reader: BeastReader | AvrReader = BeastReader() if self.fmt == "beast" else AvrReader()
        self._reader = reader
        self.clock.reset()
        while not self.stop.is_set():
            try:
                data = sock.recv(1 << 16)
            except TimeoutError:
                yield None
                continue
            except OSError:
                return
            if not data:
                return
            arrival = self._wall()
            for msg in reader.feed(data):
                if isinstance(reader, BeastReader):
                    if msg.kind == MODE_AC:
                        self.mode_ac += 1
                        continue
                    yield Frame(self.clock.stamp(msg.counter, arrival), msg.data.hex(), msg.signal)
                elif msg.counter is None:
                    yield Frame(arrival, msg.hex)
                else:
                    yield Frame(self.clock.stamp(msg.counter, arrival), msg.hex)
