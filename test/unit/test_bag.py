"""shepf_ros.io.bag: rosbag2 writing (sqlite3, mcap), reading of every supported format, errors."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from shepf_ros.io.bag import BagError, BagReader, BagWriter, jazzy_typestore, ns_to_stamp, stamp_to_ns

REAL_BAG = Path(__file__).parents[1] / "data" / "robot_localization_test1" / "test1.bag"


def _fix_msg(t_ns: int, lat: float, lon: float, alt: float):
    ts = jazzy_typestore().types
    header = ts["std_msgs/msg/Header"](stamp=ns_to_stamp(t_ns), frame_id="gps")
    status = ts["sensor_msgs/msg/NavSatStatus"](status=0, service=1)
    return ts["sensor_msgs/msg/NavSatFix"](
        header=header, status=status, latitude=lat, longitude=lon, altitude=alt,
        position_covariance=np.diag([1.0, 2.0, 3.0]).ravel(), position_covariance_type=2)


def _string_msg(text: str):
    return jazzy_typestore().types["std_msgs/msg/String"](data=text)


def _write_sample_bag(path: Path, storage: str, n: int = 5) -> None:
    with BagWriter(path, storage=storage) as w:
        for k in range(n):
            t = 1_000_000_000 + k * 200_000_000
            w.write("/fix", t, _fix_msg(t, 29.3 + k * 1e-4, 90.9 - k * 1e-4, 7200.0 - k))
            w.write("/mode", t, _string_msg(f"m{k}"))


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_round_trip_values_types_and_order(tmp_path, storage):
    out = tmp_path / "bag"
    _write_sample_bag(out, storage)
    assert (out / "metadata.yaml").is_file()
    with BagReader(out) as r:
        assert {t: (i.msgtype, i.count) for t, i in r.topics.items()} == {
            "/fix": ("sensor_msgs/msg/NavSatFix", 5), "/mode": ("std_msgs/msg/String", 5)}
        fixes = [m for m in r.messages(["/fix"])]
        assert r.skipped == {}
    assert [m.log_time_ns for m in fixes] == [1_000_000_000 + k * 200_000_000 for k in range(5)]
    for k, m in enumerate(fixes):
        assert stamp_to_ns(m.msg.header.stamp) == m.log_time_ns
        assert m.msg.latitude == pytest.approx(29.3 + k * 1e-4, abs=1e-12)
        assert m.msg.altitude == 7200.0 - k
        np.testing.assert_array_equal(m.msg.position_covariance, np.diag([1.0, 2.0, 3.0]).ravel())


@pytest.mark.parametrize("suffix", [".db3", ".mcap"])
def test_lone_storage_file_is_readable(tmp_path, suffix):
    out = tmp_path / "bag"
    _write_sample_bag(out, "mcap" if suffix == ".mcap" else "sqlite3", n=3)
    (storage_file,) = out.glob("*" + suffix)
    with BagReader(storage_file) as r:
        assert sum(1 for _ in r.messages()) == 6


def test_interrupted_writer_leaves_a_closed_readable_bag(tmp_path):
    out = tmp_path / "bag"
    with pytest.raises(KeyboardInterrupt):
        with BagWriter(out) as w:
            for k in range(3):
                w.write("/mode", k * 10**9, _string_msg(str(k)))
            raise KeyboardInterrupt
    ts = jazzy_typestore()
    with AnyReader([out], default_typestore=ts) as r:  # rosbags' own reader as the oracle
        texts = [r.deserialize(raw, c.msgtype).data for c, _, raw in r.messages()]
    assert texts == ["0", "1", "2"]


def test_corrupt_message_is_skipped_and_counted(tmp_path):
    out = tmp_path / "bag"
    ts = jazzy_typestore()
    with BagWriter(out) as w:
        w.write("/fix", 1, _fix_msg(1, 1.0, 2.0, 3.0))
        w.write_raw("/fix", "sensor_msgs/msg/NavSatFix", 2, b"\x00\x01\x00\x00\x07")
        w.write("/fix", 3, _fix_msg(3, 4.0, 5.0, 6.0))
        assert ts is w.typestore
    with BagReader(out) as r:
        lats = [m.msg.latitude for m in r.messages()]
        assert r.skipped == {"/fix": 1}
    assert lats == [1.0, 4.0]


def test_writer_refuses_existing_directory_and_unknown_storage(tmp_path):
    with pytest.raises(BagError, match="already exists"):
        BagWriter(tmp_path)
    with pytest.raises(BagError, match="unknown storage format"):
        BagWriter(tmp_path / "x", storage="zip")
    with BagWriter(tmp_path / "y") as w:
        w.add_topic("/a", "std_msgs/msg/String")
        with pytest.raises(BagError, match="already has type"):
            w.add_topic("/a", "std_msgs/msg/Float64")
        with pytest.raises(BagError, match="unknown message type"):
            w.add_topic("/b", "no_pkg/msg/Nothing")


@pytest.mark.parametrize("make, match", [
    (lambda d: d / "missing.db3", "no such file"),
    (lambda d: (d / "notes.txt").write_text("hello") and d / "notes.txt", "unknown input format"),
    (lambda d: (d / "garbage.bag").write_bytes(b"not a bag at all") and d / "garbage.bag", "cannot read"),
    (lambda d: (d / "empty.mcap").write_bytes(b"") or d / "empty.mcap", "cannot read"),
])
def test_unreadable_inputs_raise_one_line_bag_errors(tmp_path, make, match):
    with pytest.raises(BagError, match=match) as info:
        BagReader(make(tmp_path))
    assert "\n" not in str(info.value)


def test_truncated_mcap_raises_bag_error(tmp_path):
    out = tmp_path / "bag"
    _write_sample_bag(out, "mcap", n=50)
    (mcap,) = out.glob("*.mcap")
    data = mcap.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match="cannot read"):
        with BagReader(cut) as r:
            list(r.messages())


def test_real_ros1_bag_topics_rates_and_stamps():
    """The robot_localization bag (README: /fix 2.5 Hz, /imu/data 30 Hz, odom 10 Hz, ~395 s)."""
    with BagReader(REAL_BAG) as r:
        types = {t: i.msgtype for t, i in r.topics.items()}
        assert types == {"/fix": "sensor_msgs/msg/NavSatFix", "/imu/data": "sensor_msgs/msg/Imu",
                         "/husky_velocity_controller/odom": "nav_msgs/msg/Odometry"}
        assert 390 < r.duration_s < 400
        for topic, rate in (("/fix", 2.5), ("/imu/data", 30.0), ("/husky_velocity_controller/odom", 10.0)):
            assert r.topics[topic].count == pytest.approx(rate * r.duration_s, rel=0.02)
        stamps = [stamp_to_ns(m.msg.header.stamp) for m in r.messages(["/fix"])]
        assert r.skipped == {}
    assert len(stamps) == r.topics["/fix"].count
    assert np.all(np.diff(stamps) > 0)
    assert 0.35 < np.median(np.diff(stamps)) * 1e-9 < 0.45
