"""ROS 2 MAVLink bridge: an autopilot's telemetry (pymavlink) -> the estimator's input topics.

``ros2 run shepf_ros mavlink_bridge --ros-args -p url:=udpin:0.0.0.0:14550`` (any pymavlink
connection string: ``udpin:``, ``udpout:``, ``tcp:``, a serial device ``/dev/ttyACM0`` with
``baud``, or a ``.tlog`` file). The mapping is :class:`shepf_ros.io.mavlink.mapper.MavlinkMapper` (the
one ``shepf-replay`` uses for ``.tlog``); this node only publishes its samples.

Publications (relative names, sensor-data QoS, REP 103 / 145):
  ``fix`` sensor_msgs/NavSatFix (GPS_RAW_INT: status from fix_type, covariance from h_acc/v_acc
  or HDOP/VDOP x ``uere_m``), ``velocity`` geometry_msgs/TwistStamped (ENU axes, from
  GLOBAL_POSITION_INT or GPS_RAW_INT vel/cog), ``imu`` sensor_msgs/Imu (ATTITUDE or
  ATTITUDE_QUATERNION + SCALED_IMU / HIGHRES_IMU: FLU body orientation in ENU, specific force
  and rates in FLU), ``altitude`` geometry_msgs/PointStamped (z = VFR_HUD.alt or
  ALTITUDE.altitude_amsl [m MSL]), ``pressure`` sensor_msgs/FluidPressure (SCALED_PRESSURE,
  [Pa]), ``/diagnostics`` (link state from HEARTBEAT, message counts, clock re-syncs) every
  ``diagnostics_period_s``.
Stamps: autopilot boot time mapped to this node's clock (:class:`~shepf_ros.io.mavlink.clock.BootClock`).
The default topic names match the estimator's, so both nodes in one namespace connect.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, Quaternion, TwistStamped, Vector3
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, Imu, NavSatFix
from std_msgs.msg import Header

from ..core.frames import frd_to_flu, matrix_to_quaternion, ned_frd_to_enu_flu
from ..estimation.params import Settings, setting, settings_of
from ..estimation.samples import AltitudeSample, FixSample, VelocitySample
from ..io import messages
from ..io.mavlink.clock import BootClock
from ..io.mavlink.link import LinkMonitor
from ..io.mavlink.mapper import (
    ALTITUDE_SOURCES,
    FIX_ALTITUDES,
    VELOCITY_SOURCES,
    AttitudeImuSample,
    MavlinkMapper,
    PressureSample,
)
from . import parameters
from .lifecycle import run_node
from .qos import sensor_qos

NODE_NAME = "mavlink_bridge"


@dataclass
class BridgeParams(Settings):
    """Every parameter of the bridge (the same kind of schema as the estimator's)."""

    url: str = setting("udpin:0.0.0.0:14550", "pymavlink connection string: udpin:/udpout:/tcp:, serial "
                                              "device, .tlog", non_empty=True)
    baud: int = setting(57600, "Serial baud rate (serial devices only)", unit="baud", low=1, high=10**7)
    system_id: int = setting(0, "MAVLink system id of the vehicle; 0 = the first vehicle heard",
                             low=0, high=255)
    uere_m: float = setting(1.0, "User range error: sigma = HDOP/VDOP x uere_m when h_acc/v_acc are absent",
                            unit="m", low=0.0, high=1000.0, open_low=True)
    fix_altitude: str = setting("msl", "Fix altitude: msl (GPS_RAW_INT.alt) or ellipsoid (alt_ellipsoid)",
                                choices=FIX_ALTITUDES)
    velocity_source: str = setting("global_position", "Velocity: global_position (GLOBAL_POSITION_INT "
                                                      "vx/vy/vz) or gps_raw (GPS_RAW_INT vel/cog, horizontal "
                                                      "only)", choices=VELOCITY_SOURCES)
    altitude_source: str = setting("vfr_hud", "Altitude topic from: vfr_hud (VFR_HUD.alt), altitude "
                                              "(ALTITUDE.altitude_amsl) or none", choices=ALTITUDE_SOURCES)
    altitude_sigma_m: float = setting(0.0, "1-sigma reported with the altitude (0 = unknown); informational",
                                      unit="m", low=0.0, high=1000.0)
    heartbeat_timeout_s: float = setting(3.0, "The link is lost when no vehicle HEARTBEAT arrives for this "
                                              "long",
                                         unit="s", low=0.0, high=3600.0, open_low=True)
    reboot_threshold_s: float = setting(1.0, "Autopilot time going back by more than this is a reboot: "
                                             "re-sync",
                                        unit="s", low=0.0, high=3600.0, open_low=True)
    max_skew_s: float = setting(10.0, "Re-sync the time offset when mapped and host time differ by more",
                                unit="s", low=0.0, high=1e6, open_low=True)
    poll_period_s: float = setting(0.005, "Period of reading the MAVLink connection", unit="s",
                                   low=0.0, high=1.0, open_low=True)
    send_heartbeat: bool = setting(True, "Send a 1 Hz ground-station HEARTBEAT (lets udpout / serial links "
                                         "know us)")
    diagnostics_period_s: float = setting(1.0, "Period of /diagnostics (steady clock)", unit="s",
                                          low=0.0, high=3600.0, open_low=True)
    fix_frame_id: str = setting("gps", "frame_id of fix", non_empty=True)
    imu_frame_id: str = setting("base_link", "frame_id of imu (the FLU body)", non_empty=True)
    velocity_frame_id: str = setting("map", "frame_id of velocity (ENU axes)", non_empty=True)
    altitude_frame_id: str = setting("baro", "frame_id of altitude and pressure", non_empty=True)
    qos_depth: int = setting(20, "History depth of the best-effort publishers", low=1, high=10000)


SETTINGS = settings_of(BridgeParams)


class MavlinkBridgeNode(Node):
    """The bridge node; ``ValueError`` from the constructor means a bad parameter or URL."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.params = BridgeParams.from_dict(parameters.declare(self, SETTINGS))
        p = self.p = self.params
        self.clock_map = BootClock(p.reboot_threshold_s, p.max_skew_s)
        var = p.altitude_sigma_m ** 2 if p.altitude_sigma_m > 0 else None
        self.mapper = MavlinkMapper(system_id=p.system_id, uere_m=p.uere_m,
                                    fix_altitude=p.fix_altitude, velocity_source=p.velocity_source,
                                    altitude_source=p.altitude_source, altitude_var_m2=var,
                                    clock=self.clock_map)
        self.link = LinkMonitor(p.heartbeat_timeout_s)
        self.types = messages.MessageTypes.ros()
        self.conn = _connect(p.url, p.baud)
        qos = sensor_qos(p.qos_depth)
        self.pub = {
            "fix": self.create_publisher(NavSatFix, "fix", qos),
            "velocity": self.create_publisher(TwistStamped, "velocity", qos),
            "imu": self.create_publisher(Imu, "imu", qos),
            "altitude": self.create_publisher(PointStamped, "altitude", qos),
            "pressure": self.create_publisher(FluidPressure, "pressure", qos),
        }
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.published = {k: 0 for k in self.pub}
        self.messages = 0
        self._link_state = "waiting"
        self.create_timer(p.poll_period_s, self._poll)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p.diagnostics_period_s, self._on_diagnostics, clock=steady)
        if p.send_heartbeat:
            self.create_timer(1.0, self._send_heartbeat, clock=steady)
        self.get_logger().info(f"listening on {p.url}; publishing fix, velocity, imu, altitude, pressure")

    # ------------------------------------------------------------------------ input
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _poll(self) -> None:
        for _ in range(1000):  # bounded: a flood cannot starve the executor
            try:
                msg = self.conn.recv_match(blocking=False)
            except (OSError, ValueError) as exc:
                self.mapper.counts["read error"] += 1
                self.mapper.last_error = str(exc)
                return
            if msg is None:
                return
            self.handle_message(msg, self._now())

    def handle_message(self, msg, host_s: float) -> None:
        """Map one pymavlink message received at ``host_s`` [s] and publish its samples."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.mapper.counts["bad data"] += 1
            return
        self.messages += 1
        if kind == "HEARTBEAT" and self.mapper.accepts(msg):
            self.link.heartbeat(time.monotonic())
            self._report_link()
        for sample in self.mapper.map(msg, host_s):
            self._publish(sample)

    def _publish(self, s) -> None:
        t = self.types
        if isinstance(s, FixSample):
            key, msg = "fix", messages.fix_to_msg(s, t, frame_id=self.p.fix_frame_id)
        elif isinstance(s, VelocitySample):
            key = "velocity"
            msg = messages.velocity_to_msg(s, t, frame="enu", frame_id=self.p.velocity_frame_id)
        elif isinstance(s, AltitudeSample):
            key, msg = "altitude", messages.altitude_to_msg(s, t, frame_id=self.p.altitude_frame_id)
        elif isinstance(s, AttitudeImuSample):
            key, msg = "imu", self._imu_msg(s)
        elif isinstance(s, PressureSample):
            key = "pressure"
            msg = FluidPressure(header=self._header(s.stamp, self.p.altitude_frame_id),
                                fluid_pressure=float(s.pressure_pa), variance=float(s.var_pa2 or 0.0))
        else:
            return
        self.pub[key].publish(msg)
        self.published[key] += 1

    def _header(self, stamp: float, frame_id: str) -> Header:
        sec, nanosec = messages.sec_to_sec_nanosec(stamp)
        return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame_id)

    def _imu_msg(self, s: AttitudeImuSample) -> Imu:
        """REP 103 Imu: FLU body orientation in ENU, specific force and body rates in FLU."""
        x, y, z, w = matrix_to_quaternion(ned_frd_to_enu_flu(s.r_ned_frd))
        f, omega = frd_to_flu(s.f_frd), frd_to_flu(s.omega_frd)
        msg = Imu(header=self._header(s.stamp, self.p.imu_frame_id))
        msg.orientation = Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))
        msg.angular_velocity = Vector3(x=float(omega[0]), y=float(omega[1]), z=float(omega[2]))
        msg.linear_acceleration = Vector3(x=float(f[0]), y=float(f[1]), z=float(f[2]))
        unknown = np.zeros(9)  # covariance unknown (all zero, REP 145 style), values present
        msg.orientation_covariance = unknown
        msg.angular_velocity_covariance = unknown
        msg.linear_acceleration_covariance = unknown
        return msg

    # ------------------------------------------------------------------- link state
    def _report_link(self) -> None:
        state = self.link.state(time.monotonic())
        if state != self._link_state:
            log = self.get_logger()
            if state == "ok" and self._link_state == "lost":
                log.info(f"MAVLink link recovered (system {self.mapper.system_id})")
            elif state == "ok":
                log.info(f"MAVLink vehicle heard: system {self.mapper.system_id}")
            elif state == "lost":
                log.warning(f"MAVLink link lost: no HEARTBEAT for {self.link.timeout_s:g} s")
            self._link_state = state

    def _send_heartbeat(self) -> None:
        from pymavlink import mavutil

        try:
            mav = mavutil.mavlink
            self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                         mav.MAV_STATE_ACTIVE)
        except OSError as exc:  # no peer yet on udpin, a closed serial port ...
            self.mapper.counts["write error"] += 1
            self.mapper.last_error = str(exc)

    def _on_diagnostics(self) -> None:
        self._report_link()
        state = self._link_state
        levels = {"ok": DiagnosticStatus.OK, "waiting": DiagnosticStatus.WARN, "lost": DiagnosticStatus.ERROR}
        level = levels[state]
        message = {"ok": "link ok", "waiting": "waiting for a vehicle HEARTBEAT",
                   "lost": f"link lost: no HEARTBEAT for {self.link.timeout_s:g} s"}[state]
        age = time.monotonic() - self.link.last_heartbeat if self.link.last_heartbeat is not None else None
        offset = self.clock_map.offset
        values = {
            "url": self.p.url,
            "link": state,
            "system_id": str(self.mapper.system_id),
            "heartbeat_age_s": "never" if age is None else f"{age:.2f}",
            "link_losses": str(self.link.losses),
            "link_recoveries": str(self.link.recoveries),
            "messages": str(self.messages),
            "clock_offset_s": "unset" if offset is None else f"{offset:.6f}",
            "clock_resyncs": str(self.clock_map.resyncs),
            "clock_wraps": str(self.clock_map.wraps),
        }
        values.update({f"published_{k}": str(v) for k, v in self.published.items()})
        values.update({f"count_{k}": str(v) for k, v in sorted(self.mapper.counts.items())})
        if self.mapper.last_error:
            values["last_error"] = self.mapper.last_error
        status = DiagnosticStatus(level=level, name=f"{self.get_name()}: MAVLink link", message=message,
                                  hardware_id=self.p.url,
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(array)

    def destroy_node(self):
        try:
            self.conn.close()
        except OSError:
            pass
        return super().destroy_node()


def _connect(url: str, baud: int):
    """Open the pymavlink connection; ``ValueError`` with one line on failure."""
    from pymavlink import mavutil

    try:
        return mavutil.mavlink_connection(url, baud=int(baud), source_system=255, source_component=190,
                                          autoreconnect=True)
    except ModuleNotFoundError as exc:
        raise ValueError(f"cannot open MAVLink connection {url!r}: it needs the Python module "
                         f"'{exc.name}' (serial links: pip install pyserial)") from None
    except Exception as exc:  # pymavlink raises OSError, SerialException, ValueError, ...
        raise ValueError(f"cannot open MAVLink connection {url!r}: {' '.join(str(exc).split())}") from None


def _parser() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(
        prog="mavlink_bridge",
        description="shepf_ros MAVLink bridge: autopilot telemetry (GPS_RAW_INT, GLOBAL_POSITION_INT, "
                    "ATTITUDE, SCALED_IMU/HIGHRES_IMU, VFR_HUD/ALTITUDE, SCALED_PRESSURE) to the "
                    "estimator's fix, velocity, imu, altitude and pressure topics.",
        epilog="ROS arguments follow --ros-args, e.g.\n"
               "  mavlink_bridge --ros-args -p url:=udpin:0.0.0.0:14550   # SITL / telemetry radio via GCS\n"
               "  mavlink_bridge --ros-args -p url:=/dev/ttyACM0 -p baud:=115200\n"
               "Parameters: ros2 param describe /mavlink_bridge <name>.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def main(argv: list[str] | None = None) -> int:
    """Run the bridge until SIGINT / SIGTERM / shutdown (exit 0); a bad parameter or URL exits 2."""
    return run_node(NODE_NAME, MavlinkBridgeNode, _parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
