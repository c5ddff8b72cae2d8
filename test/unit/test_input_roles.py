"""The input-role table (io/roles.py): the one list of the estimator's message inputs, used by the
replay's topic resolution and conversion (the node and the bridge are tested over DDS)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.samples import AltitudeSample, FixSample, VelocitySample
from shepf_ros.io import messages, roles
from shepf_ros.io.bag import TopicInfo
from shepf_ros.io.replay import sources

TYPES = messages.MessageTypes.rosbags(get_typestore(Stores.ROS2_JAZZY))


def test_every_role_names_a_jazzy_message_type():
    store = get_typestore(Stores.ROS2_JAZZY)
    for role in roles.ROLES.values():
        assert role.msgtype in store.types, role.name


def test_converters_read_the_builders_messages_back():
    """Each role's converter against the message builders (independent code, the other direction)."""
    p = EstimatorParams()
    fix = FixSample(12.5, 47.1, 8.2, 600.0)
    back = roles.ROLES["fix"].to_sample(messages.fix_to_msg(fix, TYPES), p)
    assert (back.stamp, back.lat_deg, back.lon_deg, back.alt_m) == (12.5, 47.1, 8.2, 600.0)
    vel = VelocitySample(3.0, np.array([10.0, -4.0, 1.5]))
    back = roles.ROLES["velocity"].to_sample(messages.velocity_to_msg(vel, TYPES, frame=p.velocity_frame), p)
    np.testing.assert_allclose(back.v_ned, vel.v_ned, atol=1e-12)
    ned = dataclasses.replace(p, velocity_frame="ned")
    back = roles.ROLES["velocity"].to_sample(messages.velocity_to_msg(vel, TYPES, frame="ned"), ned)
    np.testing.assert_allclose(back.v_ned, vel.v_ned, atol=1e-12)
    alt = AltitudeSample(4.0, 812.5, 4.0)
    back = roles.ROLES["altitude"].to_sample(messages.altitude_to_msg(alt, TYPES), p)
    assert (back.stamp, back.alt_m) == (4.0, 812.5)


@pytest.mark.parametrize("changes, unused", [
    ({}, {"pressure"}),
    ({"altitude_source": "pressure"}, {"altitude"}),
    ({"altitude_source": "none"}, {"altitude", "pressure"}),
    ({"use_imu": False}, {"imu", "pressure"}),
])
def test_which_roles_the_parameters_use(changes, unused):
    p = dataclasses.replace(EstimatorParams(), **changes)
    assert {name for name, r in roles.ROLES.items() if not r.used(p)} == unused


def test_a_registered_role_is_resolved_by_the_replay(monkeypatch):
    """One entry in the table is all the replay's topic resolution needs of a new input."""
    monkeypatch.setattr(roles, "ROLES", dict(roles.ROLES))
    monkeypatch.setattr(sources, "ROLES", roles.ROLES)
    roles.input_role("airspeed", "geometry_msgs/msg/TwistStamped")(lambda msg, p: None)
    bag = {"/fix": TopicInfo("/fix", "sensor_msgs/msg/NavSatFix", 10),
           "/airspeed": TopicInfo("/airspeed", "geometry_msgs/msg/TwistStamped", 10),
           "/velocity": TopicInfo("/velocity", "geometry_msgs/msg/TwistStamped", 10)}
    chosen, _ = sources.resolve_topics(bag, {}, "a bag")
    assert chosen["airspeed"] == "/airspeed" and chosen["velocity"] == "/velocity"
    assert sources.parse_topic_map("airspeed=/pitot") == {"airspeed": "/pitot"}
    with pytest.raises(ValueError, match="registered twice"):
        roles.input_role("fix", "sensor_msgs/msg/NavSatFix")(lambda msg, p: None)
