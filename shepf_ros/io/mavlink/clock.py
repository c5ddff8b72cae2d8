"""Autopilot boot time -> ROS time.

MAVLink stamps are the autopilot's time since boot (``time_boot_ms``, ``time_usec``). The
first stamped message fixes the offset ``ros = boot + (host - boot)_first``, where ``host`` is
the receiving host's clock (live link) or the ``.tlog`` record time (offline). The offset is
kept (so the autopilot's clock, not the link's jitter, spaces the samples) and re-estimated
when boot time goes backwards by more than ``reboot_threshold_s`` (a reboot), or when mapped
and host time drift apart by more than ``max_skew_s``. A ``time_boot_ms`` wrap (uint32, every
49.7 days) is recognised as a backward step from the last 60 s before 2^32 ms and unwrapped
instead of treated as a reboot.
"""
from __future__ import annotations

import math

BOOT_MS_WRAP_S = 2**32 / 1000.0  # time_boot_ms wraps after this many seconds


class BootClock:
    """Autopilot time since boot [s] -> ROS time [s] (see the module docstring).

    ``resyncs`` counts offset re-estimations after the first (reboots and skew resets),
    ``wraps`` the unwrapped ``time_boot_ms`` roll-overs.
    """

    def __init__(self, reboot_threshold_s: float = 1.0, max_skew_s: float = 10.0):
        if not reboot_threshold_s > 0 or not max_skew_s > 0:
            raise ValueError("reboot_threshold_s and max_skew_s must be positive")
        self.reboot_threshold_s = float(reboot_threshold_s)
        self.max_skew_s = float(max_skew_s)
        self.offset: float | None = None
        self._last_boot = -math.inf  # largest unwrapped boot time seen since the last sync [s]
        self._wrap_s = 0.0
        self.resyncs = 0
        self.wraps = 0

    def to_ros(self, boot_s: float, host_s: float, wraps_at: float | None = None) -> float:
        """ROS time [s] of a message stamped ``boot_s`` [s since boot], received at ``host_s``.

        ``wraps_at`` is the stamp's roll-over period [s] (``BOOT_MS_WRAP_S`` for time_boot_ms).
        """
        if not (math.isfinite(boot_s) and math.isfinite(host_s)):
            raise ValueError(f"non-finite time: boot {boot_s!r}, host {host_s!r}")
        t = boot_s + self._wrap_s
        if self.offset is not None and t < self._last_boot - self.reboot_threshold_s:
            wrapped = wraps_at is not None and self._last_boot - self._wrap_s > wraps_at - 60.0
            if wrapped and boot_s < 60.0:
                self._wrap_s += wraps_at
                self.wraps += 1
                t = boot_s + self._wrap_s
            else:
                self._sync(t, host_s)
        if self.offset is None:
            self._sync(t, host_s, first=True)
        elif abs(t + self.offset - host_s) > self.max_skew_s:
            self._sync(t, host_s)
        self._last_boot = max(self._last_boot, t)
        return t + self.offset

    def _sync(self, t: float, host_s: float, first: bool = False) -> None:
        self.offset = host_s - t
        self._last_boot = t
        if not first:
            self.resyncs += 1
