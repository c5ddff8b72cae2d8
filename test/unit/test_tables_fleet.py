"""``shepf-fleet``: flights as dask tasks give the serial replay's estimates bit for bit; a
failed flight is a summary row, the others go on; a rerun skips the flights written."""
from __future__ import annotations

import numpy as np
import pandas as pd
from table_flights import T0, fast_params, flight_rows, interleaved

from shepf_ros.io.replay import cli
from shepf_ros.io.tables import fleet

NUMERIC = ["t_s", "latitude", "longitude", "altitude_m", "n_m", "e_m", "d_m", "psi_deg",
           "sigma_n_m", "sigma_e_m", "sigma_d_m", "sigma_psi_deg"]
NEAR = {"lat0": 29.25, "lon0": 90.85}  # beside the base_turn model's datum (29.3, 90.9)


def test_fleet_equals_the_serial_replay_reports_a_failed_flight_and_reruns_only_what_is_missing(
        tmp_path, capsys):
    params = fast_params(tmp_path)
    table = interleaved(flight_rows("780a1b", T0, 30, **NEAR),
                        flight_rows("780a2c", T0 + 3, 30, track_deg=180.0, vertical_rate_fpm=900.0, **NEAR),
                        flight_rows("4b43ac", T0 + 7, 30))  # 7000 km from the model's datum: fails
    table.to_parquet(tmp_path / "t.parquet")
    common = ["--params", str(params), "--model", "base_turn", "--no-progress"]
    assert fleet.main([str(tmp_path / "t.parquet"), "--out", str(tmp_path / "fleet"), "--workers", "2",
                       *common]) == 0
    assert cli.main([str(tmp_path / "t.parquet"), "--out", str(tmp_path / "serial"), *common]) == 0
    summary = pd.read_csv(tmp_path / "fleet" / "summary.csv").set_index("flight_id")
    assert summary.loc["4b43ac_20180801T070007Z", "status"] == "failed"
    assert "is for another place" in summary.loc["4b43ac_20180801T070007Z", "reason"]
    assert (summary.drop(index="4b43ac_20180801T070007Z")["status"] == "ok").all()
    fleet_est = pd.read_parquet(tmp_path / "fleet" / "estimates")
    serial_est = pd.read_parquet(tmp_path / "serial" / "estimates")
    assert set(fleet_est["flight_id"].astype(str)) == {"780a1b_20180801T070000Z", "780a2c_20180801T070003Z"}
    for flight_id, mine in fleet_est.groupby("flight_id", observed=True):
        theirs = serial_est[serial_est["flight_id"] == flight_id]
        assert len(mine) == len(theirs) > 20
        np.testing.assert_array_equal(mine.sort_values("t_s")[NUMERIC].to_numpy(),
                                      theirs.sort_values("t_s")[NUMERIC].to_numpy())
    written = {p: p.stat().st_mtime_ns for p in (tmp_path / "fleet" / "estimates").rglob("*.parquet")}
    capsys.readouterr()
    # a rerun of the flights done: nothing to do (no cluster started), the files untouched
    assert fleet.main([str(tmp_path / "t.parquet"), "--out", str(tmp_path / "fleet"), "--icao24",
                       "780a1b,780a2c", *common]) == 0
    assert "2 flights already written" in capsys.readouterr().out
    assert written == {p: p.stat().st_mtime_ns for p in (tmp_path / "fleet" / "estimates").rglob("*.parquet")}
    assert len(pd.read_csv(tmp_path / "fleet" / "summary.csv")) == 3  # the failed row kept


def test_fleet_errors_are_one_line_exit_2(tmp_path, capsys):
    flight_rows("4b43ac", T0, 5).drop(columns=["icao24"]).to_csv(tmp_path / "t.csv", index=False)
    assert fleet.main([str(tmp_path / "t.csv"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "missing required column 'icao24'" in err
    assert fleet.main([str(tmp_path / "t.csv")]) == 2  # no --out
    assert "--out" in capsys.readouterr().err


def test_the_longest_flights_run_first(tmp_path):
    """On one worker the flights run one at a time in the order the scheduler picks: the most
    rows first (so that on many workers no long flight is left to the end)."""
    from dataclasses import replace

    from dask.distributed import Client, LocalCluster

    from shepf_ros.estimation.params import EstimatorParams
    from shepf_ros.io.tables.columns import normalise
    from shepf_ros.io.tables.flights import split_flights
    from shepf_ros.io.tables.output import FlightDataset

    table = interleaved(flight_rows("780a1b", T0, 12, **NEAR), flight_rows("780a2c", T0 + 3, 40, **NEAR),
                        flight_rows("780a3d", T0 + 5, 25, **NEAR))
    flights = split_flights(normalise(table))
    params = replace(EstimatorParams.from_yaml(fast_params(tmp_path)), model_file="base_turn")
    one_worker = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None)
    with one_worker as cluster, Client(cluster) as client:
        dataset = FlightDataset(tmp_path / "out")
        fleet.run_fleet(flights, params, dataset, client)
    rows = [row["rows"] for row in dataset.summary_rows]
    assert len(rows) == 3 and rows == sorted(rows, reverse=True)


def test_the_local_cluster_workers_keep_glibcs_dynamic_mmap_threshold_and_do_not_profile(monkeypatch):
    """dask sets MALLOC_TRIM_THRESHOLD_=65536 for its workers, which turns off glibc's dynamic
    mmap threshold and costs the filter 9-17 % per flight, and samples their stacks every 10 ms
    for a dashboard; shepf-fleet's cluster does neither (and keeps dask's one-BLAS-thread
    setting)."""
    import os

    import dask
    from dask.distributed import Client

    def worker_state():
        return dict(os.environ), dask.config.get("distributed.worker.profile.enabled")

    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)  # not inherited from this process
    with fleet.local_cluster(1) as cluster, Client(cluster) as client:
        environ, profiling = next(iter(client.run(worker_state).values()))
    assert "MALLOC_TRIM_THRESHOLD_" not in environ
    assert environ.get("OPENBLAS_NUM_THREADS") == "1"
    assert profiling is False


def test_an_unreachable_scheduler_and_workers_without_the_package_are_one_line_exit_2(
        tmp_path, capsys, monkeypatch):
    """--scheduler where nothing listens, and a scheduler whose worker cannot set up (here: as if
    shepf_ros were not installed there), each give one error line and exit 2, no traceback."""
    import socket

    from dask.distributed import LocalCluster

    flight_rows("780a1b", T0, 30, **NEAR).to_csv(tmp_path / "t.csv", index=False)
    common = ["--params", str(fast_params(tmp_path)), "--model", "base_turn", "--no-progress"]
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(fleet, "SCHEDULER_TIMEOUT_S", 2.0)
    assert fleet.main([str(tmp_path / "t.csv"), "--out", str(tmp_path / "a"), "--scheduler",
                       f"tcp://127.0.0.1:{port}", *common]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"cannot reach the dask scheduler at tcp://127.0.0.1:{port}" in err

    def not_installed(model_file):
        raise ModuleNotFoundError("No module named 'shepf_ros'")

    monkeypatch.setattr(fleet, "warm_worker", not_installed)  # the in-process worker runs this module's
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None,
                      silence_logs=50) as cluster:
        assert fleet.main([str(tmp_path / "t.csv"), "--out", str(tmp_path / "b"), "--scheduler",
                           cluster.scheduler_address, *common]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "a dask worker could not set up shepf_ros (ModuleNotFoundError: No module named 'shepf_ros')" \
        in err
