"""The real console scripts (``estimator``, ``mavlink_bridge``) with bad arguments: a malformed
``-p`` / ``-r`` rule, a missing, absent or malformed ``--params-file``, a bad value, an unknown
option. Each gives exactly one line on stderr, ``<name>: error: ...`` naming the problem, no
traceback, and exit status 2."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

BAD_YAML = "estimator:\n  ros__parameters:\n    particles: [1, 2\n"
MIXED_ARRAY = "mavlink_bridge:\n  ros__parameters:\n    baud: [1, \"a\"]\n"

NO_FILE = "/nonexistent/params.yaml"
CASES = [  # (executable, arguments, words the one line must hold)
    ("estimator", ["--ros-args", "--params-file"], "no file path provided"),
    ("estimator", ["--ros-args", "--params-file", NO_FILE], "error opening yaml file"),
    ("estimator", ["--ros-args", "--params-file", "{bad_yaml}"], "couldn't parse params file"),
    ("estimator", ["--ros-args", "-p", "particles"], "parameter override rule: '-p particles'"),
    ("estimator", ["--ros-args", "-p", "particles:=x"], "parameter 'particles' must be an integer"),
    ("estimator", ["--ros-args", "-p", "particles:=1"], "parameter 'particles' must be in [2, 100000]"),
    ("estimator", ["--ros-args", "-p", "datum:=abc"], "parameter 'datum' must be a list"),
    ("estimator", ["--ros-args", "-p", "rate_hz:=0.0"], "parameter 'rate_hz' must be in (0, 1000]"),
    ("estimator", ["--ros-args", "-r", "fix"], "remap rule: '-r fix'"),
    ("estimator", ["--no-such-option"], "unrecognized arguments: --no-such-option"),
    ("mavlink_bridge", ["--ros-args", "--params-file"], "no file path provided"),
    ("mavlink_bridge", ["--ros-args", "--params-file", NO_FILE], "error opening yaml file"),
    ("mavlink_bridge", ["--ros-args", "--params-file", "{mixed_array}"], "sequence should be of same type"),
    ("mavlink_bridge", ["--ros-args", "-p", "url"], "parameter override rule: '-p url'"),
    ("mavlink_bridge", ["--ros-args", "-p", "baud:=fast"], "parameter 'baud' must be an integer"),
    ("mavlink_bridge", ["--ros-args", "-p", "system_id:=300"], "parameter 'system_id' must be in [0, 255]"),
    ("mavlink_bridge", ["--ros-args", "-p", "fix_altitude:=geoid"], "'fix_altitude' must be one of"),
    ("mavlink_bridge", ["--ros-args", "-r", "fix"], "remap rule: '-r fix'"),
]


def _executable(name: str) -> str:
    exe = Path(sys.executable).with_name(name)
    if exe.exists():
        return str(exe)
    found = shutil.which(name)
    if found is None:
        pytest.skip(f"the {name} console script is not installed (pip install -e .)")
    return found


@pytest.mark.parametrize("exe, args, words", CASES, ids=[f"{c[0]} {' '.join(c[1])}" for c in CASES])
def test_bad_argument_one_line_exit_2(tmp_path, exe, args, words):
    (tmp_path / "bad.yaml").write_text(BAD_YAML)
    (tmp_path / "mixed.yaml").write_text(MIXED_ARRAY)
    args = [a.format(bad_yaml=tmp_path / "bad.yaml", mixed_array=tmp_path / "mixed.yaml") for a in args]
    result = subprocess.run([_executable(exe), *args], capture_output=True, text=True, timeout=60.0,
                            stdin=subprocess.DEVNULL)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"{exe}: error: ") and words in lines[0].lower(), lines[0]
    assert "Traceback" not in result.stderr and ".c:" not in lines[0] and result.stdout == ""


def test_bridge_help():
    result = subprocess.run([_executable("mavlink_bridge"), "--help"], capture_output=True, text=True,
                            timeout=60.0)
    assert result.returncode == 0 and "--ros-args" in result.stdout
