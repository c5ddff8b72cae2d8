"""The MAVLink link's state from the vehicle's heartbeats (the bridge's diagnostics)."""
from __future__ import annotations


class LinkMonitor:
    """Heartbeat bookkeeping: the link is up while heartbeats arrive within ``timeout_s``.

    ``state(now)`` is ``"waiting"`` (never heard), ``"ok"`` or ``"lost"``; ``losses`` and
    ``recoveries`` count transitions (evaluated on each ``state`` / ``heartbeat`` call).
    """

    def __init__(self, timeout_s: float = 3.0):
        if not timeout_s > 0:
            raise ValueError("timeout_s must be positive")
        self.timeout_s = float(timeout_s)
        self.last_heartbeat: float | None = None
        self.losses = 0
        self.recoveries = 0
        self._lost = False

    def heartbeat(self, now: float) -> None:
        """Record a heartbeat received at ``now`` [s, host clock]."""
        self.state(now)
        if self._lost:
            self._lost = False
            self.recoveries += 1
        self.last_heartbeat = float(now)

    def state(self, now: float) -> str:
        """Link state at ``now`` [s]; counts a loss the first time the timeout is exceeded."""
        if self.last_heartbeat is None:
            return "waiting"
        if not self._lost and now - self.last_heartbeat > self.timeout_s:
            self._lost = True
            self.losses += 1
        return "lost" if self._lost else "ok"
