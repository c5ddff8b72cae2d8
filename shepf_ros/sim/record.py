"""``shepf-sim``: record a simulated base-turn flight as a rosbag2 or as a MAVLink ``.tlog``.

The rosbag2 holds what a real aircraft's drivers would publish (REP 103 / 145 conventions, the
node's default topic names) plus the truth:

==================  ==============================  ==========================================
topic               type                            content
==================  ==============================  ==========================================
``/fix``            sensor_msgs/msg/NavSatFix       noisy GNSS fix, diagonal ENU covariance
``/altitude``       geometry_msgs/msg/PointStamped  barometric altitude MSL [m] in ``point.z``
``/velocity``       geometry_msgs/msg/TwistStamped  ground velocity, ENU axes [m/s]
``/imu``            sensor_msgs/msg/Imu             attitude (FLU body in ENU) + specific force
``/truth/pose``     geometry_msgs/msg/PoseStamped   true (n, e, d) [m] in ``map_ned`` at the
                                                    datum, yaw = track azimuth psi about down
``/truth/mode``     std_msgs/msg/String             true flight mode name (record time = stamp)
==================  ==============================  ==========================================

Stamps are ``start_time + t`` [s] with the simulator's ``t`` (0 at the IAF); the record time of
every message equals its header stamp. Beside the bag, ``simulation.yaml`` records the seed,
the configuration, the datum and the start time.

The ``.tlog`` form (``--format tlog``) encodes the same streams as MAVLink 2 messages of an
autopilot (:func:`flight_to_mavlink`): GPS_RAW_INT, GLOBAL_POSITION_INT, ATTITUDE, HIGHRES_IMU,
ALTITUDE and VFR_HUD (the barometric altitude, MSL) and a 1 Hz HEARTBEAT, stamped with a time
since boot; the log time is ``start_time + t``.
"""
from __future__ import annotations

import argparse
import math
import struct
import sys
from collections.abc import Iterator
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import yaml

from shepf_ros.core.frames import GRAVITY, rpy_to_matrix, wrap_pi, yaw_quaternion
from shepf_ros.estimation.samples import AltitudeSample, FixSample, ImuSample, VelocitySample
from shepf_ros.io import messages
from shepf_ros.io.bag import BagError, BagWriter, jazzy_typestore, stamp_to_ns
from shepf_ros.io.mavlink.mapper import UINT16_UNKNOWN
from shepf_ros.sim.simulator import SimConfig, SimulatedFlight, simulate_flight

DEFAULT_START_TIME = 1_700_000_000.0  # [s] UNIX time of t = 0 (2023-11-14), deterministic output
DEFAULT_BOOT_TIME = 120.0  # [s] autopilot uptime at t = 0 in the MAVLink encoding
FORMATS = ("sqlite3", "mcap", "tlog")
INPUT_TOPICS = {"fix": "/fix", "altitude": "/altitude", "velocity": "/velocity", "imu": "/imu"}
INPUT_TYPES = {"fix": "sensor_msgs/msg/NavSatFix", "altitude": "geometry_msgs/msg/PointStamped",
               "velocity": "geometry_msgs/msg/TwistStamped", "imu": "sensor_msgs/msg/Imu"}
TRUTH_POSE, TRUTH_MODE = "/truth/pose", "/truth/mode"
TRUTH_FRAME = "map_ned"


def _attitude_at(flight: SimulatedFlight, t: float) -> np.ndarray:
    """Attitude (3,) roll, pitch, yaw [rad] at ``t`` [s], interpolated (yaw unwrapped)."""
    rpy = flight.attitude_rpy
    out = [np.interp(t, flight.t, rpy[:, 0]), np.interp(t, flight.t, rpy[:, 1]),
           np.interp(t, flight.t, np.unwrap(rpy[:, 2]))]
    return np.array(out)


def _truncate(flight: SimulatedFlight, duration_s: float | None):
    """Samples and truth steps with t <= duration_s (all when None)."""
    end = math.inf if duration_s is None else duration_s
    samples = [s for s in flight.samples() if s.stamp <= end]
    steps = np.flatnonzero(flight.t <= end)
    return samples, steps


def write_rosbag(flight: SimulatedFlight, out_dir: Path, storage: str = "sqlite3",
                 start_time: float = DEFAULT_START_TIME, truth_rate_hz: float = 10.0,
                 duration_s: float | None = None, progress=None) -> dict[str, int]:
    """Write ``flight`` as a rosbag2 at ``out_dir``; returns the message count per topic."""
    ts = jazzy_typestore()
    types = messages.MessageTypes.rosbags(ts)
    samples, steps = _truncate(flight, duration_s)
    stride = max(1, round(1.0 / (truth_rate_hz * flight.config.dt)))
    steps = steps[::stride]
    pose_t = ts.types["geometry_msgs/msg/PoseStamped"]
    pose_c = ts.types["geometry_msgs/msg/Pose"]
    string_t = ts.types["std_msgs/msg/String"]
    with BagWriter(out_dir, storage=storage) as bag:
        for topic, msgtype in INPUT_TYPES.items():
            bag.add_topic(INPUT_TOPICS[topic], msgtype)
        bag.add_topic(TRUTH_POSE, "geometry_msgs/msg/PoseStamped")
        bag.add_topic(TRUTH_MODE, "std_msgs/msg/String")
        events = [(s.stamp, 0, s) for s in samples] + [(float(flight.t[k]), 1, int(k)) for k in steps]
        events.sort(key=lambda e: (e[0], e[1]))
        for i, (t, kind, item) in enumerate(events):
            stamp = start_time + t
            if kind == 0:
                topic, msg = _input_msg(flight, item, stamp, types)
                bag.write(topic, stamp_to_ns(msg.header.stamp), msg)  # record time = header stamp
            else:
                x = flight.x_true[item]
                qx, qy, qz, qw = yaw_quaternion(float(x[3]))
                sec, nanosec = messages.sec_to_sec_nanosec(stamp)
                pose = pose_t(
                    header=types.Header(stamp=types.Time(sec=sec, nanosec=nanosec), frame_id=TRUTH_FRAME),
                    pose=pose_c(position=types.Point(x=float(x[0]), y=float(x[1]), z=float(x[2])),
                                orientation=types.Quaternion(x=qx, y=qy, z=qz, w=qw)))
                bag.write(TRUTH_POSE, stamp_to_ns(pose.header.stamp), pose)
                mode = flight.mode_names[flight.mode_true[item]]
                bag.write(TRUTH_MODE, stamp_to_ns(pose.header.stamp), string_t(data=mode))
            if progress is not None and i % 2000 == 0:
                progress(i, len(events))
        return dict(bag.counts)


def _input_msg(flight: SimulatedFlight, sample, stamp: float, types):
    """(topic, message) of one simulator sample, re-stamped at ``stamp`` [s]."""
    if isinstance(sample, FixSample):
        return INPUT_TOPICS["fix"], messages.fix_to_msg(_restamp(sample, stamp), types, frame_id="gps")
    if isinstance(sample, AltitudeSample):
        msg = messages.altitude_to_msg(_restamp(sample, stamp), types, frame_id="baro")
        return INPUT_TOPICS["altitude"], msg
    if isinstance(sample, VelocitySample):
        return INPUT_TOPICS["velocity"], messages.velocity_to_msg(_restamp(sample, stamp), types, frame="enu",
                                                                 frame_id="map")
    if isinstance(sample, ImuSample):
        rpy = _attitude_at(flight, sample.stamp)
        return INPUT_TOPICS["imu"], messages.imu_to_msg(_restamp(sample, stamp), rpy, types, frame="enu",
                                                       frame_id="imu_link")
    raise TypeError(f"unknown sample {sample!r}")


def _restamp(sample, stamp: float):
    return replace(sample, stamp=stamp)


# ----------------------------------------------------------------------------- MAVLink
def flight_to_mavlink(flight: SimulatedFlight, boot_time_s: float = DEFAULT_BOOT_TIME,
                      duration_s: float | None = None, system_id: int = 1) -> Iterator[tuple[float, object]]:
    """The flight's sensor streams as MAVLink 2 messages of an autopilot, in time order.

    Yields ``(t, message)`` with the simulator time ``t`` [s]; ``message`` is a pymavlink
    ``common`` dialect object to pack. Autopilot stamps are ``boot_time_s + t`` since boot.
    Fix -> GPS_RAW_INT (h_acc/v_acc and eph/epv = 1-sigma x 100 from the covariance, so a
    UERE of 1 m reproduces it; vel / cog from the last velocity), velocity ->
    GLOBAL_POSITION_INT (true position, relative_alt above the datum), IMU -> ATTITUDE +
    HIGHRES_IMU (specific force in FRD), altitude -> ALTITUDE (altitude_amsl) and VFR_HUD (alt
    MSL, as ArduPlane sends it), HEARTBEAT at 1 Hz. At equal times an altitude comes first.
    """
    from pymavlink.dialects.v20 import common as mav

    samples, _ = _truncate(flight, duration_s)
    end = samples[-1].stamp if samples else 0.0
    events: list[tuple[float, int, object]] = [(float(k), 0, None) for k in range(int(end) + 1)]
    events += [(s.stamp, 1 if isinstance(s, AltitudeSample) else 2, s) for s in samples]
    events.sort(key=lambda e: (e[0], e[1]))
    last_v = np.zeros(3)
    for t, kind, s in events:
        boot_ms = int(round((boot_time_s + t) * 1e3))
        boot_us = int(round((boot_time_s + t) * 1e6))
        if kind == 0:
            yield t, mav.MAVLink_heartbeat_message(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                   0, 0, mav.MAV_STATE_ACTIVE, 3)
        elif isinstance(s, FixSample):
            sig_h = math.sqrt(s.covariance_enu[0, 0]) if s.covariance_enu is not None else None
            sig_v = math.sqrt(s.covariance_enu[2, 2]) if s.covariance_enu is not None else None
            speed = math.hypot(last_v[0], last_v[1])
            cog = math.degrees(math.atan2(last_v[1], last_v[0])) % 360.0
            yield t, mav.MAVLink_gps_raw_int_message(
                boot_us, 3, round(s.lat_deg * 1e7), round(s.lon_deg * 1e7), round(s.alt_m * 1e3),
                UINT16_UNKNOWN if sig_h is None else round(sig_h * 100),
                UINT16_UNKNOWN if sig_v is None else round(sig_v * 100),
                round(speed * 100), round(cog * 100) % 36000, 14, round(s.alt_m * 1e3),
                0 if sig_h is None else round(sig_h * 1e3),
                0 if sig_v is None else round(sig_v * 1e3), 0, 0, 0)
        elif isinstance(s, VelocitySample):
            last_v = np.asarray(s.v_ned, float)
            lat, lon, h = (np.interp(t, flight.t, flight.geodetic_true[:, i]) for i in range(3))
            hdg = round(math.degrees(math.atan2(last_v[1], last_v[0])) % 360.0 * 100) % 36000
            yield t, mav.MAVLink_global_position_int_message(
                boot_ms, round(lat * 1e7), round(lon * 1e7), round(h * 1e3),
                round((h - flight.datum.h_m) * 1e3), *(int(round(v * 100)) for v in last_v), hdg)
        elif isinstance(s, ImuSample):
            roll, pitch, yaw = _attitude_at(flight, t)
            yaw = wrap_pi(yaw)
            yield t, mav.MAVLink_attitude_message(boot_ms, roll, pitch, yaw, 0.0, 0.0, 0.0)
            r_nb = rpy_to_matrix(roll, pitch, yaw)
            f = r_nb.T @ (np.asarray(s.a_ned, float) - np.array([0.0, 0.0, GRAVITY]))
            yield t, mav.MAVLink_highres_imu_message(boot_us, *f, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                     0.0, 0.0, 0.0, 0.0, 0b111, 0)
        elif isinstance(s, AltitudeSample):
            rel = s.alt_m - flight.datum.h_m
            yield t, mav.MAVLink_altitude_message(boot_us, s.alt_m, s.alt_m, rel, rel, -1000.0, -1.0)
            speed = math.hypot(last_v[0], last_v[1])
            heading = round(math.degrees(math.atan2(last_v[1], last_v[0])) % 360.0) % 360
            yield t, mav.MAVLink_vfr_hud_message(speed, speed, heading, 50, s.alt_m, -last_v[2])


def write_tlog(flight: SimulatedFlight, path: Path, start_time: float = DEFAULT_START_TIME,
               boot_time_s: float = DEFAULT_BOOT_TIME, duration_s: float | None = None,
               system_id: int = 1) -> int:
    """Write the MAVLink encoding of ``flight`` as a ``.tlog`` (log time ``start_time + t``).

    Returns the number of packets. ``path`` must not exist.
    """
    from pymavlink.dialects.v20 import common as mav

    if path.exists():
        raise BagError(f"output {path} already exists: choose a new name or delete it")
    path.parent.mkdir(parents=True, exist_ok=True)
    sender = mav.MAVLink(None, srcSystem=system_id, srcComponent=1)
    n = 0
    with open(path, "wb") as f:
        for t, msg in flight_to_mavlink(flight, boot_time_s, duration_s, system_id):
            f.write(struct.pack(">Q", int(round((start_time + t) * 1e6))))
            f.write(msg.pack(sender))
            n += 1
    return n


# --------------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="shepf-sim",
        description="Simulate the paper's base-turn approach and record it as a rosbag2 (input "
                    "topics /fix /altitude /velocity /imu plus /truth/pose and /truth/mode) or as "
                    "a MAVLink 2 .tlog.")
    p.add_argument("--out", required=True, type=Path,
                   help="output: a new directory for a rosbag2, or a new .tlog file with --format tlog")
    p.add_argument("--format", choices=FORMATS, default="sqlite3",
                   help="rosbag2 storage, or tlog (default sqlite3)")
    p.add_argument("--seed", type=int, default=0, help="simulator seed (default 0)")
    p.add_argument("--scale", type=float, default=1.0,
                   help="shorten the flight: speeds x scale, rates / scale, in (0, 1] "
                        "(default 1: the paper's)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="keep only the first S seconds of the flight (default: all, ~700 s)")
    p.add_argument("--start-time", type=float, default=DEFAULT_START_TIME, metavar="UNIX_S",
                   help=f"UNIX time [s] of the flight's t = 0 (default {DEFAULT_START_TIME:.0f})")
    p.add_argument("--truth-rate", type=float, default=10.0, metavar="HZ",
                   help="rate of /truth/pose and /truth/mode [Hz] (default 10, the simulator step)")
    p.add_argument("--jitter", type=float, default=0.0, metavar="S",
                   help="std of the sensor stamp jitter [s] (default 0)")
    return p


def _check_args(args) -> None:
    if not 0 < args.scale <= 1:
        raise ValueError(f"--scale must be in (0, 1], got {args.scale}")
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration must be positive, got {args.duration}")
    if not args.truth_rate > 0:
        raise ValueError(f"--truth-rate must be positive, got {args.truth_rate}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    if not (math.isfinite(args.start_time) and args.start_time >= 0):
        raise ValueError(f"--start-time must be a non-negative UNIX time, got {args.start_time}")
    if args.out.exists():
        raise ValueError(f"--out {args.out} already exists: choose a new path or delete it")


def main(argv=None) -> int:
    """Entry point of ``shepf-sim``; returns the exit status (0 on success)."""
    args = _parser().parse_args(argv)
    try:
        _check_args(args)
        config = SimConfig(stamp_jitter_s=args.jitter)
        if args.scale != 1.0:
            config = config.scaled(args.scale)
        print(f"shepf-sim: simulating the base-turn flight (seed {args.seed}, scale {args.scale:g}) ...",
              flush=True)
        flight = simulate_flight(config, seed=args.seed)
        if args.format == "tlog":
            n = write_tlog(flight, args.out, start_time=args.start_time, duration_s=args.duration)
            print(f"shepf-sim: wrote {n} MAVLink packets to {args.out}")
            return 0

        def progress(i, total):
            print(f"\rshepf-sim: writing {100 * i / total:5.1f} %", end="", file=sys.stderr, flush=True)

        counts = write_rosbag(flight, args.out, storage=args.format, start_time=args.start_time,
                              truth_rate_hz=args.truth_rate, duration_s=args.duration, progress=progress)
        print("", file=sys.stderr)
        _write_provenance(args, flight)
    except (ValueError, BagError, OSError) as exc:
        print(f"shepf-sim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nshepf-sim: interrupted; the output bag is closed and holds what was written",
              file=sys.stderr)
        return 130
    size = sum(f.stat().st_size for f in args.out.iterdir()) / 1e6
    summary = ", ".join(f"{t} {n}" for t, n in sorted(counts.items()))
    print(f"shepf-sim: wrote {args.out} ({args.format}, {size:.1f} MB, {flight.t[-1]:.0f} s): {summary}")
    return 0


def _write_provenance(args, flight: SimulatedFlight) -> None:
    info = {
        "generator": "shepf-sim",
        "seed": args.seed,
        "scale": args.scale,
        "duration_s": args.duration,
        "start_time_s": args.start_time,
        "datum": {"lat_deg": flight.datum.lat_deg, "lon_deg": flight.datum.lon_deg, "h_m": flight.datum.h_m},
        "mode_names": list(flight.mode_names),
        "switch_times_s": [float(x) for x in flight.switch_times],
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(flight.config).items()},
    }
    (args.out / "simulation.yaml").write_text(yaml.safe_dump(info, sort_keys=False))


if __name__ == "__main__":
    sys.exit(main())
