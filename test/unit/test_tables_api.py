"""``shepf_ros.refine``: the table replay on a DataFrame, and an import that costs nothing."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pandas as pd
from table_flights import T0, fast_params, flight_rows, interleaved

from shepf_ros import refine
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.io.replay import cli
from shepf_ros.io.tables.run import table_defaults

NUMERIC = ["t_s", "latitude", "longitude", "altitude_m", "n_m", "e_m", "d_m", "psi_deg", "sigma_n_m"]


def test_importing_shepf_ros_loads_no_rclpy_pandas_or_filter():
    code = ("import sys, shepf_ros; from shepf_ros import refine; "
            "print(sorted(m for m in ('rclpy', 'pandas', 'numba', 'numpy', 'scipy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_refine_gives_what_the_command_line_writes_for_each_flight(tmp_path):
    params = replace(EstimatorParams(), method="sr_ukf", rate_hz=1.0)
    table = interleaved(flight_rows("4b43ac", T0, 30), flight_rows("3c6444", T0 + 4, 30, track_deg=180.0))
    got = refine(table, params=params)
    assert set(got["flight_id"]) == {"4b43ac_20180801T070000Z", "3c6444_20180801T070004Z"}
    assert list(got.attrs["summary"]["status"]) == ["ok", "ok"]
    table.to_parquet(tmp_path / "t.parquet")
    assert cli.main([str(tmp_path / "t.parquet"), "--out", str(tmp_path / "o"), "--no-progress",
                     "--params", str(fast_params(tmp_path))]) == 0
    written = pd.read_parquet(tmp_path / "o" / "estimates")
    for flight_id, mine in got.groupby("flight_id"):
        theirs = written[written["flight_id"] == flight_id].sort_values("t_s")
        np.testing.assert_array_equal(mine[NUMERIC].to_numpy(), theirs[NUMERIC].to_numpy())


def test_refine_smooth_is_the_replays_smoother_over_the_same_steps(tmp_path):
    params = replace(EstimatorParams(), method="sr_ukf", rate_hz=1.0)
    table = flight_rows("4b43ac", T0, 30, vertical_rate_fpm=600.0)
    filtered, smoothed = refine(table, params=params), refine(table, smooth=True, params=params)
    np.testing.assert_array_equal(filtered["t_s"], smoothed["t_s"])
    # the smoother uses the later fixes too: the same steps, other values, smaller sigmas
    assert not np.allclose(filtered["n_m"], smoothed["n_m"], atol=1e-6)
    assert (smoothed["sigma_n_m"] <= filtered["sigma_n_m"] + 1e-9).all()
    assert smoothed["sigma_n_m"].iloc[0] < filtered["sigma_n_m"].iloc[0]


def test_a_table_without_a_parameter_file_runs_on_the_1_hz_grid(tmp_path):
    """Rows every 5 s: the tables' default grid (1 Hz) puts one estimate per second between
    them; the parameter file's 10 Hz (given explicitly) ten."""
    table = flight_rows("4b43ac", T0, 60, period_s=5.0)
    fast = replace(EstimatorParams(), method="sr_ukf")
    default_grid = refine(table, params=table_defaults(fast))
    assert refine(table, params=None)["t_s"].diff().median() == default_grid["t_s"].diff().median()
    steps = np.diff(default_grid["t_s"].to_numpy())
    assert np.allclose(np.median(steps), 1.0)
    ten_hz = refine(table, params=replace(fast, rate_hz=10.0))
    assert np.allclose(np.median(np.diff(ten_hz["t_s"].to_numpy())), 0.1)
    assert table_defaults(EstimatorParams()).rate_hz == 1.0 != EstimatorParams().rate_hz
