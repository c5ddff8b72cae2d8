"""``shepf-replay`` (also ``ros2 run shepf_ros replay``): run the estimator over a recording.

``shepf-replay [INPUT] [--out DIR] [--params estimator.yaml] [--model FILE] [--topic-map ...]``

INPUT is a rosbag2 (directory, ``.db3`` or ``.mcap``), a ROS 1 ``.bag`` or a MAVLink ``.tlog``;
without INPUT the embedded simulated recording (``shepf_ros/data/demo_flight``) is replayed.
No rclpy: messages are read with ``rosbags`` (or pymavlink for ``.tlog``), turned into samples
by :mod:`shepf_ros.io.convert` (or :mod:`shepf_ros.io.mavlink.mapper`) and fed to the same
:class:`~shepf_ros.estimation.pipeline.EstimationPipeline` as the estimator node, with the node's
parameter file, and driven by the pipeline's own offline loop
(:meth:`EstimationPipeline.iter_run`, in record order): the replay clock is the newest header
stamp seen, so the result does not depend on record times or wall time.

Topics: each input role (fix, altitude, pressure, velocity, imu) is looked up by
``--topic-map`` (``role=/topic,...``), else by the node's default name (``/fix``, ...), else as
the only topic of the role's message type. A fix topic is required. Without a velocity topic the
ground velocity is derived from the fixes (:class:`FixVelocity`, said in the summary).

Outputs in DIR: ``bag/`` (rosbag2: the recording's topics copied as Jazzy CDR, plus
``/shepf/pose`` PoseWithCovarianceStamped, ``/shepf/mode_probabilities`` Float64MultiArray,
``/shepf/mode`` String, ``/shepf/odometry`` Odometry), ``estimates.csv``, ``track.png``,
``summary.json``; a summary is printed. Ctrl-C stops early and leaves all of them, closed and
valid, for the part that was processed (exit 130). Errors are one line on stderr, exit 2.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from shepf_ros.core import geodesy
from shepf_ros.core.frames import matrix_to_rpy, wrap_2pi
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.samples import FixSample, VelocitySample
from shepf_ros.io import convert, messages
from shepf_ros.io.bag import BagError, BagReader, BagWriter, jazzy_typestore, seconds_to_ns, stamp_to_ns
from shepf_ros.io.mavlink.mapper import AttitudeImuSample, MavlinkMapper, PressureSample
from shepf_ros.io.mavlink.tlog import TlogError, read_tlog

ROLE_TYPES = {
    "fix": "sensor_msgs/msg/NavSatFix",
    "altitude": "geometry_msgs/msg/PointStamped",
    "pressure": "sensor_msgs/msg/FluidPressure",
    "velocity": "geometry_msgs/msg/TwistStamped",
    "imu": "sensor_msgs/msg/Imu",
}
DEFAULT_TOPICS = {role: "/" + role for role in ROLE_TYPES}
TRUTH_POSE, TRUTH_MODE = "/truth/pose", "/truth/mode"
OUT_POSE, OUT_PROBS = "/shepf/pose", "/shepf/mode_probabilities"
OUT_MODE, OUT_ODOM = "/shepf/mode", "/shepf/odometry"
OUTPUT_TOPICS = (OUT_POSE, OUT_PROBS, OUT_MODE, OUT_ODOM)
FAR_DATUM_M = 200e3  # a first fix farther than this from the datum gets a warning


class ReplayError(Exception):
    """A replay that cannot run; the message is one line for the CLI user."""


def embedded_recording() -> Path:
    """The packaged simulated base-turn recording (a rosbag2 directory)."""
    return Path(str(resources.files("shepf_ros") / "data" / "demo_flight"))


# ------------------------------------------------------------------------------ topics
def parse_topic_map(text: str | None) -> dict[str, str]:
    """``"fix=/gps/fix,imu=/imu/data"`` -> ``{"fix": "/gps/fix", "imu": "/imu/data"}``."""
    out: dict[str, str] = {}
    for item in filter(None, (part.strip() for part in (text or "").split(","))):
        role, sep, topic = item.partition("=")
        role, topic = role.strip(), topic.strip()
        if not sep or not topic:
            raise ReplayError(f"--topic-map entry {item!r} is not role=/topic")
        if role not in ROLE_TYPES:
            raise ReplayError(f"--topic-map: unknown role {role!r} (roles: {', '.join(ROLE_TYPES)})")
        out[role] = topic if topic.startswith("/") else "/" + topic
    return out


def resolve_topics(topics: dict, topic_map: dict[str, str], describe: str
                   ) -> tuple[dict[str, str], list[str]]:
    """Choose the topic of each role; returns ({role: topic}, notes). ``topics``: topic ->
    :class:`~shepf_ros.io.bag.TopicInfo`. Raises :class:`ReplayError` naming what the bag has."""
    roles: dict[str, str] = {}
    notes: list[str] = []
    for role, msgtype in ROLE_TYPES.items():
        if role in topic_map:
            topic = topic_map[role]
            if topic not in topics:
                raise ReplayError(f"--topic-map {role}={topic}: no such topic; the bag has {describe}")
            if topics[topic].msgtype != msgtype:
                raise ReplayError(f"--topic-map {role}={topic}: type {topics[topic].msgtype}, "
                                  f"expected {msgtype}")
            roles[role] = topic
            continue
        default = DEFAULT_TOPICS[role]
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
        raise ReplayError(f"no {ROLE_TYPES['fix']} topic to use as fix (see --topic-map); "
                          f"the bag has {describe}")
    if "velocity" not in roles:
        notes.append("velocity: no TwistStamped topic, ground velocity derived from the fixes")
    return roles, notes


# -------------------------------------------------------------------- derived velocity
class FixVelocity:
    """Ground velocity (local NED) from the fixes, for recordings without a velocity topic.

    At each fix, the least-squares slope of north, east and down [m] (tangent plane at that
    fix) over the fixes of the last ``window_s`` seconds, stamped at the fix: causal, with a
    lag of about ``window_s / 2``. Needs at least ``min_fixes`` fixes spanning 40 % of the window.
    """

    def __init__(self, window_s: float = 2.0, min_fixes: int = 3):
        self.window_s = float(window_s)
        self.min_fixes = int(min_fixes)
        self._fixes: list[FixSample] = []

    def update(self, fix: FixSample) -> VelocitySample | None:
        if fix.status < 0 or not np.all(np.isfinite([fix.lat_deg, fix.lon_deg, fix.alt_m])):
            return None
        self._fixes = [f for f in self._fixes if fix.stamp - self.window_s <= f.stamp < fix.stamp]
        self._fixes.append(fix)
        if len(self._fixes) < self.min_fixes or fix.stamp - self._fixes[0].stamp < 0.4 * self.window_s:
            return None
        ref = geodesy.Datum(fix.lat_deg, fix.lon_deg, fix.alt_m)
        t = np.array([f.stamp for f in self._fixes]) - fix.stamp  # (F,)
        geo = np.array([(f.lat_deg, f.lon_deg, f.alt_m) for f in self._fixes])  # (F, 3)
        ned = np.column_stack(geodesy.geodetic_to_ned(geo[:, 0], geo[:, 1], geo[:, 2], ref))  # (F, 3)
        tc = t - t.mean()
        slope = tc @ (ned - ned.mean(axis=0)) / (tc @ tc)  # (3,) [m/s]
        return VelocitySample(fix.stamp, slope)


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
        p = self.params
        if role == "fix":
            return convert.navsatfix_to_sample(msg)
        if role == "velocity":
            return convert.twist_to_sample(msg, p.velocity_frame)
        if role == "imu":
            return convert.imu_to_sample(msg, p.imu_frame)
        if role == "altitude":
            return convert.point_altitude_to_sample(msg) if p.altitude_source == "altitude" else None
        if role == "pressure":
            if p.altitude_source != "pressure":
                return None
            return convert.fluid_pressure_to_sample(msg, p.qnh_pa)
        raise AssertionError(role)


class TlogSource:
    """Events of a MAVLink ``.tlog`` through :class:`~shepf_ros.io.mavlink.mapper.MavlinkMapper`; the
    mapped samples are also written to the output bag as the node's input messages."""

    def __init__(self, path: Path, params: EstimatorParams):
        self.path = path
        self.params = params
        self.mapper = MavlinkMapper()
        self.roles = dict(DEFAULT_TOPICS)
        self.notes = [f"MAVLink telemetry log: {path.name} (autopilot boot time mapped to log time)"]
        self.total = max(1, path.stat().st_size // 60)  # rough packet count for the progress bar
        self.duration_s = 0.0
        self.rejected: Counter[str] = Counter()
        self._types = messages.MessageTypes.rosbags(jazzy_typestore())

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
                    yield self._event(s)
        except TlogError as exc:
            raise ReplayError(str(exc)) from None

    def _event(self, s) -> Event:
        t, p = self._types, self.params
        if isinstance(s, AttitudeImuSample):
            imu = s.to_imu_sample()
            msg = messages.imu_to_msg(imu, matrix_to_rpy(s.r_ned_frd), t, frame="enu")
            return Event(seconds_to_ns(s.stamp), "imu", imu, (self.roles["imu"], ROLE_TYPES["imu"], msg))
        if isinstance(s, PressureSample):
            sec, nanosec = messages.sec_to_sec_nanosec(s.stamp)
            header = t.Header(stamp=t.Time(sec=sec, nanosec=nanosec), frame_id="baro")
            msg = t.FluidPressure(header=header, fluid_pressure=float(s.pressure_pa),
                                  variance=float(s.var_pa2 or 0.0))
            use = p.altitude_source == "pressure"
            sample = convert.fluid_pressure_to_sample(msg, p.qnh_pa) if use else None
            return Event(seconds_to_ns(s.stamp), "pressure", sample,
                         (self.roles["pressure"], ROLE_TYPES["pressure"], msg))
        if isinstance(s, FixSample):
            role, msg = "fix", messages.fix_to_msg(s, t, frame_id="gps")
        elif isinstance(s, VelocitySample):
            role, msg = "velocity", messages.velocity_to_msg(s, t, frame="enu")
        else:
            role, msg = "altitude", messages.altitude_to_msg(s, t, frame_id="baro")
            s = s if p.altitude_source == "altitude" else None
        return Event(stamp_to_ns(msg.header.stamp), role, s, (self.roles[role], ROLE_TYPES[role], msg))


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


def to_model_ned(lat_deg, lon_deg, h_m, datum: geodesy.Datum, projection: str):
    """Geodetic -> (n, e, d) [m] in the model's projection at ``datum`` (the estimator's frame)."""
    if projection == "great_circle":
        return geodesy.great_circle_geodetic_to_ned(lat_deg, lon_deg, h_m, datum)
    return geodesy.geodetic_to_ned(lat_deg, lon_deg, h_m, datum)


def truth_in_model_frame(t: np.ndarray, x_tp: np.ndarray, truth_datum: geodesy.Datum,
                         datum: geodesy.Datum, projection: str) -> np.ndarray:
    """Truth (T, 4) recorded in the tangent plane at ``truth_datum`` (``/truth/pose``) -> the
    estimator's frame (projection at ``datum``). psi becomes the track azimuth of the converted
    track (finite differences), unless the frame is the recorded one."""
    if projection == "tangent_plane" and truth_datum == datum:
        return x_tp
    lat, lon, h = geodesy.ned_to_geodetic(x_tp[:, 0], x_tp[:, 1], x_tp[:, 2], truth_datum)
    n, e, d = to_model_ned(lat, lon, h, datum, projection)
    if len(t) < 2:
        return np.column_stack([n, e, d, x_tp[:, 3]])
    psi = wrap_2pi(np.arctan2(np.gradient(e, t), np.gradient(n, t)))
    return np.column_stack([n, e, d, psi])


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


# ------------------------------------------------------------------------------ output
class OutputMessages:
    """Estimate -> the node's output messages (rosbags typestore objects) with their topics."""

    TOPICS = {"pose": OUT_POSE, "mode_probabilities": OUT_PROBS, "mode": OUT_MODE, "odometry": OUT_ODOM}

    def __init__(self, params: EstimatorParams):
        self.types = messages.MessageTypes.rosbags(jazzy_typestore())
        self.params = params

    def build(self, est) -> list[tuple[str, object]]:
        p = self.params
        msgs = messages.estimate_to_msgs(est, self.types, p.frame_id, p.child_frame_id, p.velocity_sigma_mps)
        return [(self.TOPICS[role], msg) for role, msg in msgs.items()]


class EstimateLog:
    """estimates.csv rows and the arrays kept for the plot and the RMSE."""

    def __init__(self, path: Path, mode_names: tuple[str, ...]):
        self.mode_names = mode_names
        self._file = open(path, "w", newline="")
        self._csv = csv.writer(self._file)
        self._csv.writerow(["t_s", "n_m", "e_m", "d_m", "psi_deg", "sigma_n_m", "sigma_e_m",
                            "sigma_d_m", "sigma_psi_deg", "map_mode", *[f"p_{m}" for m in mode_names],
                            "nis", "source"])
        self.t: list[float] = []
        self.x: list[np.ndarray] = []
        self.probs: list[np.ndarray] = []
        self.map_mode: list[int] = []

    def add(self, est) -> None:
        sig = np.sqrt(np.clip(np.diag(est.P), 0.0, None))
        self._csv.writerow([f"{est.t:.6f}", *(f"{v:.4f}" for v in est.x[:3]),
                            f"{math.degrees(est.x[3]):.4f}", *(f"{v:.4f}" for v in sig[:3]),
                            f"{math.degrees(sig[3]):.4f}", est.map_mode_name,
                            *(f"{p:.6f}" for p in est.mode_probabilities),
                            "" if est.innovation_nis is None else f"{est.innovation_nis:.4f}",
                            est.diagnostics.get("source", "")])
        self.t.append(float(est.t))
        self.x.append(np.array(est.x, dtype=float))
        self.probs.append(np.array(est.mode_probabilities, dtype=float))
        self.map_mode.append(int(est.map_mode))

    def close(self) -> None:
        self._file.close()


def truth_metrics(est_t, est_x, est_mode, mode_names, truth_t, truth_x, mode_t, mode_names_true):
    """RMSE [m, deg] of the estimates against the truth interpolated at their times, and the
    fraction of estimates whose MAP mode is the true mode. Estimates outside the truth's time
    span are ignored. Returns a dict, empty without overlap."""
    est_t, est_x = np.asarray(est_t), np.asarray(est_x)  # (K,), (K, 4)
    truth_t, truth_x = np.asarray(truth_t), np.asarray(truth_x)  # (T,), (T, 4)
    if est_t.size == 0 or truth_t.size < 2:
        return {}
    keep = (est_t >= truth_t[0]) & (est_t <= truth_t[-1])
    if not keep.any():
        return {}
    t = est_t[keep]
    ref = np.column_stack([np.interp(t, truth_t, truth_x[:, i]) for i in range(3)]
                          + [np.interp(t, truth_t, np.unwrap(truth_x[:, 3]))])
    err = est_x[keep, :3] - ref[:, :3]
    # wrapped through the unit circle; frames.wrap_pi would change the last digit of rmse_psi_deg
    dpsi = np.degrees(np.angle(np.exp(1j * (est_x[keep, 3] - ref[:, 3]))))
    rmse = np.sqrt(np.mean(err**2, axis=0))  # (3,)
    out = {"compared": int(keep.sum()), "rmse_n_m": float(rmse[0]), "rmse_e_m": float(rmse[1]),
           "rmse_d_m": float(rmse[2]), "rmse_psi_deg": float(np.sqrt(np.mean(dpsi**2)))}
    if mode_t:
        idx = np.clip(np.searchsorted(np.asarray(mode_t), t, side="right") - 1, 0, len(mode_t) - 1)
        true_names = np.asarray(mode_names_true)[idx]
        est_names = np.asarray(mode_names)[np.asarray(est_mode)[keep]]
        out["mode_accuracy"] = float(np.mean(true_names == est_names))
    return out


def plot_track(path: Path, log: EstimateLog, fixes_ned: np.ndarray, truth_t, truth_x, title: str) -> None:
    """track.png: plan view (fixes, estimate, truth), height above the datum, mode probabilities."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = log.t[0]
    t = np.asarray(log.t) - t0  # plotted from the first estimate [s]
    x = np.asarray(log.x).reshape(-1, 4)
    truth_t = np.asarray(truth_t) - t0
    fig = plt.figure(figsize=(15, 7.5))
    grid = fig.add_gridspec(2, 2, width_ratios=[1.1, 1.0])
    axes = [fig.add_subplot(grid[:, 0]), fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, 1])]
    ax = axes[0]
    if len(fixes_ned):
        ax.plot(fixes_ned[:, 2], fixes_ned[:, 1], ".", ms=3, color="0.6", label="fixes")
    if len(truth_t):
        ax.plot(truth_x[:, 1], truth_x[:, 0], "-", color="k", lw=1, label="truth")
    ax.plot(x[:, 1], x[:, 0], "-", color="C3", lw=1.2, label="estimate")
    ax.set(xlabel="east [m]", ylabel="north [m]", title=title)
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best")
    ax = axes[1]
    if len(fixes_ned):
        ax.plot(fixes_ned[:, 0] - t0, -fixes_ned[:, 3], ".", ms=3, color="0.6", label="fixes")
    if len(truth_t):
        ax.plot(truth_t, -truth_x[:, 2], "-", color="k", lw=1, label="truth")
    ax.plot(t, -x[:, 2], "-", color="C3", lw=1.2, label="estimate")
    ax.set(xlabel="time since the first estimate [s]", ylabel="height above datum (-d) [m]")
    ax.legend(loc="best")
    ax = axes[2]
    probs = np.asarray(log.probs).reshape(len(t), -1)
    for i, name in enumerate(log.mode_names):
        ax.plot(t, probs[:, i], lw=1.2, label=name)
    ax.set(xlabel="time since the first estimate [s]", ylabel="mode probability", ylim=(-0.02, 1.02))
    ax.legend(loc="best", ncol=len(log.mode_names))
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ---------------------------------------------------------------------------- the run
@dataclass
class ReplayResult:
    summary: dict
    interrupted: bool


def replay(source, params: EstimatorParams, out_dir: Path, storage: str = "sqlite3",
           progress: bool = True, plot: bool = True, model=None) -> ReplayResult:
    """Run the pipeline over ``source`` events and write every output into ``out_dir``."""
    from shepf_ros.core.model_file import load_model
    from shepf_ros.estimation.pipeline import EstimationPipeline

    model = model if model is not None else load_model(params.model_file or None)
    pipeline = EstimationPipeline(params, model)
    builder = OutputMessages(params)
    out_dir.mkdir(parents=True, exist_ok=True)
    log = EstimateLog(out_dir / "estimates.csv", pipeline.mode_names)
    derive = None if "velocity" in source.roles else FixVelocity()
    read: Counter[str] = Counter()
    fixes: list[tuple[float, float, float, float]] = []
    truth_t: list[float] = []
    truth_x: list[tuple] = []
    mode_t: list[float] = []
    mode_v: list[str] = []
    uncopied: set[str] = set()
    warnings: list[str] = []
    interrupted = False
    wall0 = time.perf_counter()
    bar = _progress_bar(source.total, progress)

    def samples(bag):
        """The recording's estimator inputs, in record order; copies every message to ``bag``
        and keeps the truth and the fixes on the way."""
        for ev in source.events():
            bar.update(1)
            if ev.copy is not None and ev.copy[0] not in uncopied:
                if ev.copy[0] in OUTPUT_TOPICS:  # a previous replay's estimates
                    uncopied.add(ev.copy[0])
                    warnings.append(f"{ev.copy[0]} of the input not copied: replaced by "
                                    f"this replay's")
                else:
                    _copy(bag, ev, uncopied, warnings)
            if ev.role == "truth":
                kind, t, value = ev.sample
                if kind == "pose":
                    truth_t.append(t)
                    truth_x.append(value)
                else:
                    mode_t.append(t)
                    mode_v.append(value)
                continue
            if ev.role is None or ev.sample is None:
                continue
            read[ev.role] += 1
            if isinstance(ev.sample, FixSample):
                fixes.append((ev.sample.stamp, ev.sample.lat_deg, ev.sample.lon_deg, ev.sample.alt_m))
                if derive is not None:
                    v = derive.update(ev.sample)
                    if v is not None:
                        yield v
            yield ev.sample

    try:
        with BagWriter(out_dir / "bag", storage=storage) as bag:
            try:
                for est in pipeline.iter_run(samples(bag)):
                    log.add(est)
                    for topic, msg in builder.build(est):
                        bag.write(topic, seconds_to_ns(est.t), msg)
            except KeyboardInterrupt:
                interrupted = True
    except KeyboardInterrupt:  # a second Ctrl-C while closing: the writer's close still ran
        interrupted = True
    finally:
        bar.close()
        log.close()
        source.close()
    wall = time.perf_counter() - wall0
    datum = pipeline.datum
    fixes_ned = np.empty((0, 4))
    if fixes and datum is not None:
        f = np.asarray(fixes)
        n, e, d = to_model_ned(f[:, 1], f[:, 2], f[:, 3], datum, model.projection)
        fixes_ned = np.column_stack([f[:, 0], n, e, d])
        dist0 = math.hypot(float(n[0]), float(e[0]))
        if dist0 > FAR_DATUM_M:
            warnings.append(f"the first fix is {dist0 / 1e3:.0f} km from the datum: pass a datum "
                            f"(--params) or a model file without one (--model)")
    tx = np.asarray(truth_x, dtype=float).reshape(-1, 4)
    truth_datum = getattr(source, "truth_datum", None) or datum
    if len(tx) and datum is not None:
        tx = truth_in_model_frame(np.asarray(truth_t), tx, truth_datum, datum, model.projection)
    metrics = truth_metrics(log.t, log.x, log.map_mode, pipeline.mode_names, truth_t, tx, mode_t, mode_v)
    if log.t and fixes_ned.size:
        est_x = np.asarray(log.x)
        metrics["fix_follow_rms_m"] = _fix_follow(np.asarray(log.t), est_x, fixes_ned)
    duration = source.duration_s
    not_rejections = ("initializations", "resets")
    rejected = Counter(source.rejected) + Counter({k: v for k, v in pipeline.stats.items()
                                                   if k not in not_rejections})
    summary = {
        "input": str(getattr(source, "path", "")) or str(getattr(source.reader, "path", "")),
        "topics": source.roles,
        "notes": source.notes + warnings,
        "duration_s": duration,
        "wall_s": wall,
        "speedup": duration / wall if wall > 0 else None,
        "messages_used": dict(read),
        "samples_accepted": dict(pipeline.accepted),
        "rejected": {k: int(v) for k, v in sorted(rejected.items())},
        "corrupt_skipped": {k: int(v) for k, v in source.corrupt.items()},
        "initializations": int(pipeline.stats.get("initializations", 0)),
        "estimates": len(log.t),
        "method": params.method,
        "particles": params.particles,
        "model": model.name,
        "datum": None if datum is None else [datum.lat_deg, datum.lon_deg, datum.h_m],
        "truth": metrics,
        "interrupted": interrupted,
        "outputs": {"bag": str(out_dir / "bag"), "csv": str(out_dir / "estimates.csv"),
                    "plot": str(out_dir / "track.png") if plot and log.t else None},
    }
    if plot and log.t:
        plot_track(out_dir / "track.png", log, fixes_ned, np.asarray(truth_t), tx,
                   f"{model.name}: {params.method} ({Path(summary['input']).name})")
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return ReplayResult(summary, interrupted)


def _fix_follow(est_t: np.ndarray, est_x: np.ndarray, fixes_ned: np.ndarray) -> float:
    """Horizontal RMS distance [m] between each fix (after the first estimate) and the
    estimate interpolated at the fix's stamp."""
    keep = (fixes_ned[:, 0] >= est_t[0]) & (fixes_ned[:, 0] <= est_t[-1])
    if not keep.any():
        return float("nan")
    f = fixes_ned[keep]
    n = np.interp(f[:, 0], est_t, est_x[:, 0])
    e = np.interp(f[:, 0], est_t, est_x[:, 1])
    return float(np.sqrt(np.mean((n - f[:, 1]) ** 2 + (e - f[:, 2]) ** 2)))


def _copy(bag: BagWriter, ev: Event, uncopied: set, warnings: list) -> None:
    topic, msgtype, msg = ev.copy
    try:
        bag.write(topic, ev.log_ns, msg, msgtype=msgtype)
    except (BagError, AttributeError, KeyError, TypeError, ValueError) as exc:
        uncopied.add(topic)
        warnings.append(f"{topic} [{msgtype}] not copied to the output bag ({type(exc).__name__})")


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _progress_bar(total: int, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="msg", desc="shepf-replay", file=sys.stderr, mininterval=0.5,
                disable=None if total > 2000 else True)


def format_summary(s: dict) -> str:
    """The printed summary (a few lines)."""
    lines = [f"shepf-replay: {s['input']}"]
    lines += [f"  note: {n}" for n in s["notes"]]
    lines.append("  topics: " + ", ".join(f"{r}={t}" for r, t in s["topics"].items()))
    speed = f"{s['speedup']:.0f}x real time" if s["speedup"] else "-"
    method = f"{s['method']} ({s['particles']} particles)" if s["method"] == "asr_upf" else s["method"]
    lines.append(f"  recording {s['duration_s']:.1f} s replayed in {s['wall_s']:.1f} s ({speed}); "
                 f"{method}, model {s['model']}")
    used = ", ".join(f"{k} {v}" for k, v in s["messages_used"].items())
    lines.append("  messages used: " + (used or "none"))
    rejected = s["rejected"]
    lines.append("  rejected: " + (", ".join(f"{k} {v}" for k, v in rejected.items()) or "none"))
    if s["corrupt_skipped"]:
        corrupt = ", ".join(f"{k} {v}" for k, v in s["corrupt_skipped"].items())
        lines.append("  corrupt messages skipped: " + corrupt)
    lines.append(f"  estimates: {s['estimates']} (filter started {s['initializations']} time(s)); "
                 f"datum {s['datum']}")
    m = s["truth"]
    if "rmse_n_m" in m:
        modes = f"; MAP mode correct {100 * m['mode_accuracy']:.1f} %" if "mode_accuracy" in m else ""
        lines.append(f"  RMSE vs truth: n {m['rmse_n_m']:.2f} m, e {m['rmse_e_m']:.2f} m, "
                     f"d {m['rmse_d_m']:.2f} m, psi {m['rmse_psi_deg']:.2f} deg{modes}")
    if "fix_follow_rms_m" in m:
        lines.append(f"  horizontal RMS distance estimate - fixes: {m['fix_follow_rms_m']:.2f} m")
    out = s["outputs"]
    plot = f", {out['plot']}" if out["plot"] else ""
    lines.append(f"  outputs: {out['bag']} (rosbag2), {out['csv']}{plot}")
    if s["interrupted"]:
        lines.append("  interrupted: the outputs hold the part replayed so far")
    return "\n".join(lines)


# --------------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="shepf-replay",
        description="Replay a recording through the shepf_ros estimator (same buffer, estimator and "
                    "parameter file as the node, no ROS runtime) and write a rosbag2 with the estimates, "
                    "estimates.csv, track.png and summary.json.")
    p.add_argument("input", nargs="?", type=Path,
                   help="rosbag2 directory, .db3, .mcap, ROS 1 .bag or MAVLink .tlog "
                        "(default: the embedded simulated base-turn recording)")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default ./shepf_replay_<input name>); must not hold a "
                        "previous replay unless --force")
    p.add_argument("--params", type=Path, default=None,
                   help="estimator parameter file (ROS 2 format, as config/estimator.yaml; "
                        "default: the packaged one)")
    p.add_argument("--model", type=Path, default=None,
                   help="hybrid model file (overrides the parameter file's model_file)")
    p.add_argument("--topic-map", default=None, metavar="ROLE=TOPIC,...",
                   help="input topics by role: fix, altitude, pressure, velocity, imu "
                        "(e.g. fix=/gps/fix,imu=/imu/data)")
    p.add_argument("--format", choices=("sqlite3", "mcap"), default="sqlite3", help="output bag storage")
    p.add_argument("--method", default=None, help="override the parameter file's method")
    p.add_argument("--particles", type=int, default=None, help="override the parameter file's particles")
    p.add_argument("--seed", type=int, default=None, help="override the parameter file's seed")
    p.add_argument("--force", action="store_true", help="replace the outputs of a previous replay in --out")
    p.add_argument("--no-plot", action="store_true", help="do not draw track.png")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _load_params(args) -> EstimatorParams:
    try:
        params = EstimatorParams.from_yaml(args.params or EstimatorParams.default_yaml_path())
        if args.model is not None:
            params.model_file = str(args.model)
        for name in ("method", "particles", "seed"):
            if getattr(args, name) is not None:
                setattr(params, name, getattr(args, name))
        params.validate()
    except ValueError as exc:
        raise ReplayError(" ".join(str(exc).split())) from None
    return params


def _prepare_out(out: Path, force: bool) -> None:
    names = ("bag", "estimates.csv", "track.png", "summary.json")
    if out.exists() and not out.is_dir():
        raise ReplayError(f"--out {out} is a file, not a directory")
    present = [n for n in names if (out / n).exists()]
    if present and not force:
        raise ReplayError(f"--out {out} already holds a replay ({', '.join(present)}); "
                          f"use --force or another --out")
    if present:
        import shutil

        for n in present:
            target = out / n
            shutil.rmtree(target) if target.is_dir() else target.unlink()


def main(argv=None) -> int:
    """Entry point of ``shepf-replay``; returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        params = _load_params(args)
        from shepf_ros.core.model_file import ModelFileError, load_model

        try:
            model = load_model(params.model_file or None)
        except ModelFileError as exc:
            raise ReplayError(" ".join(str(exc).split())) from None
        path = args.input if args.input is not None else embedded_recording()
        out = args.out or Path(f"shepf_replay_{path.stem or 'input'}")
        source = open_source(path, params, parse_topic_map(args.topic_map))
        _prepare_out(out, args.force)
        result = replay(source, params, out, storage=args.format, progress=not args.no_progress,
                        plot=not args.no_plot, model=model)
    except ReplayError as exc:
        print(f"shepf-replay: error: {exc}", file=sys.stderr)
        return 2
    except BagError as exc:
        print(f"shepf-replay: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nshepf-replay: interrupted before the replay started", file=sys.stderr)
        return 130
    print(format_summary(result.summary))
    return 130 if result.interrupted else 0


if __name__ == "__main__":
    sys.exit(main())
