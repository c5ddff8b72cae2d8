"""``shepf-fleet`` stopped as a user or a batch system stops it: Ctrl-C (SIGINT to the whole
process group, workers included) and SIGTERM to the main process. Either way it exits 130
within seconds, writes the summary of the flights done, leaves no process behind, and a rerun
finishes only the missing flights."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pandas as pd
from table_flights import T0, fast_params, flight_rows, interleaved

from shepf_ros.io.tables import fleet

FLIGHTS = 12


def _table(tmp_path):
    table = interleaved(*(flight_rows(f"780a{k:02x}", T0 + k, 120, lat0=29.25, lon0=90.85)
                          for k in range(FLIGHTS)))
    path = tmp_path / "t.parquet"
    table.to_parquet(path)
    return path


def _default_sigint():
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # as in a terminal, whatever this test inherited


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _start(args):
    return subprocess.Popen([sys.executable, "-m", "shepf_ros.io.tables.fleet", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_default_sigint)


def _stop_after_a_flight(proc, rows, stop) -> str:
    """Wait until ``proc`` writes a new summary row into ``rows``, then ``stop(proc)``; its
    stderr, once it has ended (SIGKILL to its group after 60 s)."""
    before = set(rows.glob("*.parquet")) if rows.is_dir() else set()
    deadline = time.monotonic() + 180.0
    while not (rows.is_dir() and set(rows.glob("*.parquet")) - before):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no flight done in 180 s"
        time.sleep(0.05)
    stop(proc)
    try:
        _, err = proc.communicate(timeout=60.0)
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    return err


def _check_stopped(proc, err, out, done_before: int) -> pd.DataFrame:
    assert proc.returncode == 130, err
    assert "interrupted: the flights done so far are written" in err
    assert "Traceback" not in err
    deadline = time.monotonic() + 10.0  # the workers end with the cluster's close
    while _group_alive(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _group_alive(proc.pid), "a worker process outlived shepf-fleet"
    assert not (out / "summary_rows").exists()
    done = pd.read_parquet(out / "summary.parquet")
    assert done_before < len(done) < FLIGHTS and (done["status"] == "ok").all()
    return done


def test_a_stopped_fleet_run_writes_what_it_did_and_the_rerun_finishes_the_rest(tmp_path):
    """Ctrl-C (SIGINT to the process group, as a terminal sends it), then a rerun stopped by
    SIGTERM to the main process only (``kill PID``), then a rerun to the end."""
    table, out = _table(tmp_path), tmp_path / "fleet"
    args = [str(table), "--out", str(out), "--workers", "1", "--no-progress",
            "--params", str(fast_params(tmp_path)), "--model", "base_turn"]
    proc = _start(args)
    err = _stop_after_a_flight(proc, out / "summary_rows", lambda p: os.killpg(p.pid, signal.SIGINT))
    first = _check_stopped(proc, err, out, 0)
    proc = _start(args)
    err = _stop_after_a_flight(proc, out / "summary_rows", lambda p: p.send_signal(signal.SIGTERM))
    second = _check_stopped(proc, err, out, len(first))
    assert set(first["flight_id"]) < set(second["flight_id"])
    assert fleet.main(args) == 0
    summary = pd.read_parquet(out / "summary.parquet")
    assert len(summary) == FLIGHTS and summary["flight_id"].is_unique and (summary["status"] == "ok").all()
    assert set(second["flight_id"]) < set(summary["flight_id"])
