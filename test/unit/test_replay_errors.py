"""shepf-replay error paths: one line on stderr, exit 2, no traceback; corrupt messages counted."""
from __future__ import annotations

import json

import numpy as np
import pytest

from shepf_ros.io.bag import BagWriter, jazzy_typestore, ns_to_stamp
from shepf_ros.io.replay import cli
from shepf_ros.sim import record
from shepf_ros.sim.simulator import SimConfig, simulate_flight


def _run_error(capsys, argv):
    status = cli.main(argv)
    err = capsys.readouterr().err.strip()
    assert status == 2, err
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


def _string_bag(path):
    ts = jazzy_typestore()
    with BagWriter(path) as w:
        for k in range(3):
            w.write("/mode", k, ts.types["std_msgs/msg/String"](data="x"))
    return path


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("small") / "bag"
    record.write_rosbag(simulate_flight(SimConfig().scaled(0.2), seed=2), path, duration_s=30.0)
    return path


def test_missing_file(tmp_path, capsys):
    assert "no such file" in _run_error(capsys, [str(tmp_path / "nope.bag"), "--out", str(tmp_path / "o")])


def test_unknown_format(tmp_path, capsys):
    f = tmp_path / "flight.xlsx"  # (a .csv is a trajectory table now: test_tables_flights.py)
    f.write_text("t,lat\n")
    assert "unknown input format" in _run_error(capsys, [str(f), "--out", str(tmp_path / "o")])


def test_bag_without_the_needed_topics_lists_what_it_has(tmp_path, capsys):
    err = _run_error(capsys, [str(_string_bag(tmp_path / "b")), "--out", str(tmp_path / "o")])
    assert "no sensor_msgs/msg/NavSatFix topic" in err and "/mode [std_msgs/msg/String, 3]" in err


def test_truncated_and_corrupt_files(tmp_path, capsys, small_bag):
    mcap_dir = tmp_path / "m"
    record.write_rosbag(simulate_flight(SimConfig().scaled(0.2), seed=2), mcap_dir, storage="mcap",
                        duration_s=20.0)
    (mcap,) = mcap_dir.glob("*.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(mcap.read_bytes()[:5000])
    assert "cannot read" in _run_error(capsys, [str(cut), "--out", str(tmp_path / "o1")])
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 20)
    assert "cannot read" in _run_error(capsys, [str(junk), "--out", str(tmp_path / "o2")])
    tlog = tmp_path / "junk.tlog"
    tlog.write_bytes(b"nothing to see" * 100)
    assert "holds no MAVLink messages" in _run_error(capsys, [str(tlog), "--out", str(tmp_path / "o3")])


def test_corrupt_messages_inside_a_good_bag_are_skipped_and_counted(tmp_path, capsys, small_bag):
    from shepf_ros.io.bag import BagReader

    out_bag = tmp_path / "damaged"
    with BagReader(small_bag) as r, BagWriter(out_bag) as w:
        for k, m in enumerate(r.messages()):
            if m.topic == "/fix" and k % 7 == 3:
                w.write_raw("/fix", m.msgtype, m.log_time_ns, b"\x00\x01\x00\x00garbage")
            else:
                w.write(m.topic, m.log_time_ns, m.msg, msgtype=m.msgtype)
    status = cli.main([str(out_bag), "--out", str(tmp_path / "o"), "--method", "sr_ukf", "--no-progress",
                          "--no-plot"])
    assert status == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["corrupt_skipped"]["/fix"] > 0
    assert "corrupt messages skipped: /fix" in capsys.readouterr().out


def test_invalid_messages_are_rejected_and_counted(tmp_path, small_bag):
    """NO_FIX and NaN fixes are counted by reason, not fused."""
    from shepf_ros.io.bag import BagReader

    ts = jazzy_typestore()
    bad = tmp_path / "bad"
    with BagReader(small_bag) as r, BagWriter(bad) as w:
        for k, m in enumerate(r.messages()):
            msg = m.msg
            if m.topic == "/fix" and k % 5 == 0:
                status = ts.types["sensor_msgs/msg/NavSatStatus"](status=-1, service=1)
                msg = ts.types["sensor_msgs/msg/NavSatFix"](
                    header=msg.header, status=status, latitude=msg.latitude, longitude=msg.longitude,
                    altitude=msg.altitude, position_covariance=msg.position_covariance,
                    position_covariance_type=msg.position_covariance_type)
            elif m.topic == "/fix" and k % 5 == 1:
                msg = ts.types["sensor_msgs/msg/NavSatFix"](
                    header=ts.types["std_msgs/msg/Header"](stamp=ns_to_stamp(m.log_time_ns), frame_id="gps"),
                    status=msg.status, latitude=float("nan"), longitude=msg.longitude, altitude=msg.altitude,
                    position_covariance=np.zeros(9), position_covariance_type=0)
            w.write(m.topic, m.log_time_ns, msg, msgtype=m.msgtype)
    assert cli.main([str(bad), "--out", str(tmp_path / "o"), "--method", "sr_ukf", "--no-progress",
                        "--no-plot"]) == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["rejected"].get("fix_no_fix", 0) > 0 and s["rejected"].get("fix_not_finite", 0) > 0
    assert s["estimates"] > 0


@pytest.mark.parametrize("extra, match", [
    (["--topic-map", "gps=/fix"], "unknown role 'gps'"),
    (["--topic-map", "fix"], "is not role=/topic"),
    (["--topic-map", "fix=/gps/fix"], "no such topic"),
    (["--topic-map", "imu=/fix"], "expected sensor_msgs/msg/Imu"),
    (["--particles", "0"], "particles"),
    (["--method", "kalman"], "method"),
    (["--model", "/nonexistent/model.yaml"], "model_file"),
])
def test_bad_options(tmp_path, capsys, small_bag, extra, match):
    assert match in _run_error(capsys, [str(small_bag), "--out", str(tmp_path / "o"), *extra])


def test_bad_parameter_file(tmp_path, capsys, small_bag):
    p = tmp_path / "p.yaml"
    p.write_text("estimator:\n  ros__parameters:\n    rate_hz: -3\n")
    assert "rate_hz" in _run_error(capsys, [str(small_bag), "--out", str(tmp_path / "o"), "--params", str(p)])
    p.write_text("estimator: [unclosed\n")
    assert "YAML" in _run_error(capsys, [str(small_bag), "--out", str(tmp_path / "o"), "--params", str(p)])


def test_previous_outputs_need_force(tmp_path, capsys, small_bag):
    out = tmp_path / "o"
    argv = [str(small_bag), "--out", str(out), "--method", "sr_ukf", "--no-progress", "--no-plot"]
    assert cli.main(argv) == 0
    assert "already holds a replay" in _run_error(capsys, argv)
    assert cli.main([*argv, "--force"]) == 0


def test_help_exits_zero(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["--help"])
    assert info.value.code == 0 and "--topic-map" in capsys.readouterr().out


def test_console_script_error_is_one_line(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    exe = Path(sys.executable).with_name("shepf-replay")
    res = subprocess.run([str(exe), str(tmp_path / "missing.mcap"), "--out", str(tmp_path / "o")],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip().startswith("shepf-replay: error: no such file")
    assert "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_a_model_datum_far_from_the_flight_is_one_line_exit_2(tmp_path, capsys, small_bag):
    """The simulated flight is near (29.3, 90.9); a model file for a place 1,200 km north."""
    from importlib import resources

    text = (resources.files("shepf_ros") / "data" / "base_turn.yaml").read_text()
    far = tmp_path / "elsewhere.yaml"
    far.write_text(text.replace("datum: {lat_deg: 29.3,", "datum: {lat_deg: 40.1,"))
    err = _run_error(capsys, [str(small_bag), "--out", str(tmp_path / "o"), "--model", str(far)])
    assert "km from the first fix" in err and "1201 km" in err


def test_nothing_estimated_is_exit_3_naming_the_dominant_rejection(tmp_path, capsys):
    """Every fix without a satellite fix (REP 145 status -1): no estimate, exit 3, one line."""
    from dataclasses import replace

    from shepf_ros.estimation.samples import STATUS_NO_FIX

    flight = simulate_flight(SimConfig().scaled(0.2), seed=2)
    flight.fixes = [replace(f, status=STATUS_NO_FIX) for f in flight.fixes]
    bag = tmp_path / "nofix"
    record.write_rosbag(flight, bag, duration_s=10.0)
    status = cli.main([str(bag), "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert status == cli.EXIT_NOTHING_ESTIMATED == 3
    assert err.startswith("shepf-replay: error: no estimate:") and "no_fix" in err, err
    assert len(err.splitlines()) == 1
