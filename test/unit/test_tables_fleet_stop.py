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
import pytest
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


@pytest.mark.parametrize("sig, to_group", [(signal.SIGINT, True), (signal.SIGTERM, False)],
                         ids=["ctrl-c", "sigterm"])
def test_a_stopped_fleet_run_writes_what_it_did_and_the_rerun_finishes_the_rest(tmp_path, sig, to_group):
    table, out = _table(tmp_path), tmp_path / "fleet"
    args = [str(table), "--out", str(out), "--workers", "1", "--no-progress",
            "--params", str(fast_params(tmp_path)), "--model", "base_turn"]
    proc = subprocess.Popen([sys.executable, "-m", "shepf_ros.io.tables.fleet", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_default_sigint)
    rows = out / "summary_rows"
    deadline = time.monotonic() + 180.0
    while not (rows.is_dir() and any(rows.glob("*.parquet"))):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no flight done in 180 s"
        time.sleep(0.05)
    os.killpg(proc.pid, sig) if to_group else proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=60.0)
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "interrupted: the flights done so far are written" in err
    assert "Traceback" not in err
    deadline = time.monotonic() + 10.0  # the workers end with the cluster's close
    while _group_alive(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _group_alive(proc.pid), "a worker process outlived shepf-fleet"
    done = pd.read_parquet(out / "summary.parquet")
    assert not rows.exists()
    assert 1 <= len(done) < FLIGHTS and (done["status"] == "ok").all()
    assert fleet.main(args) == 0
    summary = pd.read_parquet(out / "summary.parquet")
    assert len(summary) == FLIGHTS and summary["flight_id"].is_unique and (summary["status"] == "ok").all()
    assert set(done["flight_id"]) <= set(summary["flight_id"])
