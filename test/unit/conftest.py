"""Fixtures shared by several test modules of test/unit.

``demo_run``: the embedded recording replayed once per test session with the SR-UKF (the
README's first command with ``--method sr_ukf``), for every test that reads its outputs. Those
tests carry ``@pytest.mark.xdist_group("demo_run")`` so that under ``pytest -n auto --dist loadgroup`` they
run on one worker and the replay is done once, not once per worker.
"""
from __future__ import annotations

import json

import pytest

from shepf_ros.io.replay import cli


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory):
    """(exit status, output directory, summary.json as a dict) of the embedded replay."""
    out = tmp_path_factory.mktemp("demo") / "out"
    status = cli.main(["--out", str(out), "--method", "sr_ukf", "--no-progress"])
    return status, out, json.loads((out / "summary.json").read_text())
