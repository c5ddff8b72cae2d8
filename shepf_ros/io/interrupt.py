"""SIGTERM handled as Ctrl-C by the long-running command-line tools.

A batch system (Slurm, systemd, ``timeout``, ``kill PID``) stops a process with SIGTERM, whose
default action ends Python at once: no ``finally``, so a replay's outputs are not closed and a
fleet's summary is not written. :func:`sigterm_as_interrupt` wraps a ``main`` so that SIGTERM
raises :class:`KeyboardInterrupt` instead, and the tool stops as it does on Ctrl-C: the work
done so far written, exit status 130.
"""
from __future__ import annotations

import functools
import signal
import threading
from collections.abc import Callable


def _interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


def sigterm_as_interrupt(main: Callable[..., int]) -> Callable[..., int]:
    """``main`` with SIGTERM raising :class:`KeyboardInterrupt` while it runs (the previous
    handler restored after). In a thread other than the main one (where Python cannot set a
    handler) ``main`` runs unchanged."""

    @functools.wraps(main)
    def wrapped(*args, **kwargs) -> int:
        if threading.current_thread() is not threading.main_thread():
            return main(*args, **kwargs)
        previous = signal.signal(signal.SIGTERM, _interrupt)
        try:
            return main(*args, **kwargs)
        finally:
            signal.signal(signal.SIGTERM, previous)

    return wrapped
