"""The refined tracks of ``shepf-adsb`` as a table: one flight per track (an aircraft from its
first position until it falls silent), written with the shared Parquet writer
(``io/tables/output.py``: ``DIR/estimates/flight_id=ID/part-0.parquet`` and
``DIR/summary.parquet`` / ``.csv``)."""
from __future__ import annotations

import datetime as dt
from pathlib import Path

from ...core.geodesy import Datum
from ..replay.smoothing import smoothed_track
from ..tables.output import FlightDataset, estimates_frame

REJECTIONS = ("_gated", "_rate_limited", "_before_init", "_repeated")  # pipeline counts kept in the summary


def flight_id(icao24: str, start_s: float) -> str:
    """``icao24`` + the track's start (UTC): ``393322_20240706T064309Z``."""
    start = dt.datetime.fromtimestamp(start_s, tz=dt.timezone.utc)
    return f"{icao24}_{start:%Y%m%dT%H%M%SZ}"


class TrackTable:
    """Collects each track's estimates and writes a flight when its track ends; ``smoothed``:
    the tracks record their steps (``AdsbTracker(smooth=True)``) and a flight is its smoothed
    steps, so the filter's estimates are not kept."""

    def __init__(self, out_dir: str | Path, datum_of, projection: str, mode_names,
                 smoothed: bool = False) -> None:
        self.dataset = FlightDataset(Path(out_dir))
        self._datum_of = datum_of  # () -> [lat, lon, alt] of the shared NED frame, or None
        self.projection = projection
        self.mode_names = tuple(mode_names)
        self.smoothed = smoothed
        self.rows: dict[str, list] = {}
        self.written = 0

    def add(self, icao24: str, estimate) -> None:
        if not self.smoothed:
            self.rows.setdefault(icao24, []).append(estimate)

    def write(self, track) -> None:
        """Write the flight of ``track`` (``tracker.Track``) and its summary row: its estimates,
        or (``smoothed``) the smoothed steps its recorder holds."""
        if self.smoothed:
            steps = smoothed_track(track.recorder)
            estimates = [] if steps is None else steps.steps()
        else:
            estimates = self.rows.pop(track.icao24, [])
        if not estimates:
            return
        fid = flight_id(track.icao24, track.first_seen)
        datum = self._datum_of()
        frame = estimates_frame(estimates, flight_id=fid, icao24=track.icao24, callsign=track.callsign or "",
                                datum=Datum(*datum), projection=self.projection, mode_names=self.mode_names)
        self.dataset.write(fid, frame)
        stats = track.pipeline.stats
        self.dataset.add_summary({
            "flight_id": fid, "icao24": track.icao24, "callsign": track.callsign or "",
            "start": frame["timestamp"].iloc[0], "stop": frame["timestamp"].iloc[-1],
            "rows_estimates": len(frame), "restarts": sum(track.pipeline.restarts.values()),
            **{f"rejected_{k}": v for k, v in sorted(stats.items()) if k.endswith(REJECTIONS)},
        })
        self.written += 1

    def close(self):
        return self.dataset.close()
