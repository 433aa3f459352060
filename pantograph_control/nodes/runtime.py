"""The common ``main()`` of the three nodes (Jazzy rclpy idioms)."""

from __future__ import annotations

import functools
import gc
import os
import signal
import sys
import threading
import time
import traceback
from typing import Callable, Sequence

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

__all__ = ["run_node", "run_nodes", "apply_process_priority", "prepare_realtime_process", "locked", "DeadlineThread",
           "SubscribedGate"]


#: Real time: Python's GIL switch interval [s]. A thread waiting for the GIL waits this long before
#: the holder is asked to drop it (CPython's default: 5 ms); the plant's clock thread must not wait
#: five control periods behind an executor callback (a parameter change building a controller stack,
#: a setpoint window), so a real-time process asks for a quarter of a 1 kHz period.
REALTIME_SWITCH_INTERVAL_S = 0.00025

#: Executor choice (``PANTOGRAPH_EXECUTOR``): ``auto`` (default) = ``events`` for a node in
#: real time, ``single`` in lockstep.
EXECUTORS = ("auto", "single", "events")


def _executor(node=None):
    """The executor of a node process, chosen by ``PANTOGRAPH_EXECUTOR`` (default ``auto``).

    ``single``: ``SingleThreadedExecutor``. ``events``: ``rclpy.experimental.EventsExecutor``.
    ``auto``: the events executor for a node in ``clock_mode: realtime``, the single-threaded
    one otherwise (lockstep: every run so far was made with it).

    Why: the SingleThreadedExecutor rebuilds its wait set in Python on every ``spin_once``.
    Measured here (rclpy 7.1.6, one node, a 1 kHz timer doing nothing, 3 subscriptions, the
    parameter services): 360-380 us of CPU per tick, 30 % of a core, against 110 us (10 %)
    with the EventsExecutor; the parameter services account for only about 20 us of it. At
    1 kHz on a 2-core machine shared by three node processes this overhead, not the control
    computation (about 80 us), is what starves the loop. The spin loop of :func:`run_node`
    uses ``spin_once`` with a timeout, so a stop request is seen even though the events
    executor would spin forever after a shutdown from another thread. (An earlier note said the
    events executor occasionally raised a pybind11 conversion error at shutdown in rclpy 7.1.6;
    it was not seen in the 20-odd real-time runs of 2026-12-14, which all exited 0. Should it
    come back: ``PANTOGRAPH_EXECUTOR=single``.)
    """
    choice = os.environ.get("PANTOGRAPH_EXECUTOR", "auto").strip() or "auto"
    if choice not in EXECUTORS:
        print(f"PANTOGRAPH_EXECUTOR={choice!r} is not one of {EXECUTORS}; using 'auto'", file=sys.stderr)
        choice = "auto"
    if choice == "auto":
        choice = "events" if getattr(node, "clock_mode", None) == "realtime" else "single"
    if choice == "events":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor()
        except ImportError:  # older rclpy
            pass
    return SingleThreadedExecutor()


def locked(callback):
    """Run a node method under the node's ``lock`` (a ``threading.RLock``).

    The callbacks of a node whose loop runs on a :class:`DeadlineThread` take it, so an
    executor callback (a command, a window, a parameter change, the diagnostics) never
    interleaves with a tick; re-entrant, since a tick publishes diagnostics itself.
    """
    @functools.wraps(callback)
    def wrapper(self, *args, **kwargs):
        with self.lock:
            return callback(self, *args, **kwargs)
    return wrapper


class SubscribedGate:
    """Whether a best-effort monitoring publisher has a subscriber: publish only then.

    Real time only (volatile topics: a sample published to no one is lost anyway, and a
    late reader gets none of the past ones). Closed, it asks the middleware on every call
    (about 2 us, against 10-30 us for building and publishing a message), so a new reader
    gets every sample from its match on; open, every ``recheck`` calls.

    Parameters
    ----------
    publisher : rclpy Publisher
    recheck : int
        Calls between two checks while open [-], >= 1.
    """

    def __init__(self, publisher, recheck: int = 100):
        self._publisher = publisher
        self._recheck = max(1, int(recheck))
        self._open_for = 0

    def open(self) -> bool:
        """True if someone subscribes (as of the last check)."""
        if self._open_for > 0:
            self._open_for -= 1
            return True
        if self._publisher.get_subscription_count() > 0:
            self._open_for = self._recheck - 1
            return True
        return False


class DeadlineThread:
    """Calls ``tick()`` at each deadline ``next_deadline_ns()`` (monotonic clock) on a thread of its own.

    The plant's real-time clock: one sleep to an absolute deadline (``time.sleep``,
    ``clock_nanosleep`` on Linux) and one thread wake-up per period, instead of the
    executor's timer path (its timer thread wakes, queues an event, the executor thread
    wakes: about 0.2 ms after the deadline here, measured in bench/bench_realtime.py).
    The executor keeps serving topics, services and slower timers on its own thread.
    A thread woken from a sleep runs about 0.1 ms after its deadline here (the kernel's
    timer slack and the wake-up); with ``spin_ns`` the thread sleeps until that long before
    the deadline and reads the clock until it is reached, which takes the wake-up out of
    the state's lateness for at most ``spin_ns`` of CPU per period (a hybrid sleep, as
    real-time loops do without a real-time kernel). A deadline already passed is served at once. ``tick()`` returning False, or
    raising (the traceback goes to stderr and the process is asked to stop with
    SIGTERM, as an exception in an executor callback would end it), ends the thread.
    The opt-in scheduling of :func:`apply_process_priority` is applied to this thread as it starts.
    """

    def __init__(self, next_deadline_ns: Callable[[], int], tick: Callable[[], bool], name: str,
                 spin_ns: int = 0):
        self._next_deadline_ns = next_deadline_ns
        self._spin_ns = int(spin_ns)
        self._tick = tick
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        """Start ticking."""
        self._thread.start()

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop after the tick in progress (if any) and wait for the thread."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)

    def _run(self) -> None:
        apply_process_priority(self._thread.name)  # the real-time thread first (PANTOGRAPH_SCHED_FIFO, _CPU)
        try:
            while not self._stop.is_set():
                deadline_ns = self._next_deadline_ns()
                delay_ns = deadline_ns - time.monotonic_ns() - self._spin_ns
                if delay_ns > 0:
                    time.sleep(delay_ns * 1e-9)
                while time.monotonic_ns() < deadline_ns:  # the last spin_ns: wait on the clock itself
                    pass
                if self._stop.is_set() or not self._tick():
                    return
        except Exception:  # noqa: BLE001 - reported, then the process stops as on a callback's exception
            print(f"{self._thread.name}: tick failed, stopping the process:\n{traceback.format_exc()}",
                  file=sys.stderr, flush=True)
            os.kill(os.getpid(), signal.SIGTERM)


def apply_process_priority(name: str) -> list[str]:
    """Opt-in real-time scheduling of this node process, from the environment.

    ``PANTOGRAPH_SCHED_FIFO=<1..99>``: ``SCHED_FIFO`` at that priority (needs root or
    ``CAP_SYS_NICE``). **Warning**: a SCHED_FIFO process that does not block starves
    every normal process on its core (the kernel's RT throttling,
    ``/proc/sys/kernel/sched_rt_runtime_us``, leaves them 5 %); the nodes block between
    callbacks, but a bug or a diverging loop could take a core. Never in CI.
    ``PANTOGRAPH_NICE=<n>``: ``os.nice(n)`` (negative: higher priority, needs root).
    ``PANTOGRAPH_CPU=<i>[,<j>...]``: pin the process to these CPUs.
    On Linux these apply to the calling (main, executor) thread and the threads it starts
    later; the middleware threads created with the node keep the default policy.
    Nothing is changed when the variables are unset (the default). Returns what was
    applied, for the node's log; a refused request is reported and otherwise ignored.
    """
    done = []
    cpus = os.environ.get("PANTOGRAPH_CPU", "").strip()
    if cpus:
        try:
            os.sched_setaffinity(0, {int(c) for c in cpus.split(",")})
            done.append(f"cpu affinity {sorted(os.sched_getaffinity(0))}")
        except (OSError, ValueError) as exc:
            done.append(f"PANTOGRAPH_CPU={cpus!r} refused: {exc}")
    nice = os.environ.get("PANTOGRAPH_NICE", "").strip()
    if nice:
        try:
            done.append(f"nice {os.nice(int(nice))}")
        except (OSError, ValueError) as exc:
            done.append(f"PANTOGRAPH_NICE={nice!r} refused: {exc}")
    fifo = os.environ.get("PANTOGRAPH_SCHED_FIFO", "").strip()
    if fifo:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(fifo)))
            done.append(f"SCHED_FIFO priority {int(fifo)} (opt-in; a busy loop would starve its core)")
        except (OSError, ValueError, AttributeError) as exc:
            done.append(f"PANTOGRAPH_SCHED_FIFO={fifo!r} refused: {exc}")
    for line in done:
        print(f"{name}: {line}", file=sys.stderr, flush=True)
    return done


def prepare_realtime_process() -> None:
    """A real-time process, once its nodes are built: short GIL switches, start-up objects out of the collector.

    The switch interval is :data:`REALTIME_SWITCH_INTERVAL_S`. The objects of start-up (rclpy,
    PyBullet, numpy, the trajectories) never become garbage: frozen out of the collector's
    generations, a full collection no longer scans them (measured here: a 16 ms tick of the
    1 kHz loop at each one, bench/bench_realtime.py --profile).
    """
    sys.setswitchinterval(REALTIME_SWITCH_INTERVAL_S)
    gc.collect()
    gc.freeze()


def run_node(factory: Callable[[], "rclpy.node.Node"], name: str, args=None) -> int:
    """Create the node with ``factory`` and spin it until SIGINT/SIGTERM or shutdown.

    Returns 0 after a clean shutdown and 1 if the configuration was refused
    (the reason goes to stderr). One node per process; :func:`run_nodes` for several.

    Shutdown is synchronous: rclpy's own signal handlers are disabled
    (``SignalHandlerOptions.NO``); SIGINT and SIGTERM only set a flag, which
    the loop checks between ``spin_once`` calls (a timeout of 50 ms bounds the
    reaction time). The node is then destroyed and the context shut down with
    no callback running. (With rclpy's asynchronous handler, a context shut
    down while a 1 kHz callback was publishing occasionally ended the process
    with a pybind11 conversion error or a segfault instead of exit code 0.)
    """
    return run_nodes([factory], name, args)


def run_nodes(factories: Sequence[Callable[[], "rclpy.node.Node"]], name: str, args=None,
              connect: Callable[[list], None] | None = None) -> int:
    """Create the nodes in order and spin them all on one executor (a composed process).

    rclpy's counterpart of a component container: the nodes keep their names, topics,
    parameters and services, but share one process, one executor thread and one
    middleware participant, so a message between them costs no process switch. The
    executor is chosen as for one node, from their common ``clock_mode`` (nodes that
    disagree are refused: one executor serves one clock mode). Same shutdown and exit
    codes as :func:`run_node`. ``connect(nodes)``, if given, wires the created nodes to each
    other before they spin.
    """
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()

    def request_stop(signum, frame):
        stop.set()

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    # Also when a non-interactive shell started us with SIGINT ignored: a node must stop on it.
    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    nodes = []
    executor = None
    try:
        try:
            for factory in factories:
                nodes.append(factory())
            modes = {getattr(node, "clock_mode", None) for node in nodes}
            if len(modes) > 1:
                raise ValueError(f"clock_mode must be the same on all nodes of one process, got "
                                 f"{ {node.get_name(): getattr(node, 'clock_mode', None) for node in nodes} }")
            if connect is not None:
                connect(nodes)
        except (ValueError, ParameterException) as exc:  # ConfigError, WorkspaceError, a value out of its range
            print(f"{name}: {exc}", file=sys.stderr, flush=True)   # or of the wrong type: say why, exit non-zero
            return 1
        apply_process_priority(name)
        if modes == {"realtime"}:
            prepare_realtime_process()
        executor = _executor(nodes[0])
        for node in nodes:
            executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
