"""ROS 2 MAVLink bridge: an autopilot's telemetry (pymavlink) -> the estimator's input topics.

``ros2 run shepf_ros mavlink_bridge --ros-args -p url:=udpin:0.0.0.0:14550`` (any pymavlink
connection string: ``udpin:``, ``udpout:``, ``tcp:``, a serial device ``/dev/ttyACM0`` with
``baud``, or a ``.tlog`` file). The mapping is :class:`shepf_ros.io.mavlink.mapper.MavlinkMapper` (the
one ``shepf-replay`` uses for ``.tlog``); this node only publishes its samples.

Publications (relative names, sensor-data QoS, REP 103 / 145; built by
:mod:`shepf_ros.io.mavlink.topics`, which the ``.tlog`` replay uses too):
  ``fix`` sensor_msgs/NavSatFix (GPS_RAW_INT: status from fix_type, covariance from h_acc/v_acc
  or HDOP/VDOP x ``uere_m``), ``velocity`` geometry_msgs/TwistStamped (ENU axes; by
  ``velocity_source``: GPS_RAW_INT vel/cog and the GPS climb rate, or GLOBAL_POSITION_INT),
  ``imu`` sensor_msgs/Imu (ATTITUDE or ATTITUDE_QUATERNION + SCALED_IMU / HIGHRES_IMU: FLU body
  orientation in ENU, specific force and rates in FLU), ``altitude`` geometry_msgs/PointStamped
  (z = altitude MSL [m]; by ``altitude_message``: ALTITUDE.altitude_amsl or
  GLOBAL_POSITION_INT.alt, VFR_HUD.alt only where it is known to be MSL), ``pressure``
  sensor_msgs/FluidPressure (SCALED_PRESSURE, [Pa]), ``/diagnostics`` (link state from
  HEARTBEAT, message counts, refusals, clock re-syncs) every ``diagnostics_period_s``.
Stamps: one time base, the autopilot's boot time mapped to this node's clock; epoch stamps and
unstamped messages (VFR_HUD) are put on it (:class:`~shepf_ros.io.mavlink.clock.BootClock`).
The parameters are :class:`~shepf_ros.estimation.params.BridgeParams`. The default topic names
match the estimator's, so both nodes in one namespace connect.
"""
from __future__ import annotations

import argparse
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from ..estimation.params import BRIDGE_NODE_NAME, BRIDGE_SETTINGS, BridgeParams
from ..io import messages
from ..io.mavlink import topics
from ..io.mavlink.link import LinkMonitor
from ..io.mavlink.mapper import MavlinkMapper
from ..io.roles import ROLES, message_class
from . import parameters
from .lifecycle import run_node
from .qos import sensor_qos

NODE_NAME = BRIDGE_NODE_NAME
SETTINGS = BRIDGE_SETTINGS
ROUTINE_REFUSALS = ("no fix", "no attitude", "GPS climb rate not ready", "other system")


class MavlinkBridgeNode(Node):
    """The bridge node; ``ValueError`` from the constructor means a bad parameter or URL."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.params = BridgeParams.from_dict(parameters.declare(self, SETTINGS))
        p = self.p = self.params
        self.mapper = MavlinkMapper.from_params(p)
        self.clock_map = self.mapper.clock
        self.link = LinkMonitor(p.heartbeat_timeout_s)
        self.types = messages.MessageTypes.ros()
        self.conn = _connect(p.url, p.baud)
        qos = sensor_qos(p.qos_depth)
        self.pub = {name: self.create_publisher(message_class(role.msgtype), name, qos)
                    for name, role in ROLES.items()}  # the estimator node's inputs
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.published = {k: 0 for k in self.pub}
        self.messages = 0
        self._link_state = "waiting"
        self.create_timer(p.poll_period_s, self._poll)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p.diagnostics_period_s, self._on_diagnostics, clock=steady)
        if p.send_heartbeat:
            self.create_timer(1.0, self._send_heartbeat, clock=steady)
        self._warned: set[str] = set()
        self.get_logger().info(f"listening on {p.url}; publishing fix, velocity ({p.velocity_source}), imu, "
                               f"altitude ({p.altitude_message}), pressure")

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
        if len(self.mapper.refused) > len(self._warned):
            self._warn_refusals()

    def _warn_refusals(self) -> None:
        """One WARN for each new reason of refusal that is not routine (start-up, no fix)."""
        for reason in self.mapper.refused:
            if reason not in self._warned:
                self._warned.add(reason)
                if reason not in ROUTINE_REFUSALS:
                    why = self.mapper.why.get(reason)
                    tail = f": {why}" if why else ""
                    self.get_logger().warning(f"MAVLink messages refused ({reason}){tail}")

    def _publish(self, sample) -> None:
        built = topics.to_message(sample, self.types, self.p)
        if built is None:
            return
        key, msg = built
        self.pub[key].publish(msg)
        self.published[key] += 1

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
        values.update({f"refused_{k}": str(v) for k, v in sorted(self.mapper.refused.items())})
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
