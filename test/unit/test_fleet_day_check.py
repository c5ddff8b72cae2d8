"""benchmarks/fleet_day.py's check of a whole-table fleet run, on a hand-made run: which
flights count as estimated, skipped, failed, not done, and which fail the target."""
import importlib.util
from pathlib import Path

import pandas as pd

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "fleet_day.py"


def load():
    spec = importlib.util.spec_from_file_location("fleet_day", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_check_counts_each_flight_once_and_fails_a_done_flight_without_estimates():
    fleet_day = load()
    flights = pd.DataFrame({"flight_id": ["a", "b", "c", "d", "e"], "fixes": [100, 50, 40, 2, 30]})
    summary = pd.DataFrame({"flight_id": ["a", "b", "d", "e"],
                            "status": ["ok", "skipped", "skipped", "failed"],
                            "reason": ["", "every fix gated", "2 fixes", "ValueError: x"],
                            "span_s": [3600.0, 1800.0, 10.0, 60.0], "wall_s": [36.0, 9.0, 0.1, 0.5]})
    rows, missing = fleet_day.check(flights, summary, estimated={"a"})
    got = dict(rows)
    assert got["flights in the table"] == 5 and got["flights done (a summary row)"] == 4
    assert got["flights with >= 3 fixes"] == 4 and got["flights with < 3 fixes"] == 1
    assert (got["  done, with estimates"], got["  done, skipped"], got["  done, failed"],
            got["  not done yet"]) == (1, 1, 1, 1)
    assert sorted(missing["flight_id"]) == ["b", "e"]  # done with >= 3 fixes, no estimates
    assert got["flight hours done"] == round((3600 + 1800 + 60) / 3600, 1)
    assert got["estimator s per flight hour"] == round((36 + 9 + 0.5) / ((3600 + 1800 + 60) / 3600), 1)
