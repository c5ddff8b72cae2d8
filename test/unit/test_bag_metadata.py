"""Output bags carry the metadata Jazzy's rosbag2 writes: version 9, ``ros_distro: jazzy`` (in
metadata.yaml and in the storage file's own copy) and each topic's ``offered_qos_profiles``."""
import sqlite3

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader

from shepf_ros.io import messages
from shepf_ros.io.bag import SENSOR_DATA_QOS, BagWriter, jazzy_typestore, ns_to_stamp
from shepf_ros.io.replay.outputs import ESTIMATE_TOPICS

INFINITE = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE as rosbag2 writes it


def _write(path, storage):
    types = messages.MessageTypes.rosbags(jazzy_typestore())
    with BagWriter(path, storage=storage) as bag:
        bag.add_topic("/fix", "sensor_msgs/msg/NavSatFix", qos=SENSOR_DATA_QOS)
        for k in range(3):
            t_ns = 1_700_000_000_000_000_000 + k * 100_000_000
            header = types.Header(stamp=ns_to_stamp(t_ns), frame_id="map_ned")
            bag.write("/mode", t_ns, types.String(data="HH_DT"))
            fix = types.NavSatFix(header=header, status=types.NavSatStatus(status=0, service=1),
                                  latitude=29.3, longitude=90.9, altitude=7000.0,
                                  position_covariance=np.zeros(9), position_covariance_type=0)
            bag.write("/fix", t_ns, fix)


def _qos(topic_metadata) -> dict:
    (profile,) = topic_metadata["offered_qos_profiles"]
    return profile


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_metadata_as_jazzy_rosbag2_writes_it(tmp_path, storage):
    _write(tmp_path / "bag", storage)
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["ros_distro"] == "jazzy"
    topics = {t["topic_metadata"]["name"]: t["topic_metadata"] for t in info["topics_with_message_count"]}
    assert set(topics) == {"/mode", "/fix"}
    for name, reliability in (("/mode", "reliable"), ("/fix", "best_effort")):
        qos = _qos(topics[name])
        assert qos["reliability"] == reliability and qos["durability"] == "volatile", name
        assert (qos["history"], qos["depth"], qos["liveliness"]) == ("unknown", 0, "automatic")
        for key in ("deadline", "lifespan", "liveliness_lease_duration"):
            assert qos[key] == INFINITE, key
    with AnyReader([tmp_path / "bag"]) as reader:  # a rosbag2 reader reads it back, QoS included
        assert sum(1 for _ in reader.messages()) == 6
        by_topic = {c.topic: c.ext.offered_qos_profiles[0].reliability.name for c in reader.connections}
        assert by_topic == {"/mode": "RELIABLE", "/fix": "BEST_EFFORT"}
    if storage == "sqlite3":  # rosbag2 also keeps the metadata inside the .db3
        with sqlite3.connect(tmp_path / "bag" / "bag.db3") as db:
            (stored,) = db.execute("SELECT metadata FROM metadata").fetchone()
        assert yaml.safe_load(stored)["ros_distro"] == "jazzy"
    else:
        assert b"ros_distro: jazzy" in (tmp_path / "bag" / "bag.mcap").read_bytes()


@pytest.mark.xdist_group("demo_run")
def test_replay_output_bag_metadata(demo_run):
    """The replay's bag (embedded recording): the estimate topics offered reliable, as the
    estimator node publishes them; the distro is jazzy."""
    status, out, _ = demo_run
    assert status == 0
    info = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["ros_distro"] == "jazzy" and info["version"] == 9
    topics = {t["topic_metadata"]["name"]: t["topic_metadata"] for t in info["topics_with_message_count"]}
    assert set(ESTIMATE_TOPICS) < set(topics) and "/fix" in topics
    assert all(_qos(t)["reliability"] == "reliable" for t in topics.values())
