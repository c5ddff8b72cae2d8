"""The estimator's message inputs, in one table: the only list of input roles.

A role is one input topic of the estimator node: its name (the node's default topic name, the
replay's ``--topic-map`` key, the MAVLink bridge's publication), its ROS message type, the
converter of a message to an input sample (with the estimator's parameters: frames, QNH), and
whether the parameters use it. The estimator node subscribes, the MAVLink bridge publishes, the
bag and ``.tlog`` replays convert, all from :data:`ROLES`; a new message input is one
``@input_role`` entry here (and, for a new kind of sample, its sample class and measurement row,
see ``docs/ARCHITECTURE.md``).

No rclpy: a role names its message type as a string (``"sensor_msgs/msg/NavSatFix"``); the
node resolves it to a class (:func:`message_class`).
"""
from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..estimation.params import EstimatorParams
from ..estimation.samples import Sample
from . import convert

Converter = Callable[[Any, EstimatorParams], Sample]  # (message, parameters) -> sample


@dataclass(frozen=True)
class InputRole:
    """One message input of the estimator (see the module docstring)."""

    name: str  # the topic name relative to the node, and the role's name everywhere
    msgtype: str  # "package/msg/Type"
    to_sample: Converter  # raises convert.ConversionError for a message that is no sample
    used: Callable[[EstimatorParams], bool]  # whether these parameters take this input


ROLES: dict[str, InputRole] = {}  # name -> role, in registration order


def input_role(name: str, msgtype: str, used: Callable[[EstimatorParams], bool] = lambda p: True):
    """Register the decorated converter ``(msg, params) -> sample`` as the role ``name``."""
    def register(fn: Converter) -> Converter:
        if name in ROLES:
            raise ValueError(f"input role {name!r} registered twice")
        ROLES[name] = InputRole(name, msgtype, fn, used)
        return fn
    return register


def message_class(msgtype: str) -> type:
    """The generated message class of ``"package/msg/Type"`` (needs the message package)."""
    package, _, name = msgtype.rpartition("/")
    return getattr(importlib.import_module(package.replace("/", ".")), name)


@input_role("fix", "sensor_msgs/msg/NavSatFix")
def _fix(msg, p: EstimatorParams) -> Sample:
    return convert.navsatfix_to_sample(msg)


@input_role("altitude", "geometry_msgs/msg/PointStamped", used=lambda p: p.altitude_source == "altitude")
def _altitude(msg, p: EstimatorParams) -> Sample:
    return convert.point_altitude_to_sample(msg)  # z = altitude MSL [m]


@input_role("pressure", "sensor_msgs/msg/FluidPressure", used=lambda p: p.altitude_source == "pressure")
def _pressure(msg, p: EstimatorParams) -> Sample:
    return convert.fluid_pressure_to_sample(msg, p.qnh_pa)  # ISA altitude above QNH


@input_role("velocity", "geometry_msgs/msg/TwistStamped")
def _velocity(msg, p: EstimatorParams) -> Sample:
    return convert.twist_to_sample(msg, p.velocity_frame)


@input_role("imu", "sensor_msgs/msg/Imu", used=lambda p: p.use_imu)
def _imu(msg, p: EstimatorParams) -> Sample:
    return convert.imu_to_sample(msg, p.imu_frame)
