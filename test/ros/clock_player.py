"""A separate process playing a simulated base turn as ``ros2 bag play --clock -r SPEED``
would: /clock every ``--clock-period`` wall seconds and the sensor topics (sensor-data QoS)
when the clock passes each message's recorded arrival (stamp + up to ``--delay`` s, as GNSS
fixes arrive 0.1-0.3 s after their stamp). It starts once every topic has a subscriber, and
prints the messages sent by topic as one JSON line when done.

    python clock_player.py --speed 10 --duration-scale 0.15
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import rclpy  # noqa: E402
from ros_msgs import Peer, flight_messages, wait_for  # noqa: E402

from shepf_ros.sim.simulator import SimConfig, simulate_flight  # noqa: E402

T0 = 1000.0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--speed", type=float, default=10.0)
    ap.add_argument("--duration-scale", type=float, default=0.15)
    ap.add_argument("--delay", type=float, default=0.3, help="recorded arrival delay, U(0, delay) [s]")
    ap.add_argument("--clock-period", type=float, default=0.01, help="wall seconds between /clock messages")
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args()
    flight = simulate_flight(SimConfig().scaled(args.duration_scale), seed=args.seed)
    rclpy.init()
    peer = Peer(rclpy.get_default_context(), name="clock_player")
    messages = flight_messages(flight, T0, peer, seed=args.seed, delay_s=args.delay, late_fraction=0.0)
    wait_for(lambda: all(p.get_subscription_count() > 0 for p in (*[peer.pubs[t] for t in
                                                                    ("fix", "velocity", "imu", "altitude")],
                                                                   peer.clock_pub)), 60.0, "subscribers")
    sent: Counter = Counter()
    sim0 = messages[0][0] - 1.0
    t_end = messages[-1][0] + 2.0
    wall0 = time.monotonic()
    i = 0
    while True:
        sim = sim0 + (time.monotonic() - wall0) * args.speed
        if sim > t_end:
            break
        peer.publish_clock(sim)
        while i < len(messages) and messages[i][0] <= sim:
            peer.publish(messages[i][1], messages[i][2])
            sent[messages[i][1]] += 1
            i += 1
        time.sleep(args.clock_period)  # the player's pace, not a synchronisation
    print(json.dumps({"sent": dict(sent), "t_end": t_end}), flush=True)
    peer.destroy()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
