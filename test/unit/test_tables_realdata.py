"""The table path against the bag path on a real flight (``../shared/realdata/adsb_opensky``),
and the bag replay's geodetic columns against pymap3d.

The shared bags were made from the CSV beside them with the fixes stamped at ``timestamp``
(``t``), not at OpenSky's ``last_position`` (the fix's receive time) that the table reader uses
when a table has it: read without that column, the CSV must give the bag's samples exactly,
and so its estimates, bit for bit."""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pymap3d
import pytest
from table_flights import fast_params

from shepf_ros.estimation.model_and_datum import load_configured_model
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.io.replay import cli
from shepf_ros.io.replay.run import FilterPass
from shepf_ros.io.replay.sources import open_source
from shepf_ros.io.tables.flights import split_flights
from shepf_ros.io.tables.reading import read_table
from shepf_ros.io.tables.samples import flight_samples

REALDATA = Path(os.environ.get("SHEPF_REALDATA", Path(__file__).parents[3] / "shared" / "realdata"))
ADSB = REALDATA / "adsb_opensky"
pytestmark = pytest.mark.skipif(not ADSB.is_dir(), reason=f"no real recordings at {ADSB}")
FIRST_S = 30.0  # the estimates compared over the flight's first seconds (the samples over all of it)


def bag_samples(bag: Path, params) -> list:
    source = open_source(bag, params, {})
    try:
        return [ev.sample for ev in source.events()
                if ev.role not in (None, "truth") and ev.sample is not None]
    finally:
        source.close()


def table_samples(table_csv: Path, tmp_path: Path, drop=("last_position",)):
    copy = tmp_path / "table.csv"
    pd.read_csv(table_csv).drop(columns=list(drop)).to_csv(copy, index=False)
    (flight,) = split_flights(read_table(copy))
    return flight, *flight_samples(flight.rows)


def same_sample(a, b) -> bool:
    if type(a) is not type(b):
        return False
    for name, value in vars(a).items():
        other = getattr(b, name)
        if isinstance(value, np.ndarray) or isinstance(other, np.ndarray):
            if not np.array_equal(value, other):
                return False
        elif not (value == other or (value != value and other != other)):  # NaN altitude: equal
            return False
    return True


def test_the_rega_csv_read_as_a_table_gives_the_bags_samples_and_estimates(tmp_path):
    params = EstimatorParams()
    model = load_configured_model(params)
    from_bag = bag_samples(ADSB / "rega_helicopter_zurich", params)
    flight, from_table, counts = table_samples(ADSB / "rega_helicopter_zurich.csv", tmp_path)
    assert flight.flight_id == "4b43ac_20190524T211839Z" and flight.callsign == "REGA1"
    assert len(from_table) == len(from_bag) == 3 * 339 and not counts
    assert all(same_sample(a, b) for a, b in zip(from_table, from_bag, strict=True))
    t_end = from_bag[0].stamp + FIRST_S
    estimates = [list(FilterPass(params, model).estimates([s for s in samples if s.stamp < t_end]))
                 for samples in (from_bag, from_table)]
    assert len(estimates[0]) == len(estimates[1]) > 250
    for a, b in zip(*estimates, strict=True):
        assert a.t == b.t and np.array_equal(a.x, b.x) and np.array_equal(a.P, b.P)
        assert np.array_equal(a.mode_probabilities, b.mode_probabilities)


def test_with_last_position_the_fixes_are_stamped_when_received_and_stale_ones_dropped(tmp_path):
    rows = list(csv.DictReader((ADSB / "rega_helicopter_zurich.csv").open()))
    received = [int(r["last_position"]) / 1e3 for r in rows]
    fresh = [t for i, t in enumerate(received) if i == 0 or t != received[i - 1]]
    _, samples, counts = table_samples(ADSB / "rega_helicopter_zurich.csv", tmp_path, drop=())
    fixes = [s.stamp for s in samples if type(s).__name__ == "FixSample"]
    assert fixes == pytest.approx(sorted(fresh), abs=1e-6)
    assert counts.get("stale_position", 0) == len(rows) - len(fresh)


def test_bag_replay_estimates_csv_has_latitude_longitude_altitude_as_pymap3d_gives(tmp_path):
    out = tmp_path / "o"
    assert cli.main([str(ADSB / "rega_helicopter_zurich"), "--out", str(out), "--no-progress", "--no-plot",
                     "--params", str(fast_params(tmp_path))]) == 0
    lat0, lon0, h0 = json.loads((out / "summary.json").read_text())["datum"]
    est = pd.read_csv(out / "estimates.csv")
    lat, lon, h = pymap3d.ned2geodetic(est["n_m"], est["e_m"], est["d_m"], lat0, lon0, h0)
    n, e, d = pymap3d.geodetic2ned(est["latitude"], est["longitude"], est["altitude_m"], lat, lon, h)
    assert len(est) > 300 and np.max(np.sqrt(n**2 + e**2 + d**2)) < 1e-3  # [m]
