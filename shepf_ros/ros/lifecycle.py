"""Running a node as a console script: argument check, init, spin, clean exit (rclpy 7.1)."""
from __future__ import annotations

import argparse
import re
import signal
import sys
import threading
from collections.abc import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args


def run_node(name: str, make_node: Callable[[], Node], parser: argparse.ArgumentParser,
             argv: list[str] | None = None, threads: int = 1) -> int:
    """Run ``make_node()`` until SIGINT / SIGTERM / shutdown (exit 0); bad arguments (ROS ones
    too: a malformed ``-p`` / ``-r`` rule, a missing or malformed ``--params-file``) or
    parameters exit 2 with one line on stderr.

    SIGINT and SIGTERM only set a flag: the executor finishes its callback, then the node is
    destroyed and rclpy shut down, so that an interrupt never lands inside a message take
    (rclpy's own handler did, about one run in three, with a traceback). ``threads`` > 1:
    a multi-threaded executor (callback groups of the node decide what runs concurrently).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    try:  # rcl parses the ROS arguments (and reads --params-file) here and in init
        own = remove_ros_args([name, *argv])[1:]
        parser.error = lambda message: parser.exit(2, f"{name}: error: {message} (see --help)\n")
        parser.parse_args(own)  # --help (exit 0), unknown options (exit 2)
        rclpy.init(args=[name, *argv], signal_handler_options=SignalHandlerOptions.NO)
    except (_rclpy.RCLError, _rclpy.RCLInvalidROSArgsError) as exc:
        print(f"{name}: error: {ros_args_error(exc)}", file=sys.stderr)
        return 2
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    try:
        node = make_node()
        executor = SingleThreadedExecutor() if threads == 1 else MultiThreadedExecutor(num_threads=threads)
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


def ros_args_error(exc: BaseException) -> str:
    """rcl's message for bad ROS arguments, as one line without source locations or lexer
    details: ``bad ROS arguments: couldn't parse remap rule: '-r fix' (expected -r from:=to)``."""
    text = " ".join(str(exc).split())
    text = re.sub(r",? at /\S+:\d+", "", text)
    text = text.removeprefix("Failed to parse ROS arguments: ")
    for rule, hint in (("parameter override rule", "-p name:=value"), ("remap rule", "-r from:=to"),
                       ("log level rule", "--log-level [logger:=]level")):
        if rule in text:
            text = re.sub(r"\. Error: .*", "", text) + f" (expected {hint})"
    text = text.rstrip(". ")
    return "bad ROS arguments: " + (text[:1].lower() + text[1:])
