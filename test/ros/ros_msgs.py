"""Helpers for the node tests: a private rclpy Context, a test node that publishes samples as
ROS messages (sensor-data QoS) and collects the estimator's outputs, and polling waits."""
from __future__ import annotations

import threading
import time
from dataclasses import replace

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, Imu, NavSatFix
from std_msgs.msg import Float64MultiArray, String

from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.samples import AltitudeSample, FixSample, ImuSample, VelocitySample
from shepf_ros.io import convert, messages
from shepf_ros.io.roles import ROLES

TYPES = messages.MessageTypes.ros()
INPUT_TOPICS = {"fix": NavSatFix, "velocity": TwistStamped, "imu": Imu, "altitude": PointStamped,
                "pressure": FluidPressure}


def wait_for(predicate, timeout: float, what: str, poll: float = 0.01) -> None:
    """Poll ``predicate`` until true; AssertionError naming ``what`` after ``timeout`` [s]."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(poll)


class Spinner:
    """Spin nodes of one context in a background thread (one executor per call of add); ``stop``
    destroys them. A node left to the garbage collector takes its logger name's /rosout
    publisher with it when collected, so a later test's node of the same name would log to
    /rosout no more (rcl keys that publisher by the logger name)."""

    def __init__(self, context):
        self.context = context
        self._threads = []
        self._executors = []
        self._nodes = []

    def add(self, node) -> None:
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(node)
        thread = threading.Thread(target=self._spin, args=(executor,), daemon=True)
        thread.start()
        self._nodes.append(node)
        self._executors.append(executor)
        self._threads.append(thread)

    def _spin(self, executor) -> None:
        try:
            executor.spin()
        except Exception:  # context shut down while spinning
            pass

    def stop(self) -> None:
        for executor in self._executors:
            executor.shutdown(timeout_sec=2.0)
        for thread in self._threads:
            thread.join(timeout=5.0)
        for node in self._nodes:
            node.destroy_node()


class Peer:
    """Publishes input messages (and /clock) and records the estimator's outputs."""

    def __init__(self, context, name: str = "test_peer", imu_frame: str = "enu", velocity_frame: str = "enu"):
        self.node = rclpy.create_node(name, context=context)
        self.imu_frame, self.velocity_frame = imu_frame, velocity_frame
        self.pubs = {k: self.node.create_publisher(t, k, qos_profile_sensor_data)
                     for k, t in INPUT_TOPICS.items()}
        self.clock_pub = self.node.create_publisher(Clock, "/clock", 10)
        self.lock = threading.Lock()
        self.poses: list = []
        self.probs: list = []
        self.modes: list = []
        self.odoms: list = []
        self.diags: list = []
        self.smoothed_poses: list = []
        self.smoothed_probs: list = []
        out_qos = QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE)
        for topic, msg_type, store in (("pose", PoseWithCovarianceStamped, self.poses),
                                       ("mode_probabilities", Float64MultiArray, self.probs),
                                       ("mode", String, self.modes), ("odometry", Odometry, self.odoms),
                                       ("/diagnostics", DiagnosticArray, self.diags),
                                       ("smoothed_pose", PoseWithCovarianceStamped, self.smoothed_poses),
                                       ("smoothed_mode_probabilities", Float64MultiArray,
                                        self.smoothed_probs)):
            self.node.create_subscription(msg_type, topic, self._recorder(store), out_qos)

    def _recorder(self, store):
        def record(msg):
            with self.lock:
                store.append(msg)
        return record

    def wait_for_estimator(self, timeout: float = 20.0,
                           topics=("fix", "velocity", "imu", "altitude")) -> None:
        """Discovery: every input publisher matched and the pose publisher seen."""
        wait_for(lambda: all(self.pubs[t].get_subscription_count() > 0 for t in topics)
                 and self.node.count_publishers("pose") > 0, timeout, "the estimator's topics")

    def publish_clock(self, t: float) -> None:
        sec, nanosec = messages.sec_to_sec_nanosec(t)
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = sec, nanosec
        self.clock_pub.publish(msg)

    def message(self, sample, rpy=None):
        """(topic, message) of a sample; IMU samples need the attitude ``rpy`` (local NED)."""
        if isinstance(sample, FixSample):
            return "fix", messages.fix_to_msg(sample, TYPES)
        if isinstance(sample, VelocitySample):
            return "velocity", messages.velocity_to_msg(sample, TYPES, frame=self.velocity_frame)
        if isinstance(sample, AltitudeSample):
            return "altitude", messages.altitude_to_msg(sample, TYPES)
        if isinstance(sample, ImuSample):
            return "imu", messages.imu_to_msg(sample, (0.0, 0.0, 0.0) if rpy is None else rpy, TYPES,
                                             frame=self.imu_frame)
        raise TypeError(type(sample))

    def publish(self, topic: str, msg) -> None:
        self.pubs[topic].publish(msg)

    def destroy(self) -> None:
        self.node.destroy_node()


def flight_messages(flight, t0: float, peer: Peer, seed: int = 0, delay_s: float = 0.15,
                    late_fraction: float = 0.1, late_s: float = 0.6):
    """The flight's samples shifted by ``t0`` [s], as (arrival time, topic, message), sorted by
    arrival: each message arrives ``U(0, delay_s)`` after its stamp, a ``late_fraction`` of them
    another ``U(0, late_s)`` later (so stamps arrive out of order). IMU messages carry the
    simulated attitude at their stamp."""
    rng = np.random.default_rng(seed)
    out = []
    for s in flight.samples():
        rpy = None
        if isinstance(s, ImuSample):
            k = int(np.clip(np.searchsorted(flight.t, s.stamp), 0, len(flight.t) - 1))
            rpy = flight.attitude_rpy[k]
        shifted = replace(s, stamp=s.stamp + t0)
        arrival = shifted.stamp + rng.uniform(0.0, delay_s)
        if rng.random() < late_fraction:
            arrival += rng.uniform(0.0, late_s)
        topic, msg = peer.message(shifted, rpy)
        out.append((arrival, topic, msg))
    out.sort(key=lambda item: item[0])
    return out


def samples_from_messages(messages, imu_frame: str = "enu", velocity_frame: str = "enu"):
    """What the node makes of the messages: its input roles' converters, for the offline run."""
    params = replace(EstimatorParams(), imu_frame=imu_frame, velocity_frame=velocity_frame)
    return [ROLES[topic].to_sample(msg, params) for _, topic, msg in messages]


def play(peer: Peer, messages, speed: float, clock_step_s: float = 0.05, t_end: float | None = None,
         received=None) -> None:
    """Publish ``messages`` (arrival, topic, msg) against a simulated /clock running up to
    ``speed`` times faster than the wall clock; the clock goes on to ``t_end`` after the last
    message. With ``received`` (a callable: messages the estimator got so far) the clock only
    advances once the estimator has every message published so far, so that a busy test
    machine cannot make messages late (their stamps and arrival order are unchanged)."""
    t_start = messages[0][0] - 0.5
    t_end = messages[-1][0] if t_end is None else t_end
    wall0 = time.monotonic()
    i = 0
    sim = t_start
    while sim <= t_end:
        if received is not None:
            wait_for(lambda n=i: received() >= n, 30.0, f"the estimator to receive {i} messages", poll=0.001)
        peer.publish_clock(sim)
        while i < len(messages) and messages[i][0] <= sim:
            peer.publish(messages[i][1], messages[i][2])
            i += 1
        sim += clock_step_s
        delay = wall0 + (sim - t_start) / speed - time.monotonic()
        if delay > 0:
            time.sleep(delay)  # pacing of the simulated clock, not a synchronisation


def diag_values(array) -> dict:
    """{key: value} of the estimator's status in a DiagnosticArray."""
    return {kv.key: kv.value for kv in array.status[0].values}


def pose_row(msg) -> np.ndarray:
    """(t, n, e, d, qz, qw) of a PoseWithCovarianceStamped."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return np.array([convert.stamp_to_sec(msg.header.stamp), p.x, p.y, p.z, q.z, q.w])
