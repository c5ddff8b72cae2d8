"""Where frames come from, by one string: a recording's path, or a receiver's address.

``beast://HOST:PORT``, ``avr://HOST:PORT``, or ``HOST:PORT`` (AVR on port 30002, else Beast);
anything else is a file path (``files.py``). :func:`open_source` raises
:class:`~.files.SourceError` with one line for a spec it cannot use.
"""
from __future__ import annotations

import threading
from collections.abc import Callable

from .files import SUFFIXES, FileSource, SourceError
from .tcp import TcpSource

AVR_PORT = 30002


def parse_address(spec: str) -> tuple[str, str, int] | None:
    """``(format, host, port)`` of a receiver spec, or None if ``spec`` is not one."""
    fmt = None
    for scheme in ("beast", "avr"):
        if spec.startswith(scheme + "://"):
            fmt, spec = scheme, spec[len(scheme) + 3:]
    if spec.lower().endswith(SUFFIXES) or "/" in spec:
        return None
    host, sep, port_text = spec.rpartition(":")
    if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        if fmt is not None:
            raise SourceError(f"receiver address must be HOST:PORT, got {spec!r}")
        return None
    port = int(port_text)
    return (fmt or ("avr" if port == AVR_PORT else "beast")), host.strip("[]"), port


def open_source(spec: str, *, log: Callable[[str], None], stop: threading.Event | None = None,
                clock_resync_s: float = 0.0, backoff_max_s: float = 10.0) -> FileSource | TcpSource:
    """The frame source of ``spec`` (module docstring)."""
    address = parse_address(spec)
    if address is None:
        return FileSource(spec)
    fmt, host, port = address
    return TcpSource(host, port, fmt, log=log, stop=stop, clock_resync_s=clock_resync_s,
                     backoff_max_s=backoff_max_s)

