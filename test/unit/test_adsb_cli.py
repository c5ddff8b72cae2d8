"""``shepf-adsb``: a recording in, one Parquet flight per aircraft out; bad input is one line
and exit code 2, never a traceback."""
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from shepf_ros.core.geodesy import Datum
from shepf_ros.io.adsb.cli import main

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from adsb_synthetic import straight_flight  # noqa: E402

RECEIVER = Datum(48.7, 2.3, 100.0)


def _recording(tmp_path) -> Path:
    rows = []
    for icao, start in ((0x4840D6, (0.0, 0.0, -3000.0)), (0x3C6444, (8e3, 3e3, -5000.0))):
        rows += straight_flight(icao, RECEIVER, 1.7e9, 8.0, start_ned=start, callsign="CLI")
    rows.sort(key=lambda r: r.stamp)
    path = tmp_path / "two.jsonl"
    path.write_text("".join(json.dumps({"timestamp": r.stamp, "frame": r.hex}) + "\n" for r in rows)
                    + '{"timestamp": 1.0, "frame": "zz"}\n')
    return path


def test_two_aircraft_two_flights(tmp_path, capsys):
    out = tmp_path / "out"
    code = main([str(_recording(tmp_path)), "--out", str(out), "--particles", "20",
                 "--receiver", "[48.7, 2.3, 100.0]"])
    assert code == 0
    table = pd.read_parquet(out / "estimates")
    assert set(table["icao24"]) == {"4840d6", "3c6444"} and set(table["callsign"]) == {"CLI"}
    assert table["latitude"].between(48.6, 48.9).all() and (table["altitude_m"] > 2000).all()
    summary = pd.read_csv(out / "summary.csv")
    assert len(summary) == 2 and (summary["rows_estimates"] > 10).all()
    last = capsys.readouterr().err.splitlines()[-1]
    assert "2 flights written to" in last and "(1 unreadable lines or messages skipped)" in last  # "zz"


@pytest.mark.parametrize("source, words", [("missing.jsonl", "no such file"),
                                           ("no-such-host.invalid:30005", "cannot resolve"),
                                           ("data.csv", "unknown recording type")])
def test_bad_sources_one_line_exit_2(tmp_path, capsys, source, words):
    code = main([str(tmp_path / source) if "." in source and ":" not in source else source,
                 "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and words in lines[0], err
    assert lines[0].startswith("shepf-adsb: error:")


def test_a_recording_that_gives_no_track_is_exit_3_with_what_was_read(tmp_path, capsys):
    """Lines that are not frames (not JSON, a bad hex frame, a time that is not a number) are
    skipped and counted; a recording that gives no aircraft's track is an error line, exit 3
    (as shepf-replay / shepf-fleet with a table that gives no estimate), not a quiet exit 0."""
    path = tmp_path / "bad.jsonl"
    path.write_text('not json\n{"timestamp": 1.0, "frame": "zz"}\n'
                    '{"timestamp": "x", "frame": "8d4840d6202cc371c32ce0576098"}\n')
    assert main([str(path), "--out", str(tmp_path / "out")]) == 3
    last = capsys.readouterr().err.splitlines()[-1]
    assert last == ("shepf-adsb: error: no aircraft gave a track: 0 frames read, 0 positions decoded "
                    "(3 unreadable lines or messages skipped)")


def test_bad_option_names_the_parameter(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main([str(tmp_path / "x.jsonl"), "--out", str(tmp_path), "--particles", "1"])
    assert exc.value.code == 2 and "particles" in capsys.readouterr().err


def test_smooth_writes_the_smoothed_track_closer_to_the_truth(tmp_path):
    """A straight flight (positions quantised by CPR, ~5 m): ``--smooth`` writes one row per
    filter estimate, and the rows are nearer the true straight line than the filter's."""
    start, v = np.array([0.0, 0.0, -3000.0]), np.array([150.0, 50.0, 0.0])
    t0 = 1.7e9
    rows = straight_flight(0x4840D6, RECEIVER, t0, 90.0, start_ned=tuple(start), v_ned=tuple(v))
    path = tmp_path / "one.jsonl"
    path.write_text("".join(json.dumps({"timestamp": r.stamp, "frame": r.hex}) + "\n" for r in rows))
    tables = {}
    for flag in ([], ["--smooth"]):
        out = tmp_path / f"out{len(flag)}"
        assert main([str(path), "--out", str(out), "--particles", "20", "--quiet",
                     "--receiver", "[48.7, 2.3, 100.0]", *flag]) == 0
        tables[bool(flag)] = pd.read_parquet(out / "estimates").sort_values("timestamp")
    filtered, smoothed = tables[False], tables[True]
    assert len(smoothed) == len(filtered)

    def rms_error(table):
        t = (table["timestamp"].astype("int64").to_numpy() * 1e-9) - t0
        late = t > 20.0  # after the start-up
        truth = start[:2] + np.outer(t[late], v[:2])
        return float(np.sqrt(np.mean(np.sum((table[["n_m", "e_m"]].to_numpy()[late] - truth) ** 2, axis=1))))

    assert rms_error(smoothed) < 0.8 * rms_error(filtered), (rms_error(smoothed), rms_error(filtered))
