"""The estimates table and the flight dataset: geodetic columns against pymap3d (the
independent oracle, within 1 mm), units by hand, and the files read back by pandas / polars."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pymap3d
import pytest

from shepf_ros.core.geodesy import MEAN_EARTH_RADIUS, Datum
from shepf_ros.io.tables.output import FlightDataset, estimates_frame

DATUM = Datum(47.45, 8.56, 430.0)
MODES = ("level", "turn")


@dataclass
class Step:
    t: float
    x: np.ndarray
    P: np.ndarray
    mode_probabilities: np.ndarray
    map_mode: int


def steps(ned: np.ndarray) -> list[Step]:
    """(T, 3) positions [m] -> estimates with psi 90 deg, sigmas 1, 2, 3 m and 1 deg."""
    P = np.diag([1.0, 4.0, 9.0, math.radians(1.0) ** 2])
    return [Step(1.56e9 + i, np.array([*p, math.pi / 2]), P, np.array([0.25, 0.75]), 1)
            for i, p in enumerate(ned)]


NED = np.array([[0.0, 0.0, 0.0], [12_345.6, -54_321.0, -3_000.0], [-80_000.0, 95_000.0, 500.0]])


def frame(projection="tangent_plane"):
    return estimates_frame(steps(NED), flight_id="4b43ac_20190524T211839Z", icao24="4b43ac",
                           callsign="REGA1", datum=DATUM, projection=projection, mode_names=MODES)


def test_latitude_longitude_altitude_are_the_tangent_plane_inverted_as_pymap3d_does():
    f = frame()
    lat, lon, h = pymap3d.ned2geodetic(NED[:, 0], NED[:, 1], NED[:, 2],
                                       DATUM.lat_deg, DATUM.lon_deg, DATUM.h_m)
    metres_per_deg = 6.4e6 * math.pi / 180  # a lower bound of a degree of latitude [m]
    assert np.max(np.abs(f["latitude"] - lat)) * metres_per_deg < 1e-3
    assert np.max(np.abs(f["longitude"] - lon)) * metres_per_deg * math.cos(math.radians(48)) < 1e-3
    assert np.max(np.abs(f["altitude_m"] - h)) < 1e-3
    np.testing.assert_allclose(f["altitude"], h / 0.3048, atol=1e-3 / 0.3048)  # ft by hand


def test_great_circle_output_is_the_point_at_that_distance_and_bearing_on_the_sphere():
    f = frame("great_circle")
    # the sphere's haversine distance and initial bearing from the datum, by hand
    p1, p2 = math.radians(DATUM.lat_deg), np.radians(f["latitude"].to_numpy())
    dl = np.radians(f["longitude"].to_numpy() - DATUM.lon_deg)
    a = np.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * np.cos(p2) * np.sin(dl / 2) ** 2
    dist = 2 * MEAN_EARTH_RADIUS * np.arcsin(np.sqrt(a))
    bearing = np.arctan2(np.sin(dl) * np.cos(p2),
                         math.cos(p1) * np.sin(p2) - math.sin(p1) * np.cos(p2) * np.cos(dl))
    np.testing.assert_allclose(dist, np.hypot(NED[:, 0], NED[:, 1]), atol=1e-3)
    moved = dist > 0
    expected = np.arctan2(NED[moved, 1], NED[moved, 0])
    np.testing.assert_allclose(dist[moved] * bearing[moved], dist[moved] * expected, atol=1e-3)
    np.testing.assert_allclose(f["altitude_m"], DATUM.h_m - NED[:, 2], atol=1e-3)


def test_frame_columns_sigmas_in_degrees_and_utc_timestamps():
    f = frame()
    for name in ("flight_id", "icao24", "callsign", "timestamp", "t_s", "latitude", "longitude",
                 "altitude_m", "n_m", "e_m", "d_m", "psi_deg", "sigma_n_m", "sigma_e_m", "sigma_d_m",
                 "sigma_psi_deg", "map_mode", "p_level", "p_turn"):
        assert name in f.columns
    assert f["psi_deg"].iloc[0] == pytest.approx(90.0)
    assert list(f.iloc[0][["sigma_n_m", "sigma_e_m", "sigma_d_m"]]) == pytest.approx([1.0, 2.0, 3.0])
    assert f["sigma_psi_deg"].iloc[0] == pytest.approx(1.0)
    assert f["map_mode"].iloc[0] == "turn"
    assert f["timestamp"].iloc[0] == pd.Timestamp("2019-06-08 13:20:00", tz="UTC")  # 1.56e9 s by hand


def test_dataset_is_read_back_partitioned_by_flight_and_summarised(tmp_path):
    ds = FlightDataset(tmp_path)
    a, b = frame(), frame().assign(flight_id="3c6444_20180801T050000Z", icao24="3c6444")
    ds.write("4b43ac_20190524T211839Z", a)
    ds.write("3c6444_20180801T050000Z", b)
    ds.add_summary({"flight_id": "4b43ac_20190524T211839Z", "rejected_fix_repeated": 2})
    ds.add_summary({"flight_id": "3c6444_20180801T050000Z"})
    ds.close()
    assert ds.done_flights() == {"4b43ac_20190524T211839Z", "3c6444_20180801T050000Z"}
    back = pd.read_parquet(tmp_path / "estimates")
    assert sorted(back["flight_id"].astype(str).unique()) == ["3c6444_20180801T050000Z",
                                                              "4b43ac_20190524T211839Z"]
    one = back[back["flight_id"] == "4b43ac_20190524T211839Z"]
    np.testing.assert_array_equal(one["latitude"].to_numpy(), a["latitude"].to_numpy())
    assert str(one["timestamp"].dt.tz) == "UTC"
    summary = pd.read_csv(tmp_path / "summary.csv")
    assert dict(zip(summary["flight_id"], summary["rejected_fix_repeated"], strict=True)) == {
        "4b43ac_20190524T211839Z": 2, "3c6444_20180801T050000Z": 0}
    polars = pytest.importorskip("polars")
    pl = polars.read_parquet(str(tmp_path / "estimates" / "**" / "*.parquet"), hive_partitioning=True)
    assert pl.height == len(back) and "flight_id" in pl.columns


def test_a_rerun_keeps_the_summary_rows_of_the_flights_it_did_not_redo(tmp_path):
    first = FlightDataset(tmp_path)
    first.add_summary({"flight_id": "a", "status": "ok"})
    first.add_summary({"flight_id": "b", "status": "failed"})
    first.close()
    second = FlightDataset(tmp_path)
    second.add_summary({"flight_id": "b", "status": "ok"})
    table = second.close()
    assert dict(zip(table["flight_id"], table["status"], strict=True)) == {"a": "ok", "b": "ok"}


def test_the_dataset_has_what_traffic_needs_and_traffic_reads_it_where_it_imports(tmp_path):
    ds = FlightDataset(tmp_path)
    ds.write("4b43ac_20190524T211839Z", frame())
    back = pd.read_parquet(tmp_path / "estimates")
    # traffic's Traffic(df) needs these; timestamp tz-aware UTC, altitude in ft
    assert {"timestamp", "icao24", "latitude", "longitude", "altitude", "callsign"} <= set(back.columns)
    assert str(back["timestamp"].dt.tz) == "UTC"
    traffic_core = pytest.importorskip("traffic.core")  # traffic 2.13 does not import with pandas 3
    assert sum(1 for _ in traffic_core.Traffic(back)) == 1  # one flight


def test_a_run_killed_before_its_close_loses_no_summary_row_of_a_flight_it_finished(tmp_path):
    """shepf-fleet killed (SIGKILL, out of memory) never reaches close(): the rows of the flights
    it wrote are on disk all the same, and the next run's summary has them beside its own."""
    killed = FlightDataset(tmp_path)
    killed.write("a", frame())
    killed.add_summary({"flight_id": "a", "status": "ok", "estimates": 5})
    killed.add_summary({"flight_id": "b", "status": "failed", "reason": "ValueError: x"})
    del killed  # no close
    rerun = FlightDataset(tmp_path)
    assert rerun.done_flights() == {"a"}
    rerun.add_summary({"flight_id": "b", "status": "ok", "estimates": 7})
    table = rerun.close()
    assert dict(zip(table["flight_id"], table["status"], strict=True)) == {"a": "ok", "b": "ok"}
    assert dict(zip(table["flight_id"], table["estimates"], strict=True)) == {"a": 5, "b": 7}
    assert not list((tmp_path / "summary_rows").glob("*.parquet"))  # folded into summary.parquet
    again = FlightDataset(tmp_path).close()  # nothing new: the closed summary as it was
    assert dict(zip(again["flight_id"], again["estimates"], strict=True)) == {"a": 5, "b": 7}
