"""``sigterm_as_interrupt``: SIGTERM raises KeyboardInterrupt inside the wrapped main, and the
handler before it is back afterwards."""
from __future__ import annotations

import os
import signal

from shepf_ros.io.interrupt import sigterm_as_interrupt


def test_sigterm_is_a_keyboard_interrupt_only_while_main_runs():
    seen = []

    @sigterm_as_interrupt
    def main(argv=None) -> int:
        try:
            os.kill(os.getpid(), signal.SIGTERM)
        except KeyboardInterrupt as exc:
            seen.append(str(exc))
            return 130
        return 0

    def before(signum, frame):
        seen.append("before")

    previous = signal.signal(signal.SIGTERM, before)
    try:
        assert main() == 130
        assert seen == ["signal SIGTERM"]
        assert signal.getsignal(signal.SIGTERM) is before
    finally:
        signal.signal(signal.SIGTERM, previous)
