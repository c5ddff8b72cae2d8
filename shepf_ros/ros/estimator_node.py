"""ROS 2 estimator node: asynchronous sensor topics in, NED pose and flight-mode probabilities out.

A thin shell around :class:`shepf_ros.estimation.pipeline.EstimationPipeline` (the same buffer and
scheduler the offline replay uses, so both give identical estimates for the same messages).

Subscriptions (relative names, remappable; best-effort sensor-data QoS):
  ``fix`` sensor_msgs/NavSatFix, ``altitude`` geometry_msgs/PointStamped (z = altitude MSL [m])
  or ``pressure`` sensor_msgs/FluidPressure (by ``altitude_source``), ``imu`` sensor_msgs/Imu,
  ``velocity`` geometry_msgs/TwistStamped (ground velocity, ENU by default as MAVROS).
Publications:
  ``pose`` geometry_msgs/PoseWithCovarianceStamped in ``frame_id`` (default ``map_ned``:
  x, y, z = north, east, down [m] at the datum; orientation = yaw psi about down),
  ``mode_probabilities`` std_msgs/Float64MultiArray (model-file order; the mode names,
  comma-separated, in ``layout.dim[0].label``), ``mode`` std_msgs/String (MAP mode),
  ``odometry`` nav_msgs/Odometry (twist in the track-aligned ``child_frame_id``),
  ``/diagnostics`` diagnostic_msgs/DiagnosticArray every ``diagnostics_period_s`` (steady clock);
  with ``smoothing_lag_s`` > 0 also ``smoothed_pose`` (PoseWithCovarianceStamped, ``frame_id``)
  and ``smoothed_mode_probabilities``: each estimate again, ``smoothing_lag_s`` later, smoothed
  with the data of that window (``core.smoother.FixedLagSmoother``; stamped with the estimate's
  time). The filter then records its steps (the numpy time update, slower than the compiled one)
  and every tick runs a backward pass over the window.
Service ``~/reset`` (std_srvs/Trigger). Setting ``datum`` at run time re-anchors and restarts.
The tick timer runs on the node clock, so ``use_sim_time`` (``ros2 bag play --clock``) works;
under sim time a sample also gets ``latency_s`` of wall-clock time to arrive
(``ros/wall_horizon.py``), so fast playback on a busy machine drops none as late.

MAVROS: ``--ros-args -r fix:=/mavros/global_position/raw/fix
-r velocity:=/mavros/global_position/raw/gps_vel -r imu:=/mavros/imu/data``.
"""
from __future__ import annotations

import argparse
import functools
import math
import sys
import threading
import time
from collections import Counter, deque
from dataclasses import replace

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from ..core.estimators import make_recording_estimator, warm_up
from ..core.smoother import FixedLagSmoother
from ..estimation.params import NODE_NAME, SETTINGS, EstimatorParams
from ..estimation.pipeline import EstimationPipeline
from ..estimation.samples import KINDS
from ..io import convert, messages
from ..io.roles import ROLES, InputRole, message_class
from . import parameters
from .lifecycle import run_node
from .qos import sensor_qos
from .wall_horizon import WallClockHorizon

HARDWARE_ID = "shepf_ros"


class EstimatorNode(Node):
    """The estimator node; ``ValueError`` from the constructor means a bad parameter or model file."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.params = self._declare_parameters()
        p = self.params
        lagged = p.smoothing_lag_s > 0
        factory = make_recording_estimator if lagged else None
        self.pipeline = EstimationPipeline(self.params, estimator_factory=factory)
        # First-call costs (numba dispatch, numpy / scipy set-up) now, not in the tick that
        # starts the filter (the estimator is built there, at the first usable fix).
        warm_up()
        self._lagged = self._new_lagged() if lagged else None
        qos = sensor_qos(p.qos_depth)
        # Inputs have their own callback group: with a multi-threaded executor (the console
        # script) messages are taken, converted and queued in the inbox while a tick runs; the
        # tick pushes the inbox into the pipeline before it moves the horizon, so a long tick
        # cannot make a sample that had arrived late.
        self._inbox: deque = deque()  # (kind, what, payload, clock at arrival)
        inputs = MutuallyExclusiveCallbackGroup()
        for role in ROLES.values():  # every input the parameters use, on its default topic name
            if role.used(p):
                self.create_subscription(message_class(role.msgtype), role.name,
                                         functools.partial(self._push, role), qos, callback_group=inputs)
        self._types = messages.MessageTypes.ros()
        self.pub_pose = self.create_publisher(PoseWithCovarianceStamped, "pose", 10)
        self.pub_probs = self.create_publisher(Float64MultiArray, "mode_probabilities", 10)
        self.pub_mode = self.create_publisher(String, "mode", 10)
        self.pub_odom = self.create_publisher(Odometry, "odometry", 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        if self._lagged is not None:
            self.pub_smoothed_pose = self.create_publisher(PoseWithCovarianceStamped, "smoothed_pose", 10)
            self.pub_smoothed_probs = self.create_publisher(Float64MultiArray, "smoothed_mode_probabilities",
                                                            10)
        self._published_smoothed = 0
        # Ticks, ~/reset and diagnostics: one group (serialised); /clock (rclpy's TimeSource) and
        # the parameter services stay in the default group, so the clock keeps up during a
        # long tick; a run-time datum takes the lock the tick holds.
        work = MutuallyExclusiveCallbackGroup()
        self._lock = threading.Lock()
        self.create_service(Trigger, "~/reset", self._on_reset, callback_group=work)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._period = 1.0 / p.rate_hz
        self.create_timer(self._period, self._on_tick, callback_group=work)  # node clock (sim time or not)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # under sim time the wall-clock wait (wall_horizon.py) ends also while /clock is paused
        self.create_timer(self._period, self._on_wall_tick, clock=steady, callback_group=work)
        self.create_timer(p.diagnostics_period_s, self._on_diagnostics, clock=steady, callback_group=work)
        self._warned: set[str] = set()
        self.received: Counter = Counter()  # messages received, by input
        self._published = 0
        self._ticks = 0
        self._overruns = 0
        self._tick_ms_last = 0.0
        self._tick_ms_max = 0.0
        self._rate_window = (time.monotonic(), Counter())
        self._was_initialized = False
        self._restarts_logged: Counter = Counter()  # filter restarts already logged, by reason
        self._wall_horizon = WallClockHorizon(p.latency_s)
        self.get_logger().info(
            f"{p.method} ({p.particles} particles) at {p.rate_hz:g} Hz, latency {p.latency_s:g} s, "
            f"datum {self._datum_text()}; waiting for a valid fix and velocity: "
            "nothing is published until then")

    # ----------------------------------------------------------------- parameters
    def _declare_parameters(self) -> EstimatorParams:
        values = parameters.declare(self, SETTINGS)
        self.add_pre_set_parameters_callback(lambda params: parameters.typed(SETTINGS, params))
        return EstimatorParams.from_dict(values)

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Run time: only ``datum`` is writable (re-anchors and restarts the filter)."""
        with self._lock:
            return self._set_parameters(params)

    def _set_parameters(self, params) -> SetParametersResult:
        for param in params:
            if param.name != "datum":
                continue
            try:
                candidate = replace(self.params, datum=parameters.to_setting(SETTINGS["datum"], param.value))
                candidate.validate()
                self.pipeline.set_datum(candidate.datum)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            if self._lagged is not None:  # the window's estimates are in the old datum's frame: dropped
                self._lagged = self._new_lagged()
            self.params = candidate
            self._restarts_logged = Counter(self.pipeline.restarts)  # logged here, not as a WARN
            self._was_initialized = False
            self.get_logger().info(f"datum set to {self._datum_text()}: filter restarted")
        return SetParametersResult(successful=True)

    def _datum_text(self) -> str:
        d = self.pipeline.datum
        if d is None:
            return "unset (first valid fix)"
        return f"[{d.lat_deg:.7f}, {d.lon_deg:.7f}, {d.h_m:.2f}]"

    # ---------------------------------------------------------------------- inputs
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _push(self, role: InputRole, msg) -> None:
        """A subscription callback (inputs group): convert and queue; the tick pushes."""
        what = role.name
        self.received[what] += 1
        try:
            self._inbox.append(("sample", what, role.to_sample(msg, self.params), self._now()))
        except convert.ConversionError as exc:
            self._inbox.append(("rejected", what, exc, None))

    def _drain_inbox(self) -> None:
        """Into the pipeline, in arrival order, everything the subscriptions queued."""
        while self._inbox:
            kind, what, payload, now = self._inbox.popleft()
            if kind == "rejected":
                self._note_rejection(self.pipeline.reject(payload.reason), what, str(payload))
                continue
            reason = self.pipeline.push(payload, now=now)
            if reason is not None:
                self._note_rejection(reason, what, None)

    def _note_rejection(self, reason: str, what: str, detail: str | None) -> None:
        if reason not in self._warned:  # once per reason; all are counted in /diagnostics
            self._warned.add(reason)
            extra = f" ({detail})" if detail else ""
            self.get_logger().warning(
                f"{what} rejected: {reason}{extra}; further ones are counted in /diagnostics")

    def _on_reset(self, request, response):
        self.pipeline.reset(keep_datum=self.params.reset_keeps_datum)
        if self._lagged is not None:
            if self.params.reset_keeps_datum:  # the filter run ended: the rest of its window now
                self._lagged.end_segment()
                self._publish_smoothed()
            else:
                self._lagged = self._new_lagged()
        self._restarts_logged = Counter(self.pipeline.restarts)  # logged below, not as a WARN
        self._was_initialized = False
        response.success = True
        response.message = f"filter restarts at the next valid fix; datum {self._datum_text()}"
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------------------ tick
    def _on_tick(self) -> None:
        with self._lock:
            self._tick()

    def _tick(self) -> None:
        start = time.perf_counter()
        self._drain_inbox()
        now = self._now()
        horizon = None
        if self.get_clock().ros_time_is_active:  # sim time: wait latency_s of wall time too
            wall = time.monotonic()
            self._wall_horizon.observe(wall, now)
            horizon = self._wall_horizon.sim_at(wall)
        estimates = self.pipeline.tick(now, horizon=horizon)
        for est in estimates:
            self._publish(est)
            if self._lagged is not None and est.transition is not None:
                self._lagged.add_estimate(est)
        if self._lagged is not None:
            self._publish_smoothed()
        self._log_restarts()
        if self.pipeline.initialized and not self._was_initialized:
            self.get_logger().info(f"filter started; datum {self._datum_text()}")
        self._was_initialized = self.pipeline.initialized
        if self.pipeline.last_error and "estimator_error" not in self._warned:
            self._warned.add("estimator_error")
            self.get_logger().error(f"estimator error, filter restarted: {self.pipeline.last_error}")
        elapsed = time.perf_counter() - start
        self._ticks += 1
        self._tick_ms_last = 1e3 * elapsed
        self._tick_ms_max = max(self._tick_ms_max, self._tick_ms_last)
        if elapsed > self._period:
            self._overruns += 1

    def _on_wall_tick(self) -> None:
        if self.get_clock().ros_time_is_active:
            self._on_tick()

    def _log_restarts(self) -> None:
        """One WARN with its reason for each filter restart the pipeline made since the last
        tick (a requested one, ~/reset or a new datum, is logged at INFO by its handler)."""
        new = self.pipeline.restarts - self._restarts_logged
        if not new:
            return
        total = sum(self.pipeline.restarts.values())
        last = self.pipeline.last_restart or ""
        lines = [reason for reason, n in sorted(new.items()) for _ in range(n)]
        lines.sort(key=lambda reason: last.startswith(reason))  # the last restart (with its time) last
        for k, reason in enumerate(lines):
            text = last if k == len(lines) - 1 and last.startswith(reason) else reason
            self.get_logger().warning(f"filter restarted: {text}; it starts again at the next valid fix "
                                      f"({total} restarts so far, counted in /diagnostics)")
        self._restarts_logged = Counter(self.pipeline.restarts)

    def _publish(self, est) -> None:
        p = self.params
        msgs = messages.estimate_to_msgs(est, self._types, p.frame_id, p.child_frame_id, p.velocity_sigma_mps)
        self.pub_pose.publish(msgs["pose"])
        self.pub_probs.publish(msgs["mode_probabilities"])
        self.pub_mode.publish(msgs["mode"])
        self.pub_odom.publish(msgs["odometry"])
        self._published += 1

    def _new_lagged(self) -> FixedLagSmoother:
        model = self.pipeline.model
        return FixedLagSmoother(model.layout, model.mode_names, self.params.smoothing_lag_s)

    def _publish_smoothed(self) -> None:
        """The fixed-lag smoother's estimates now due (each estimate once, in time order)."""
        frame = self.params.frame_id
        for s in self._lagged.pop_due():
            self.pub_smoothed_pose.publish(messages.pose_msg(s, self._types, frame))
            self.pub_smoothed_probs.publish(messages.mode_probabilities_msg(s, self._types))
            self._published_smoothed += 1

    # ----------------------------------------------------------------- diagnostics
    def _on_diagnostics(self) -> None:
        pl, p = self.pipeline, self.params
        now_wall = time.monotonic()
        t0, counts0 = self._rate_window
        elapsed = max(now_wall - t0, 1e-9)
        rates = {k: (pl.accepted[k] - counts0[k]) / elapsed for k in KINDS}
        self._rate_window = (now_wall, Counter(pl.accepted))
        fix_age = self._now() - pl.last_fix_stamp()
        level, message = DiagnosticStatus.OK, "running"
        if not pl.initialized:
            level, message = DiagnosticStatus.WARN, "waiting for a valid fix and velocity"
        elif fix_age > p.input_timeout_s:
            level, message = DiagnosticStatus.WARN, f"no fix for {fix_age:.1f} s: prediction only"
        values = {
            "initialized": str(pl.initialized).lower(),
            "method": p.method,
            "particles": str(p.particles),
            "datum": self._datum_text(),
            "frame_id": p.frame_id,
            "estimates_published": str(self._published),
            "smoothed_published": str(self._published_smoothed),
            "buffered_samples": str(pl.buffered),
            "ticks": str(self._ticks),
            "tick_duration_ms": f"{self._tick_ms_last:.3f}",
            "tick_duration_max_ms": f"{self._tick_ms_max:.3f}",
            "tick_overruns": str(self._overruns),
            "fix_age_s": f"{fix_age:.2f}" if math.isfinite(fix_age) else "never",
            "horizon_lag_s": f"{self._now() - pl.horizon:.3f}" if math.isfinite(pl.horizon) else "none",
        }
        values.update({f"rate_{k}_hz": f"{v:.2f}" for k, v in rates.items()})
        values.update({f"received_{k}": str(v) for k, v in sorted(self.received.items())})
        values.update({f"accepted_{k}": str(v) for k, v in sorted(pl.accepted.items())})
        values.update({f"count_{k}": str(v) for k, v in sorted(pl.stats.items())})
        values["restarts"] = str(sum(pl.restarts.values()))
        values.update({f"restarts_{k}": str(v) for k, v in sorted(pl.restarts.items())})
        if pl.last_restart:
            values["last_restart"] = pl.last_restart
        last = pl.last_estimate
        if last is not None:
            diag = last.diagnostics
            if diag.get("n_eff") is not None:
                n_eff = np.atleast_1d(np.asarray(diag["n_eff"], dtype=float))
                values["n_eff"] = ",".join(f"{v:.1f}" for v in n_eff)
            values["downdate_fallbacks"] = str(diag.get("downdate_fallbacks", 0))
            values["map_mode"] = last.map_mode_name
        if pl.last_error:
            values["last_error"] = pl.last_error
        status = DiagnosticStatus(level=level, name=f"{self.get_name()}: estimator", message=message,
                                  hardware_id=HARDWARE_ID,
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(array)


def _parser() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(
        prog="estimator",
        description="shepf_ros estimator node: hybrid ASR-UPF estimate of an aircraft's NED position, "
                    "track azimuth and flight-mode probabilities from fix, altitude/pressure, IMU and "
                    "velocity topics.",
        epilog="ROS arguments follow --ros-args, e.g.\n"
               "  estimator --ros-args --params-file config/estimator.yaml -p use_sim_time:=true\n"
               "MAVROS remapping:\n"
               "  -r fix:=/mavros/global_position/raw/fix -r velocity:=/mavros/global_position/raw/gps_vel\n"
               "  -r imu:=/mavros/imu/data\n"
               "Parameters and defaults: config/estimator.yaml (ros2 param describe /estimator <name>).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def main(argv: list[str] | None = None) -> int:
    """Run the node until SIGINT / SIGTERM / shutdown (exit 0); a bad parameter exits 2 with one line."""
    return run_node("estimator", EstimatorNode, _parser(), argv, threads=3)


if __name__ == "__main__":
    sys.exit(main())
