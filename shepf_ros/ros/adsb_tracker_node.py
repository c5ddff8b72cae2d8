"""ROS 2 ADS-B tracker: a 1090 MHz receiver's frames in, one refined track per aircraft out.

``ros2 run shepf_ros adsb_tracker --ros-args -p source:=localhost:30005`` (Beast), or
``source:=host:30002`` (AVR), or a recording (``.jsonl[.gz]``, ``.avr``, ``.bin``, replayed at
``rate``). A thin shell around :class:`shepf_ros.io.adsb.tracker.AdsbTracker` (the engine of
``shepf-adsb``) and its live loop (:class:`~shepf_ros.io.adsb.live.LiveFeed`: a reader thread
takes frames from the source; a steady-clock timer every ``publish_period_s`` feeds them to the
tracker, advances every track to the newest reception time carried on by the wall clock, and
this node publishes the new estimates).

Publications, per aircraft (``icao_`` + the 24-bit address in hex: a ROS name token cannot
start with a digit, and most addresses do): ``/adsb/icao_<icao24>/pose``
geometry_msgs/PoseWithCovarianceStamped in ``frame_id`` (``map_ned``: NED at the receiver,
x, y, z = n, e, d [m]; orientation = track azimuth psi about down), ``/adsb/icao_<icao24>/
mode_probabilities`` std_msgs/Float64MultiArray (model-file order, names in the label); and
``/adsb/tracks`` visualization_msgs/MarkerArray (one text marker per aircraft, its callsign,
at its position; DELETE when it is dropped) and ``/diagnostics`` every ``tracks_period_s``
(aircraft tracked, frames/s, decode failures, rejected positions, frame -> pose latency). The
parameters are :class:`~shepf_ros.io.adsb.params.AdsbParams` (``config/adsb_tracker.yaml``).
"""
from __future__ import annotations

import argparse
import sys
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseWithCovarianceStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from ..core.estimators import warm_up
from ..io import messages
from ..io.adsb.live import LiveFeed
from ..io.adsb.params import NODE_NAME, SETTINGS, AdsbParams
from ..io.adsb.sources import open_source
from ..io.adsb.tracker import AdsbTracker
from . import parameters
from .lifecycle import run_node

MARKER_SCALE_M = 500.0  # text height of the /adsb/tracks markers [m]


class AdsbTrackerNode(Node):
    """The tracker node; ``ValueError`` from the constructor means a bad parameter or source."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.params = p = AdsbParams.from_dict(parameters.declare(self, SETTINGS))
        self.tracker = AdsbTracker(p)
        warm_up()  # the first aircraft's start must not pay the filters' first-call cost
        self._stop = threading.Event()
        self.source = open_source(p.source, log=self.get_logger().warning, stop=self._stop,
                                  clock_resync_s=p.clock_resync_s, backoff_max_s=p.reconnect_max_s)
        self._types = messages.MessageTypes.ros()
        self.feed = LiveFeed(self.tracker, self.source, p.rate, self.get_logger().error, self._stop)
        self._pubs: dict[str, tuple] = {}
        self._latest: dict[str, object] = {}  # icao -> TrackEstimate
        self._gone: list[str] = []
        self.published = 0
        self._rate_window = (time.monotonic(), 0)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.pub_tracks = self.create_publisher(MarkerArray, "/adsb/tracks", 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p.publish_period_s, self._on_cycle, clock=steady)
        self.create_timer(p.tracks_period_s, self._on_tracks, clock=steady)
        self.feed.start()
        self.get_logger().info(f"reading {self.source.description}; publishing /adsb/icao_<icao24>/pose "
                               f"in {p.frame_id}")

    def _on_set_parameters(self, params) -> SetParametersResult:
        """No parameter changes at run time (a new receiver position would be a new frame for
        every track): restart the node with the new value."""
        names = ", ".join(p.name for p in params)
        return SetParametersResult(successful=False, reason=f"{names}: fixed at start-up; restart the node")

    def _on_cycle(self) -> None:
        for item in self.feed.cycle(self.params.publish_period_s):
            self._publish(item)
        for track in self.tracker.ended:
            self._drop(track.icao24)
        self.tracker.ended.clear()

    # ----------------------------------------------------------------------- output
    def _aircraft_pubs(self, icao: str) -> tuple:
        pubs = self._pubs.get(icao)
        if pubs is None:
            base = f"/adsb/icao_{icao}"
            pubs = self._pubs[icao] = (
                self.create_publisher(PoseWithCovarianceStamped, f"{base}/pose", 10),
                self.create_publisher(Float64MultiArray, f"{base}/mode_probabilities", 10))
        return pubs

    def _publish(self, item) -> None:
        est = item.estimate
        pose_pub, probs_pub = self._aircraft_pubs(item.icao24)
        pose_pub.publish(messages.pose_msg(est, self._types, self.params.frame_id))
        probs_pub.publish(messages.mode_probabilities_msg(est, self._types))
        self.published += 1
        self._latest[item.icao24] = item
        self.feed.delivered(item)

    def _drop(self, icao: str) -> None:
        for pub in self._pubs.pop(icao, ()):
            self.destroy_publisher(pub)
        self._latest.pop(icao, None)
        self._gone.append(icao)

    def _on_tracks(self) -> None:
        markers = MarkerArray()
        stamp = self.get_clock().now().to_msg()
        for icao, item in self._latest.items():
            m = Marker(ns="adsb", id=int(icao, 16), type=Marker.TEXT_VIEW_FACING, action=Marker.ADD,
                       text=item.callsign or icao)
            m.header.frame_id, m.header.stamp = self.params.frame_id, stamp
            x = item.estimate.x
            m.pose.position.x, m.pose.position.y, m.pose.position.z = float(x[0]), float(x[1]), float(x[2])
            m.pose.orientation.w = 1.0
            m.scale.z = MARKER_SCALE_M
            m.color.r, m.color.g, m.color.b, m.color.a = 1.0, 0.8, 0.1, 1.0
            markers.markers.append(m)
        for icao in self._gone:
            m = Marker(ns="adsb", id=int(icao, 16), action=Marker.DELETE)
            m.header.frame_id, m.header.stamp = self.params.frame_id, stamp
            markers.markers.append(m)
        self._gone.clear()
        self.pub_tracks.publish(markers)
        self._on_diagnostics()

    def _on_diagnostics(self) -> None:
        st = self.tracker.receiver.stats
        now = time.monotonic()
        t0, frames0 = self._rate_window
        rate = (st["frames"] - frames0) / max(now - t0, 1e-9)
        self._rate_window = (now, st["frames"])
        lat = np.asarray(self.feed.latencies, dtype=float)
        level, message = DiagnosticStatus.OK, "tracking"
        if self.feed.source_error:
            level, message = DiagnosticStatus.ERROR, self.feed.source_error
        elif not self.tracker.tracks:
            level, message = DiagnosticStatus.WARN, "no aircraft tracked"
        values = {
            "source": self.source.description,
            "aircraft_tracked": str(len(self.tracker.tracks)),
            "frames_per_s": f"{rate:.1f}",
            "frames": str(st["frames"]),
            "decode_failures": str(st["decode_failures"]),
            "corrupt_messages": str(self.source.corrupt),
            "positions": str(st["positions"]),
            "positions_rejected": str(st["positions_rejected"]),
            "positions_unresolved": str(st["positions_unresolved"]),
            "estimates_published": str(self.published),
            "tracks_started": str(self.tracker.stats["tracks_started"]),
            "tracks_dropped": str(self.tracker.stats["tracks_dropped"]),
            "latency_median_ms": f"{1e3 * np.median(lat):.1f}" if lat.size else "none",
            "latency_p99_ms": f"{1e3 * np.percentile(lat, 99):.1f}" if lat.size else "none",
            "inbox": str(len(self.feed.inbox)),
        }
        status = DiagnosticStatus(level=level, name=f"{self.get_name()}: ADS-B tracks", message=message,
                                  hardware_id=self.source.description,
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(array)

    def destroy_node(self):
        self.feed.close()
        return super().destroy_node()


def _parser() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(
        prog=NODE_NAME,
        description="shepf_ros ADS-B tracker: Mode S frames of a 1090 MHz receiver (Beast, AVR) or a "
                    "recording -> one refined track per aircraft (/adsb/icao_<icao24>/pose, "
                    "mode_probabilities, /adsb/tracks, /diagnostics).",
        epilog="ROS arguments follow --ros-args, e.g.\n"
               "  adsb_tracker --ros-args -p source:=localhost:30005 -p receiver:=[49.01,2.55,120.0]\n"
               "  adsb_tracker --ros-args --params-file config/adsb_tracker.yaml\n"
               "Parameters: ros2 param describe /adsb_tracker <name>.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def main(argv: list[str] | None = None) -> int:
    """Run the tracker until SIGINT / SIGTERM / shutdown (exit 0); a bad parameter or source exits 2."""
    return run_node(NODE_NAME, AdsbTrackerNode, _parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
