"""Autopilot time -> ROS time: one time base for every MAVLink message.

MAVLink stamps are the autopilot's time since boot (``time_boot_ms``, ``time_usec``). The
first stamped message fixes the offset ``ros = boot + (host - boot)_first``, where ``host`` is
the receiving host's clock (live link) or the ``.tlog`` record time (offline). The offset is
kept (so the autopilot's clock, not the link's jitter, spaces the samples) and re-estimated
when boot time goes backwards by more than ``reboot_threshold_s`` (a reboot), or when mapped
and host time drift apart by more than ``max_skew_s``. A ``time_boot_ms`` wrap (uint32, every
49.7 days) is recognised as a backward step from the last 60 s before 2^32 ms and unwrapped
instead of treated as a reboot.

The other stamps are put on the same base, so that every sample of a link is comparable:

* a message without a stamp (``VFR_HUD``) gets its host time minus the current *lag*, the
  median of ``host - ros`` over the last ``lag_window`` boot-stamped messages: the link's delay
  and the host clock's drift or skew, as the boot-stamped messages measured it just before;
* a UNIX epoch stamp (``time_usec`` above 1e15 us) is moved by an epoch offset, taken exactly
  from ``SYSTEM_TIME`` (its ``time_unix_usec`` and ``time_boot_ms`` name the same instant), else
  from the first epoch-stamped message (``ros`` of its host time, as an unstamped message);
  re-taken with the boot offset (a reboot) or when it drifts by more than ``max_skew_s``.
"""
from __future__ import annotations

import math
import statistics
from collections import deque

BOOT_MS_WRAP_S = 2**32 / 1000.0  # time_boot_ms wraps after this many seconds
LAG_WINDOW = 5  # boot-stamped messages whose median lag corrects the unstamped ones


class BootClock:
    """Autopilot time since boot [s] -> ROS time [s] (see the module docstring).

    ``resyncs`` counts offset re-estimations after the first (reboots and skew resets),
    ``wraps`` the unwrapped ``time_boot_ms`` roll-overs.
    """

    def __init__(self, reboot_threshold_s: float = 1.0, max_skew_s: float = 10.0,
                 lag_window: int = LAG_WINDOW):
        if not reboot_threshold_s > 0 or not max_skew_s > 0:
            raise ValueError("reboot_threshold_s and max_skew_s must be positive")
        if lag_window < 1:
            raise ValueError("lag_window must be at least 1")
        self.reboot_threshold_s = float(reboot_threshold_s)
        self.max_skew_s = float(max_skew_s)
        self.offset: float | None = None
        self.epoch_offset: float | None = None  # ros = epoch + epoch_offset [s]
        self._last_boot = -math.inf  # largest unwrapped boot time seen since the last sync [s]
        self._wrap_s = 0.0
        self._lags: deque[float] = deque(maxlen=int(lag_window))  # host - ros [s]
        self.resyncs = 0
        self.wraps = 0

    def to_ros(self, boot_s: float, host_s: float, wraps_at: float | None = None) -> float:
        """ROS time [s] of a message stamped ``boot_s`` [s since boot], received at ``host_s``.

        ``wraps_at`` is the stamp's roll-over period [s] (``BOOT_MS_WRAP_S`` for time_boot_ms).
        """
        _check_finite(boot_s, host_s)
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
        ros = t + self.offset
        self._lags.append(host_s - ros)
        return ros

    @property
    def lag(self) -> float:
        """Host time minus ROS time [s] of the recent boot-stamped messages (median); 0 before any."""
        return statistics.median(self._lags) if self._lags else 0.0

    def host_to_ros(self, host_s: float) -> float:
        """ROS time [s] of a message without a stamp received at ``host_s``: ``host_s - lag``."""
        _check_finite(host_s, host_s)
        return host_s - self.lag

    def epoch_to_ros(self, epoch_s: float, host_s: float) -> float:
        """ROS time [s] of a message stamped ``epoch_s`` [s, UNIX epoch] received at ``host_s``."""
        _check_finite(epoch_s, host_s)
        here = self.host_to_ros(host_s)
        if self.epoch_offset is None or abs(epoch_s + self.epoch_offset - here) > self.max_skew_s:
            if self.epoch_offset is not None:
                self.resyncs += 1
            self.epoch_offset = here - epoch_s
        return epoch_s + self.epoch_offset

    def sync_epoch(self, epoch_s: float, boot_s: float, host_s: float) -> None:
        """``SYSTEM_TIME``: the autopilot's epoch time ``epoch_s`` [s] at its boot time ``boot_s``
        [s] (received at ``host_s``) ties epoch stamps exactly to the boot clock."""
        _check_finite(epoch_s, host_s)
        self.epoch_offset = self.to_ros(boot_s, host_s, wraps_at=BOOT_MS_WRAP_S) - epoch_s

    def _sync(self, t: float, host_s: float, first: bool = False) -> None:
        self.offset = host_s - t
        self._last_boot = t
        self._lags.clear()
        self.epoch_offset = None  # tied to the old boot offset (or taken before it)
        if not first:
            self.resyncs += 1


def _check_finite(stamp: float, host_s: float) -> None:
    if not (math.isfinite(stamp) and math.isfinite(host_s)):
        raise ValueError(f"non-finite time: stamp {stamp!r}, host {host_s!r}")
