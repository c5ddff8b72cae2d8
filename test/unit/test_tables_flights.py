"""``shepf-replay TABLE``: a table of many aircraft -> flights, each estimated as if alone.

The oracle of a flight in a mixed table is the same flight replayed from a table of its rows
only (another file format, other column names through ``--columns``): splitting by aircraft
and by gaps must neither mix aircraft nor change a flight's estimates."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from table_flights import T0, fast_params, flight_rows, interleaved

from shepf_ros.io.replay import cli

NUMERIC = ["t_s", "latitude", "longitude", "altitude_m", "n_m", "e_m", "d_m", "psi_deg",
           "sigma_n_m", "sigma_e_m", "sigma_d_m", "sigma_psi_deg"]


def replay_table(table_path, out, params, *extra):
    return cli.main([str(table_path), "--out", str(out), "--no-progress", "--params", str(params), *extra])


def read_estimates(out) -> dict[str, pd.DataFrame]:
    frame = pd.read_parquet(out / "estimates")
    return {str(k): g.sort_values("t_s").reset_index(drop=True) for k, g in frame.groupby("flight_id",
                                                                                          observed=True)}


def test_three_interleaved_aircraft_one_with_a_gap_give_four_flights_each_as_if_alone(tmp_path, capsys):
    params = fast_params(tmp_path)
    a = flight_rows("4b43ac", T0, 40, track_deg=90.0)
    b = flight_rows("3c6444", T0 + 10, 40, lat0=47.2, track_deg=200.0, vertical_rate_fpm=1200.0)
    c1 = flight_rows("400abc", T0 + 5, 30, lat0=46.8, lon0=7.5, track_deg=10.0)
    c2 = flight_rows("400abc", T0 + 5 + 30 + 1200, 30, lat0=46.9, lon0=7.6, track_deg=300.0,
                     vertical_rate_fpm=-800.0)  # the same aircraft after 20 minutes: a new flight
    table = interleaved(a, b, c1, c2)
    table.to_parquet(tmp_path / "day.parquet")
    assert replay_table(tmp_path / "day.parquet", tmp_path / "mixed", params) == 0
    printed = capsys.readouterr().out
    assert "ok 4" in printed
    mixed = read_estimates(tmp_path / "mixed")
    expected_ids = {"4b43ac_20180801T070000Z", "3c6444_20180801T070010Z", "400abc_20180801T070005Z",
                    "400abc_20180801T072035Z"}
    assert set(mixed) == expected_ids
    summary = pd.read_csv(tmp_path / "mixed" / "summary.csv")
    assert sorted(summary["flight_id"]) == sorted(expected_ids) and (summary["status"] == "ok").all()
    assert dict(zip(summary["flight_id"], summary["rows"], strict=True))["400abc_20180801T072035Z"] == 30
    for i, rows in enumerate((a, b, c1, c2)):  # each flight alone, as CSV with its own column names
        alone = rows.rename(columns={"timestamp": "time", "icao24": "hex", "altitude": "baro_ft"})
        alone.to_csv(tmp_path / f"alone{i}.csv", index=False)
        out = tmp_path / f"alone{i}"
        assert replay_table(tmp_path / f"alone{i}.csv", out, params,
                            "--columns", "timestamp=time,icao24=hex,altitude=baro_ft") == 0
        (flight_id, single), = read_estimates(out).items()
        got = mixed[flight_id]
        assert len(got) == len(single) > 20
        np.testing.assert_array_equal(got[NUMERIC].to_numpy(), single[NUMERIC].to_numpy())
        assert (got["map_mode"] == single["map_mode"]).all() and (got["icao24"] == rows["icao24"][0]).all()


def test_flight_gap_option_splits_at_the_gap_given(tmp_path):
    params = fast_params(tmp_path)
    rows = interleaved(flight_rows("4b43ac", T0, 20), flight_rows("4b43ac", T0 + 20 + 120, 20))
    rows.to_parquet(tmp_path / "t.parquet")
    assert replay_table(tmp_path / "t.parquet", tmp_path / "one", params) == 0  # 2 min < 10 min
    assert len(read_estimates(tmp_path / "one")) == 1
    assert replay_table(tmp_path / "t.parquet", tmp_path / "two", params, "--flight-gap", "60") == 0
    assert len(read_estimates(tmp_path / "two")) == 2


def test_bad_rows_are_counted_in_the_summary_none_lost(tmp_path):
    params = fast_params(tmp_path)
    rows = flight_rows("4b43ac", T0, 40)
    rows["onground"] = False
    rows.loc[[3, 17], ["latitude", "longitude"]] = np.nan  # NaN position: no fix from these rows
    duplicate = rows.iloc[[10, 11]]  # the same times again (another receiver): dropped
    ground = flight_rows("4b43ac", T0 - 30, 5).assign(onground=True)  # taxiing before take-off
    parked = flight_rows("3c6444", T0, 3).assign(onground=True)  # never airborne: no flight to run
    table = pd.concat([rows.iloc[:20], duplicate, rows.iloc[25:], rows.iloc[20:25], ground, parked],
                      ignore_index=True)  # rows 20-24 after 25-39: 15 rows above them are later
    table.to_csv(tmp_path / "t.csv", index=False)
    assert replay_table(tmp_path / "t.csv", tmp_path / "o", params) == 0
    summary = pd.read_csv(tmp_path / "o" / "summary.csv").set_index("icao24")
    assert summary["rows"].sum() == len(table)
    assert summary.loc["3c6444", "status"] == "skipped" and summary.loc["3c6444", "rows_on_ground"] == 3
    s = summary.loc["4b43ac"]
    assert s["rows"] == 40 + 2 + 5
    assert s["rows_position_missing"] == 2
    assert s["rows_duplicate_timestamp"] == 2
    assert s["rows_on_ground"] == 5
    assert s["rows_unsorted"] == 5 + 5  # rows 20-24, then the ground rows (earlier than all)
    assert s["fixes"] == 40 - 2
    est = read_estimates(tmp_path / "o")["4b43ac_20180801T070000Z"]
    assert est["t_s"].is_monotonic_increasing and est["t_s"].iloc[-1] == pytest.approx(T0 + 39)


@pytest.mark.parametrize("drop", ["latitude", "icao24", "timestamp"])
def test_a_missing_required_column_is_one_line_naming_it_exit_2(tmp_path, capsys, drop):
    flight_rows("4b43ac", T0, 5).drop(columns=[drop]).to_parquet(tmp_path / "t.parquet")
    assert cli.main([str(tmp_path / "t.parquet"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"missing required column '{drop}'" in err


def test_no_altitude_at_all_unreadable_files_and_bad_options_are_one_line_exit_2(tmp_path, capsys):
    flight_rows("4b43ac", T0, 5).drop(columns=["altitude", "geoaltitude"]).to_csv(tmp_path / "a.csv")
    (tmp_path / "b.parquet").write_text("not parquet")
    (tmp_path / "c.csv").write_text("")
    flight_rows("4b43ac", T0, 5).to_csv(tmp_path / "ok.csv", index=False)
    cases = [([str(tmp_path / "a.csv")], "'altitude' or 'geoaltitude'"),
             ([str(tmp_path / "b.parquet")], "cannot read"),
             ([str(tmp_path / "c.csv")], "cannot read"),
             ([str(tmp_path / "missing.jsonl")], "no such file"),
             ([str(tmp_path / "ok.csv"), "--columns", "speed"], "not new=old"),
             ([str(tmp_path / "ok.csv"), "--columns", "velocity=gs"], "unknown column 'velocity'"),
             ([str(tmp_path / "ok.csv"), "--flight-gap", "0"], "--flight-gap must be positive"),
             ([str(tmp_path / "ok.csv"), "--icao24", "ffffff"], "no flight of these aircraft")]
    for args, message in cases:
        assert cli.main([*args, "--out", str(tmp_path / "o")]) == 2, args
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err, (args, err)


def test_table_options_with_a_bag_are_refused(tmp_path, capsys):
    assert cli.main(["--limit", "3", "--out", str(tmp_path / "o")]) == 2
    assert "--limit: for table inputs only" in capsys.readouterr().err
