"""Replay inputs: a rosbag2, a ROS 1 bag or a MAVLink ``.tlog`` -> time-ordered events and samples.

Each input role (:data:`shepf_ros.io.roles.ROLES`: fix, altitude, pressure, velocity, imu) is
found by ``--topic-map``, else by the node's default topic name, else as the only topic of the
role's type (:func:`resolve_topics`). Bag messages become samples through the node's converters
(the roles') with the node's parameters, where the parameters use the role; a ``.tlog`` goes through the
bridge's :class:`~shepf_ros.io.mavlink.mapper.MavlinkMapper`, and its samples are also built
into the node's input messages for the output bag.
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

from shepf_ros.core import geodesy
from shepf_ros.core.frames import wrap_2pi
from shepf_ros.estimation.params import BridgeParams, EstimatorParams
from shepf_ros.io import convert, messages
from shepf_ros.io.bag import BagError, BagReader, jazzy_typestore, stamp_to_ns
from shepf_ros.io.mavlink import topics
from shepf_ros.io.mavlink.mapper import MavlinkMapper
from shepf_ros.io.mavlink.tlog import TlogError, read_tlog
from shepf_ros.io.roles import ROLES

TRUTH_POSE, TRUTH_MODE = "/truth/pose", "/truth/mode"
GRID_PER_INPUT = 2.0  # a replay's default grid: this many steps per period of its fastest input
GRID_STEP_HZ = 0.5  # [Hz] rounded to a multiple of this (339 fixes in 338 s: 2 Hz, not 2.006)
MIN_GRID_HZ = 2.0  # [Hz] and never coarser than this


class ReplayError(Exception):
    """A replay that cannot run; the message is one line for the CLI user."""


def embedded_recording() -> Path:
    """The packaged simulated base-turn recording (a rosbag2 directory)."""
    return Path(str(resources.files("shepf_ros") / "data" / "demo_flight"))


# ------------------------------------------------------------------------------ topics
def default_topic(role: str) -> str:
    """The estimator node's topic of ``role`` (its name, in the root namespace)."""
    return "/" + role


def parse_topic_map(text: str | None) -> dict[str, str]:
    """``"fix=/gps/fix,imu=/imu/data"`` -> ``{"fix": "/gps/fix", "imu": "/imu/data"}``."""
    out: dict[str, str] = {}
    for item in filter(None, (part.strip() for part in (text or "").split(","))):
        role, sep, topic = item.partition("=")
        role, topic = role.strip(), topic.strip()
        if not sep or not topic:
            raise ReplayError(f"--topic-map entry {item!r} is not role=/topic")
        if role not in ROLES:
            raise ReplayError(f"--topic-map: unknown role {role!r} (roles: {', '.join(ROLES)})")
        out[role] = topic if topic.startswith("/") else "/" + topic
    return out


def resolve_topics(topics: dict, topic_map: dict[str, str], describe: str
                   ) -> tuple[dict[str, str], list[str]]:
    """Choose the topic of each role; returns ({role: topic}, notes). ``topics``: topic ->
    :class:`~shepf_ros.io.bag.TopicInfo`. Raises :class:`ReplayError` naming what the bag has."""
    roles: dict[str, str] = {}
    notes: list[str] = []
    for role, msgtype in ((name, r.msgtype) for name, r in ROLES.items()):
        if role in topic_map:
            topic = topic_map[role]
            if topic not in topics:
                raise ReplayError(f"--topic-map {role}={topic}: no such topic; the bag has {describe}")
            if topics[topic].msgtype != msgtype:
                raise ReplayError(f"--topic-map {role}={topic}: type {topics[topic].msgtype}, "
                                  f"expected {msgtype}")
            roles[role] = topic
            continue
        default = default_topic(role)
        if default in topics and topics[default].msgtype == msgtype:
            roles[role] = default
            continue
        same_type = [t for t, info in topics.items()
                     if info.msgtype == msgtype and not t.startswith("/shepf/")]
        if len(same_type) == 1:
            roles[role] = same_type[0]
            notes.append(f"{role}: using {same_type[0]} (the only {msgtype})")
        elif len(same_type) > 1:
            notes.append(f"{role}: several {msgtype} topics ({', '.join(same_type)}); none used, "
                         f"choose one with --topic-map {role}=TOPIC")
    if "fix" not in roles:
        raise ReplayError(f"no {ROLES['fix'].msgtype} topic to use as fix (see --topic-map); "
                          f"the bag has {describe}")
    if "velocity" not in roles:
        notes.append("velocity: no TwistStamped topic, ground velocity derived from the fixes")
    return roles, notes


# ---------------------------------------------------------------------------- sources
@dataclass
class Event:
    """One input record: record time [ns], role (or None: copy only), sample or None, and the
    message to copy into the output bag (topic, type, typestore message) or None."""

    log_ns: int
    role: str | None
    sample: object | None
    copy: tuple[str, str, object] | None


class BagSource:
    """Events of a bag, converted with the node's converters and parameters."""

    def __init__(self, path: Path, params: EstimatorParams, topic_map: dict[str, str]):
        self.reader = BagReader(path)
        self.params = params
        self.roles, self.notes = resolve_topics(self.reader.topics, topic_map, self.reader.describe())
        self.topic_role = {topic: role for role, topic in self.roles.items()}
        self.total = self.reader.message_count
        self.duration_s = self.reader.duration_s
        self.rejected: Counter[str] = Counter()
        self.truth_datum = _simulation_datum(path)

    @property
    def input_rate_hz(self) -> float:
        """[Hz] the mean rate of the fastest input the parameters use (its messages over the
        recording's span); NaN for a recording without a span."""
        counts = [self.reader.topics[topic].count for role, topic in self.roles.items()
                  if ROLES[role].used(self.params)]
        if not counts or not self.duration_s > 0:
            return math.nan
        return max(counts) / self.duration_s

    def close(self) -> None:
        self.reader.close()

    @property
    def corrupt(self) -> Counter:
        return self.reader.skipped

    def events(self) -> Iterator[Event]:
        for m in self.reader.messages():
            role = self.topic_role.get(m.topic)
            sample = None
            if role is not None:
                try:
                    sample = self._convert(role, m.msg)
                except convert.ConversionError as exc:
                    self.rejected[exc.reason] += 1
                except (AttributeError, TypeError, ValueError, IndexError):
                    self.rejected[f"{role}_unreadable"] += 1
            elif m.topic == TRUTH_POSE:
                sample = _truth_pose(m.msg)
            elif m.topic == TRUTH_MODE:
                sample = ("mode", m.log_time_ns * 1e-9, str(m.msg.data))
            if role is None and m.topic in (TRUTH_POSE, TRUTH_MODE):
                role = "truth"
            yield Event(m.log_time_ns, role, sample, (m.topic, m.msgtype, m.msg))

    def _convert(self, role: str, msg):
        """The sample of ``msg``, or None where the parameters do not use the role."""
        r = ROLES[role]
        return r.to_sample(msg, self.params) if r.used(self.params) else None


class TlogSource:
    """Events of a MAVLink ``.tlog``, as the bridge and the estimator node would see them live.

    The messages go through the bridge's mapping with the bridge's settings ``bridge`` (a
    :class:`~shepf_ros.estimation.params.BridgeParams`: the parameter file's ``mavlink_bridge``
    section, else the defaults): :meth:`MavlinkMapper.from_params
    <shepf_ros.io.mavlink.mapper.MavlinkMapper.from_params>`, then the bridge's ROS messages
    (:mod:`shepf_ros.io.mavlink.topics`, written to the output bag as the node's inputs), then the
    estimator node's converters. Refusals of the mapping are counted in :attr:`rejected` as
    ``mavlink_<reason>``."""

    def __init__(self, path: Path, params: EstimatorParams, bridge: BridgeParams | None = None):
        self.path = path
        self.params = params
        self.bridge = bridge if bridge is not None else BridgeParams()
        self.mapper = MavlinkMapper.from_params(self.bridge)
        self.roles = {role: default_topic(role) for role in ROLES}
        b = self.bridge
        self.notes = [f"MAVLink telemetry log: {path.name} (one time base: autopilot boot time mapped to "
                      f"log time); velocity_source {b.velocity_source}, "
                      f"altitude_message {b.altitude_message}"]
        self.total = max(1, path.stat().st_size // 60)  # rough packet count for the progress bar
        self.duration_s = 0.0
        self.input_rate_hz = math.nan  # unknown before the log is read: the parameter file's grid
        self.rejected: Counter[str] = Counter()
        self._types = messages.MessageTypes.rosbags(jazzy_typestore())
        self._node_params = topics.in_bridge_axes(params)

    def close(self) -> None:
        pass

    @property
    def corrupt(self) -> Counter:
        bad = self.mapper.counts["bad data"]
        return Counter({"mavlink": bad}) if bad else Counter()

    def events(self) -> Iterator[Event]:
        first = None
        try:
            for log_s, samples in read_tlog(self.path, self.mapper):
                first = log_s if first is None else first
                self.duration_s = log_s - first
                for s in samples:
                    event = self._event(s)
                    if event is not None:
                        yield event
        except TlogError as exc:
            raise ReplayError(str(exc)) from None
        finally:
            self._report_refusals()

    def _event(self, s) -> Event | None:
        built = topics.to_message(s, self._types, self.bridge)
        if built is None:
            return None
        role, msg = built
        sample = None
        if ROLES[role].used(self.params):
            try:
                sample = ROLES[role].to_sample(msg, self._node_params)
            except convert.ConversionError as exc:
                self.rejected[exc.reason] += 1
        copy = (self.roles[role], ROLES[role].msgtype, msg)
        return Event(stamp_to_ns(msg.header.stamp), role, sample, copy)

    def _report_refusals(self) -> None:
        for reason, n in self.mapper.refused.items():
            self.rejected[f"mavlink_{reason.replace(' ', '_').replace('/', '_')}"] = n
        for reason, why in sorted(self.mapper.why.items()):
            note = f"MAVLink: {self.mapper.refused[reason]} refused ({reason}): {why}"
            if note not in self.notes:
                self.notes.append(note)


def _truth_pose(msg):
    p, q = msg.pose.position, msg.pose.orientation
    psi = 2.0 * math.atan2(q.z, q.w)  # yaw about down (map_ned), as the simulator writes it
    return ("pose", stamp_to_ns(msg.header.stamp) * 1e-9, (p.x, p.y, p.z, wrap_2pi(psi)))


def _simulation_datum(path: Path) -> geodesy.Datum | None:
    """The datum of the truth in a ``shepf-sim`` recording (its ``simulation.yaml``), if any."""
    import yaml

    info = (path if path.is_dir() else path.parent) / "simulation.yaml"
    try:
        d = yaml.safe_load(info.read_text())["datum"]
        return geodesy.Datum(d["lat_deg"], d["lon_deg"], d["h_m"])
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError):
        return None


def recording_defaults(params: EstimatorParams, source) -> EstimatorParams:
    """``params`` as a replay of ``source`` without a parameter file uses them: the time-update
    grid ``GRID_PER_INPUT`` times the rate of its fastest input (``source.input_rate_hz``) to the
    nearest ``GRID_STEP_HZ``, at least ``MIN_GRID_HZ``, at most the parameter file's ``rate_hz``
    (the live node's tick). A 1 Hz ADS-B recording then steps at 2 Hz, not 10: 3-4x faster, its
    held-out fixes as close (decisions.md M11); the demo (10 Hz velocity), an autopilot's IMU
    keep 10 Hz."""
    rate = source.input_rate_hz
    if not math.isfinite(rate):
        return params
    grid = round(GRID_PER_INPUT * rate / GRID_STEP_HZ) * GRID_STEP_HZ
    return replace(params, rate_hz=min(params.rate_hz, max(MIN_GRID_HZ, grid)))


def open_source(path: Path, params: EstimatorParams, topic_map: dict[str, str]):
    """A :class:`BagSource` or :class:`TlogSource` for ``path`` (by name); raises ReplayError."""
    if not path.exists():
        raise ReplayError(f"no such file or directory: {path}")
    if path.suffix.lower() == ".tlog":
        if topic_map:
            raise ReplayError("--topic-map does not apply to a .tlog input")
        return TlogSource(path, params)
    try:
        return BagSource(path, params, topic_map)
    except BagError as exc:
        raise ReplayError(str(exc)) from None
