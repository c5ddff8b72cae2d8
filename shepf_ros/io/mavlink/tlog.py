"""Reading a MAVLink telemetry log (``.tlog``) into samples with the bridge's mapper."""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from shepf_ros.io.mavlink.mapper import MavlinkMapper


class TlogError(Exception):
    """A telemetry log that cannot be read; one-line message."""


def read_tlog(path: str | Path, mapper: MavlinkMapper | None = None) -> Iterator[tuple[float, list]]:
    """Yield ``(log_time_s, samples)`` for every MAVLink message of the ``.tlog`` at ``path``.

    A ``.tlog`` is a sequence of (8-byte big-endian UNIX time [us], MAVLink packet); the log
    time is the receiving ground station's clock and drives the mapper's
    :class:`~shepf_ros.io.mavlink.clock.BootClock`. Corrupt bytes are skipped by pymavlink and
    counted in ``mapper.counts["bad data"]``. Raises :class:`TlogError` when the file is missing
    or holds no MAVLink message at all.
    """
    from pymavlink import mavutil  # imported here: the mapping itself needs no pymavlink

    path = Path(path)
    if not path.is_file():
        raise TlogError(f"no such file: {path}")
    mapper = mapper or MavlinkMapper()
    try:
        conn = mavutil.mavlink_connection(str(path), robust_parsing=True)
    except OSError as exc:
        raise TlogError(f"cannot read {path}: {exc}") from exc
    seen = 0
    try:
        while True:
            position = conn.f.tell()
            try:
                msg = conn.recv_match(blocking=False)
            except Exception as exc:  # pymavlink raises plain Exceptions on garbage it cannot skip
                mapper.counts["bad data"] += 1
                mapper.last_error = str(exc)
                if conn.f.tell() == position:  # no progress: give up on the rest of the file
                    break
                continue
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                mapper.counts["bad data"] += 1
                continue
            seen += 1
            yield float(msg._timestamp), mapper.map(msg, msg._timestamp)
    finally:
        conn.close()
    if seen == 0:
        raise TlogError(f"{path} holds no MAVLink messages (not a .tlog, or corrupt)")
