"""Running a node as a console script: argument check, init, spin, clean exit (rclpy 7.1)."""
from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args


def run_node(name: str, make_node: Callable[[], Node], parser: argparse.ArgumentParser,
             argv: list[str] | None = None) -> int:
    """Run ``make_node()`` until SIGINT / SIGTERM / shutdown (exit 0); bad arguments or
    parameters exit 2 with one line on stderr.

    SIGINT and SIGTERM only set a flag: the executor finishes its callback, then the node is
    destroyed and rclpy shut down, so that an interrupt never lands inside a message take
    (rclpy's own handler did, about one run in three, with a traceback).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser.parse_args(remove_ros_args([name, *argv])[1:])  # --help, unknown options
    try:
        rclpy.init(args=[name, *argv], signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl reports bad ROS arguments / parameter files as RCLError
        print(f"{name}: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (ValueError, ParameterException) as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
