"""The common ``main()`` of the three nodes (Jazzy rclpy idioms)."""

from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

__all__ = ["run_node"]


def _executor():
    """The executor of a node process.

    ``SingleThreadedExecutor`` by default. ``PANTOGRAPH_EXECUTOR=events``
    selects ``rclpy.experimental.EventsExecutor`` (less jitter at 1 kHz), but
    in rclpy 7.1.6 it occasionally raised a pybind11 conversion error at
    shutdown here, and it did not lower the nodes' CPU load, so it is opt-in.
    """
    if os.environ.get("PANTOGRAPH_EXECUTOR", "single") == "events":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor()
        except ImportError:  # older rclpy
            pass
    return SingleThreadedExecutor()


def run_node(factory: Callable[[], "rclpy.node.Node"], name: str, args=None) -> int:
    """Create the node with ``factory`` and spin it until SIGINT/SIGTERM or shutdown.

    Returns 0 after a clean shutdown and 1 if the configuration was refused
    (the reason goes to stderr).

    Shutdown is synchronous: rclpy's own signal handlers are disabled
    (``SignalHandlerOptions.NO``); SIGINT and SIGTERM only set a flag, which
    the loop checks between ``spin_once`` calls (a timeout of 50 ms bounds the
    reaction time). The node is then destroyed and the context shut down with
    no callback running. (With rclpy's asynchronous handler, a context shut
    down while a 1 kHz callback was publishing occasionally ended the process
    with a pybind11 conversion error or a segfault instead of exit code 0.)
    """
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()

    def request_stop(signum, frame):
        stop.set()

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    # Also when a non-interactive shell started us with SIGINT ignored: a node must stop on it.
    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    node = None
    executor = None
    try:
        try:
            node = factory()
        except ValueError as exc:  # ConfigError, WorkspaceError: say why and exit non-zero
            print(f"{name}: {exc}", file=sys.stderr, flush=True)
            return 1
        executor = _executor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
