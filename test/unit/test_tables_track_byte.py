"""A track column written as a signed byte (io/tables/track_byte.py), against the simulated
track it was written from: read back exactly where it is one, untouched where it is not."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from shepf_ros.io.tables.samples import flight_samples
from shepf_ros.io.tables.track_byte import repair_signed_byte_track

LAT0, LON0 = 43.6, 1.37  # [deg]
R_M = 6371e3  # [m] the test's own sphere for placing positions


def racetrack(rate_deg_s: float = 3.0, speed: float = 100.0, dt: float = 5.0, laps: int = 2):
    """A flight of 5 s rows turning at ``rate_deg_s`` through ``laps`` full circles with straight
    legs between: times (N,) [s], lat, lon (N,) [deg], true track (N,) integer [deg, 0-360)."""
    legs = []
    for _ in range(laps):
        legs += [0.0] * 12 + [rate_deg_s] * int(360 / (rate_deg_s * dt))
    rate = np.array(legs)  # (N,) [deg/s] over the interval after each row
    track = (250.0 + np.r_[0.0, np.cumsum(rate[:-1] * dt)]) % 360.0  # (N,) [deg]
    n = np.r_[0.0, np.cumsum(speed * dt * np.cos(np.radians(track[:-1])))]
    e = np.r_[0.0, np.cumsum(speed * dt * np.sin(np.radians(track[:-1])))]
    lat = LAT0 + np.degrees(n / R_M)
    lon = LON0 + np.degrees(e / (R_M * np.cos(np.radians(LAT0))))
    t = 1.5e9 + dt * np.arange(len(rate))
    return t, lat, lon, np.round(track) % 360.0


def as_signed_byte(track_deg: np.ndarray) -> np.ndarray:
    return ((track_deg + 128.0) % 256.0) - 128.0


def test_a_track_written_as_a_signed_byte_is_read_back_exactly():
    t, lat, lon, truth = racetrack()
    written = as_signed_byte(truth)
    assert written.min() < 0 and written.max() < 128  # the signature, on a flight through every heading
    assert np.mean(written % 360 != truth) > 0.3  # most of it is wrong as it stands
    got = repair_signed_byte_track(t, lat, lon, written)
    assert got is not None
    np.testing.assert_array_equal(got, truth)


def test_the_flight_samples_fly_the_read_track_and_count_its_rows():
    t, lat, lon, truth = racetrack(laps=1)
    rows = pd.DataFrame({"t_s": t, "fix_t_s": np.nan, "latitude": lat, "longitude": lon,
                         "altitude": 3000.0, "geoaltitude": np.nan, "groundspeed": 194.4,
                         "track": as_signed_byte(truth), "vertical_rate": 0.0, "nacp": np.nan})
    samples, counts = flight_samples(rows)
    assert counts["track_signed_byte"] == len(t)
    v = np.array([s.v_ned for s in samples if type(s).__name__ == "VelocitySample"])  # (N, 3) NED
    np.testing.assert_allclose(np.degrees(np.arctan2(v[:, 1], v[:, 0])) % 360.0, truth, atol=1e-9)


@pytest.mark.parametrize("convention", ["signed_180", "unsigned_360"])
def test_a_track_that_agrees_with_the_motion_is_left_alone(convention):
    """A flight heading 280-340 deg: kept in (-180, 180] its values are -80..-20 (negative, all in
    [-128, 128), as a byte would be), yet they agree with the motion; in [0, 360) none is negative."""
    t, lat, lon, truth = racetrack(rate_deg_s=0.2, laps=1)
    truth = (truth - 250.0) * 0.2 + 280.0  # a gentle 60 deg of turn
    dt = np.diff(t, prepend=t[0] - 5.0)
    n = np.cumsum(100.0 * dt * np.cos(np.radians(truth)))
    e = np.cumsum(100.0 * dt * np.sin(np.radians(truth)))
    lat = LAT0 + np.degrees(n / R_M)
    lon = LON0 + np.degrees(e / (R_M * np.cos(np.radians(LAT0))))
    track = (truth + 180.0) % 360.0 - 180.0 if convention == "signed_180" else truth
    assert (track.min() < 0 and track.max() < 128) == (convention == "signed_180")
    assert repair_signed_byte_track(t, lat, lon, track) is None


def test_too_few_moving_rows_leave_the_column_as_it_is():
    t, lat, lon, truth = racetrack()
    k = 8  # fewer than MIN_ROWS rows that move
    assert repair_signed_byte_track(t[:k], lat[:k], lon[:k], as_signed_byte(truth[:k])) is None
    still = np.full_like(lat, lat[0]), np.full_like(lon, lon[0])  # a parked aircraft: no motion
    assert repair_signed_byte_track(t, *still, as_signed_byte(truth)) is None


def test_a_signed_track_that_is_mostly_positive_is_left_alone():
    """Kept in (-180, 180] a flight heading 30-90 deg with a stretch at 340-355 deg has a few
    negative values; read as bytes the positive rows agree with the motion as well as before, but
    the negative ones would turn 104 deg: the plain reading agrees, so nothing changes."""
    heading = np.r_[np.linspace(30.0, 90.0, 30), np.linspace(355.0, 340.0, 8)]
    t = 1.5e9 + 5.0 * np.arange(heading.size)
    n = np.cumsum(500.0 * np.cos(np.radians(heading)))
    e = np.cumsum(500.0 * np.sin(np.radians(heading)))
    lat = LAT0 + np.degrees(n / R_M)
    lon = LON0 + np.degrees(e / (R_M * np.cos(np.radians(LAT0))))
    track = (heading + 180.0) % 360.0 - 180.0
    assert track.min() < 0 and track.max() < 128
    assert repair_signed_byte_track(t, lat, lon, track) is None
