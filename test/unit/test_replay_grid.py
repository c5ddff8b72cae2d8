"""A replay without a parameter file steps on a grid of twice its fastest input's rate
(io/replay/sources.recording_defaults): the rates counted here from the messages themselves."""
from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import pytest

from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.io.bag import BagReader
from shepf_ros.io.replay import cli
from shepf_ros.io.replay.sources import embedded_recording, open_source, recording_defaults

REALDATA = Path(os.environ.get("SHEPF_REALDATA", Path(__file__).parents[3] / "shared" / "realdata"))
PARAMS = EstimatorParams.from_yaml(EstimatorParams.default_yaml_path())


def counted_rate_hz(path: Path, topics: tuple[str, ...]) -> float:
    """[Hz] the fastest of ``topics``: its messages over the span of the recording's messages."""
    stamps, counts = [], dict.fromkeys(topics, 0)
    with BagReader(path) as reader:
        for m in reader.messages():  # one pass: every stamp, and the topics' counts
            stamps.append(m.log_time_ns * 1e-9)
            if m.topic in counts:
                counts[m.topic] += 1
    return max(counts.values()) / (max(stamps) - min(stamps))


def grid_of(path: Path, params: EstimatorParams = PARAMS) -> float:
    source = open_source(path, params, {})
    try:
        return recording_defaults(params, source).rate_hz
    finally:
        source.close()


def test_the_embedded_recording_keeps_the_parameter_files_grid():
    """10 Hz velocity and IMU: twice that is past the parameter file's 10 Hz, which stays."""
    assert counted_rate_hz(embedded_recording(), ("/velocity", "/imu")) == pytest.approx(10.0, rel=0.01)
    assert grid_of(embedded_recording()) == PARAMS.rate_hz == 10.0


@pytest.mark.skipif(not REALDATA.is_dir(), reason=f"no real recordings at {REALDATA}")
@pytest.mark.parametrize("name, topics, want", [
    ("adsb_opensky/rega_helicopter_zurich", ("/fix", "/altitude", "/velocity"), 2.0),  # 1 Hz -> 2 Hz
    ("adsb_opensky/toulouse_vor_calibration", ("/fix", "/altitude", "/velocity"), 2.0),  # 0.2 Hz: the least
    ("px4_ulog_15864/bag", ("/fix", "/altitude", "/velocity", "/imu"), 10.0),  # a 20 Hz IMU: the most
])
def test_a_recording_steps_at_twice_its_fastest_input(name, topics, want):
    rate = counted_rate_hz(REALDATA / name, topics)
    assert grid_of(REALDATA / name) == want == min(10.0, max(2.0, round(4 * rate) / 2))


@pytest.mark.skipif(not REALDATA.is_dir(), reason=f"no real recordings at {REALDATA}")
def test_an_input_the_parameters_do_not_use_does_not_set_the_grid():
    """The PX4 log without its IMU: the 5 Hz altitude is the fastest used input (10 Hz grid);
    without the altitude either, the ~1 Hz fix and velocity give 2 Hz."""
    bag = REALDATA / "px4_ulog_15864" / "bag"
    no_imu = replace(PARAMS, use_imu=False)
    assert grid_of(bag, no_imu) == 10.0
    rate = counted_rate_hz(bag, ("/fix", "/velocity"))
    assert 0.5 < rate < 1.2
    assert grid_of(bag, replace(no_imu, altitude_source="none")) == 2.0


def test_a_source_without_a_known_rate_keeps_the_parameters():
    assert recording_defaults(PARAMS, SimpleNamespace(input_rate_hz=float("nan"))) is PARAMS


@pytest.mark.skipif(not REALDATA.is_dir(), reason=f"no real recordings at {REALDATA}")
def test_the_replay_says_its_grid_and_a_parameter_file_keeps_its_own(tmp_path, capsys):
    bag = REALDATA / "adsb_opensky" / "rega_helicopter_zurich"
    for extra, want in (([], 2.0), (["--params", str(EstimatorParams.default_yaml_path())], 10.0)):
        out = tmp_path / str(want)
        assert cli.main([str(bag), "--out", str(out), "--no-progress", "--no-plot", "--method", "sr_ukf",
                         *extra]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["rate_hz"] == want
        assert f", {want:g} Hz grid" in capsys.readouterr().out
        assert summary["estimates"] >= want * summary["duration_s"] * 0.95  # no two estimates a period apart
