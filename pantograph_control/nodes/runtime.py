"""The common ``main()`` of the three nodes (Jazzy rclpy idioms)."""

from __future__ import annotations

import functools
import gc
import os
import platform
import signal
import sys
import threading
import time
import traceback
from typing import Callable, Sequence

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from pantograph_control.core.node_settings import SchedulingSettings

__all__ = ["run_node", "run_nodes", "scheduling_request", "apply_scheduling", "lock_memory",
           "set_fifo", "loop_threads", "prepare_realtime_process", "locked", "DeadlineThread", "SubscribedGate"]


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

    ``single``: ``SingleThreadedExecutor``; ``events``: ``rclpy.experimental.EventsExecutor``;
    ``auto``: the events executor for a node in ``clock_mode: realtime`` or one that asks for it
    (``events_executor = True``: the live view), the single-threaded one otherwise. Why: the
    single-threaded executor rebuilds its wait set in Python on every ``spin_once``, a CPU cost
    per tick several times the control computation's at 1 kHz (docs/ros_interface.md, "Executor").
    """
    choice = os.environ.get("PANTOGRAPH_EXECUTOR", "auto").strip() or "auto"
    if choice not in EXECUTORS:
        print(f"PANTOGRAPH_EXECUTOR={choice!r} is not one of {EXECUTORS}; using 'auto'", file=sys.stderr)
        choice = "auto"
    if choice == "auto":
        wants_events = getattr(node, "clock_mode", None) == "realtime" or getattr(node, "events_executor", False)
        choice = "events" if wants_events else "single"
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

    Real time only (volatile topics: a sample published to no one is lost anyway). Closed, it
    asks the middleware on every call (cheaper than building and publishing the message), so a
    new reader gets every sample from its match on; open, every ``recheck`` calls.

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

    The plant's real-time clock: one sleep to an absolute deadline and one wake-up per period,
    instead of the executor's timer path (timer thread, event queue, executor thread), which
    keeps serving topics, services and slower timers. With ``spin_ns`` the thread sleeps until
    that long before the deadline and reads the clock until it is reached (a hybrid sleep: the
    wake-up latency leaves the state's lateness for at most ``spin_ns`` of CPU per period). A
    deadline already passed is served at once. ``tick()`` returning False ends the thread; raising
    prints the traceback and asks the process to stop with SIGTERM, as an executor callback's
    exception would. The thread is the process's loop thread for :func:`apply_scheduling`.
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
        _LOOP_THREADS.append(self._thread)  # before it runs: apply_scheduling may look for it at once
        self._thread.start()

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop after the tick in progress (if any) and wait for the thread."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)

    def _run(self) -> None:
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
            _FAILED_LOOPS.append(self._thread.name)
            os.kill(os.getpid(), signal.SIGTERM)
        finally:
            _LOOP_THREADS.remove(self._thread)


#: The :class:`DeadlineThread` threads running in this process: its loop threads.
_LOOP_THREADS: list[threading.Thread] = []
#: Names of the loop threads whose tick raised: the process then exits :data:`LOOP_FAILED_EXIT_CODE`.
_FAILED_LOOPS: list[str] = []
#: Exit code of a node process whose loop thread failed (stopped by an exception in its tick).
LOOP_FAILED_EXIT_CODE = 1


def log_at(logger, warn: bool, text: str) -> None:
    """``text`` at WARN if ``warn``, else at INFO, each from its own call site.

    rclpy remembers one severity per call site and raises ``ValueError`` when a call site
    logs at another, so ``(logger.warning if warn else logger.info)(text)`` fails the second time."""
    if warn:
        logger.warning(text)
    else:
        logger.info(text)


#: ``mlockall`` flags of <sys/mman.h> where they are the generic ones (alpha, powerpc and sparc differ).
MCL_CURRENT, MCL_FUTURE = 1, 2
_GENERIC_MCL_MACHINES = ("x86_64", "amd64", "i386", "i686", "aarch64", "arm64", "armv7l", "armv6l", "riscv64")
#: Capability bits of /proc/self/status ``CapEff`` (linux/capability.h).
CAP_IPC_LOCK = 14


def loop_threads() -> list[threading.Thread]:
    """The loop threads of this process: its running :class:`DeadlineThread` threads."""
    return list(_LOOP_THREADS)


def scheduling_request(nodes) -> SchedulingSettings | None:
    """The ``scheduling`` section of the nodes that declare it (None: no node does).

    Raises
    ------
    ValueError
        If they disagree: one process has one scheduling (a composed process with per-node overrides).
    """
    values = {node.get_name(): node.params.settings.scheduling for node in nodes
              if node.has_parameter("scheduling.thread_priority")}
    if not values:
        return None
    if len(set(values.values())) > 1:
        raise ValueError(f"scheduling.thread_priority and scheduling.lock_memory must be the same on all nodes of one "
                         f"process, got { {name: (s.thread_priority, s.lock_memory) for name, s in values.items()} }")
    return next(iter(values.values()))


def _effective_capability(bit: int) -> bool:
    try:
        with open("/proc/self/status", encoding="ascii") as stream:
            line = next(ln for ln in stream if ln.startswith("CapEff:"))
        return bool(int(line.split()[1], 16) >> bit & 1)
    except (OSError, StopIteration, ValueError, IndexError):
        return False


def lock_memory() -> tuple[bool, str]:
    """``mlockall(MCL_CURRENT | MCL_FUTURE)`` through ctypes; ``(locked, what to log)``.

    Refused up front where a locked process could not grow later: a bounded ``RLIMIT_MEMLOCK``
    without ``CAP_IPC_LOCK`` (with ``MCL_FUTURE`` every later allocation counts against it).
    """
    import ctypes
    import resource

    if not sys.platform.startswith("linux") or platform.machine().lower() not in _GENERIC_MCL_MACHINES:
        return False, f"lock_memory refused: mlockall flags not known on {sys.platform} {platform.machine()}; running unlocked"
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if soft != resource.RLIM_INFINITY and not _effective_capability(CAP_IPC_LOCK):
        return False, (f"lock_memory refused: RLIMIT_MEMLOCK is {soft} bytes and no CAP_IPC_LOCK (a locked process "
                       "could not grow past it; set memlock unlimited); running unlocked")
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        return False, f"lock_memory refused: {os.strerror(ctypes.get_errno())}; running unlocked"
    return True, "memory locked (mlockall MCL_CURRENT | MCL_FUTURE)"


def set_fifo(thread: threading.Thread, priority: int) -> tuple[bool, str]:
    """Give ``thread`` (running) SCHED_FIFO at ``priority`` (Linux: by its native id); ``(granted, what to log)``."""
    try:
        os.sched_setscheduler(thread.native_id, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError, TypeError) as exc:  # not permitted; no SCHED_FIFO or native ids here
        reason = getattr(exc, "strerror", None) or str(exc)
        return False, f"SCHED_FIFO {priority} refused for thread '{thread.name}': {reason}; running with normal scheduling"
    return True, f"SCHED_FIFO {priority} granted to thread '{thread.name}'"


def apply_scheduling(request: SchedulingSettings | None, clock_modes: set, log) -> list[str]:
    """Apply ``request`` to this process: lock its memory, and SCHED_FIFO for its loop thread only.

    The loop thread is the plant's clock (:func:`loop_threads`), or in a process without one (the
    controller alone) the calling thread, which runs the executor: its callbacks answer the states.
    Called after the executor is made, so the threads the middleware and the executor create keep
    normal scheduling. Real time only: in lockstep nothing is applied. ``log(line, refused)`` reports
    each outcome; a refusal changes nothing else. Returns the lines.
    """
    if request is None:
        return []
    lines: list[tuple[bool, str]] = []
    if request.thread_priority == 0 and not request.lock_memory:
        if clock_modes == {"realtime"}:
            lines.append((True, "normal scheduling (scheduling.thread_priority 0, scheduling.lock_memory false; "
                                "config/realtime_scheduling.yaml asks for SCHED_FIFO and locked memory)"))
    elif clock_modes != {"realtime"}:
        lines.append((True, "lockstep: scheduling.thread_priority and scheduling.lock_memory not applied (no deadline)"))
    else:
        if request.lock_memory:
            lines.append(lock_memory())
        if request.thread_priority > 0:
            for thread in loop_threads() or [threading.current_thread()]:
                lines.append(set_fifo(thread, request.thread_priority))
    for ok, line in lines:
        log(line, not ok)
    return [line for _, line in lines]


def prepare_realtime_process() -> None:
    """A real-time process, once its nodes are built: short GIL switches, start-up objects out of the collector.

    The objects of start-up (rclpy, PyBullet, numpy, the trajectories) never become garbage:
    frozen out of the collector's generations, a full collection no longer scans them (each
    scan stalled the 1 kHz loop for many periods).
    """
    sys.setswitchinterval(REALTIME_SWITCH_INTERVAL_S)
    gc.collect()
    gc.freeze()


def run_node(factory: Callable[[], "rclpy.node.Node"], name: str, args=None) -> int:
    """Create the node with ``factory`` and spin it until SIGINT/SIGTERM or shutdown.

    Returns 0 after a clean shutdown, 1 if the configuration was refused
    (the reason goes to stderr) and :data:`~pantograph_control.core.loop_health.DEGRADED_EXIT_CODE`
    (3) after a run whose loop was overloaded at some time (each node's ``run_summary()`` line
    is printed at the stop). One node per process; :func:`run_nodes` for several.

    Shutdown is synchronous: rclpy's own signal handlers are disabled; SIGINT and SIGTERM
    only set a flag, checked between ``spin_once`` calls (50 ms timeout), so the nodes are
    destroyed and the context shut down with no callback running (a context shut down under
    a 1 kHz callback can end the process with a crash instead of exit code 0).
    """
    return run_nodes([factory], name, args)


def run_nodes(factories: Sequence[Callable[[], "rclpy.node.Node"]], name: str, args=None,
              connect: Callable[[list], None] | None = None) -> int:
    """Create the nodes in order and spin them all on one executor (a composed process).

    rclpy's counterpart of a component container: the nodes keep their names, topics,
    parameters and services but share one process, executor and middleware participant.
    Their ``clock_mode`` must agree (one executor serves one clock mode). Same shutdown and
    exit codes as :func:`run_node`; ``connect(nodes)`` wires the created nodes before they spin.
    """
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()
    code = 0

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
            request = scheduling_request(nodes)
            if connect is not None:
                connect(nodes)
        except (ValueError, ParameterException) as exc:  # ConfigError, WorkspaceError, a value out of its range
            print(f"{name}: {exc}", file=sys.stderr, flush=True)   # or of the wrong type: say why, exit non-zero
            return 1
        if modes == {"realtime"}:
            prepare_realtime_process()
        executor = _executor(nodes[0])
        for node in nodes:
            executor.add_node(node)
        logger = nodes[0].get_logger()
        apply_scheduling(request, modes, lambda line, refused: log_at(logger, refused, line))
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:  # the nodes ran
            code = _print_run_summaries(nodes)
            executor.shutdown(timeout_sec=1.0)
        if _FAILED_LOOPS:
            print(f"{name}: loop thread(s) {', '.join(_FAILED_LOOPS)} failed (traceback above): exit code "
                  f"{LOOP_FAILED_EXIT_CODE}", file=sys.stderr, flush=True)
            code = LOOP_FAILED_EXIT_CODE
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def _print_run_summaries(nodes) -> int:
    """Print each node's ``run_summary()`` line (stderr); DEGRADED_EXIT_CODE if one was degraded, else 0."""
    from pantograph_control.core.loop_health import DEGRADED_EXIT_CODE, RUN_SUMMARY

    degraded = False
    for node in nodes:
        summary = getattr(node, "run_summary", None)
        if summary is None:
            continue
        try:
            bad, text = summary()
        except Exception as exc:  # noqa: BLE001 - a summary must not hide the shutdown
            bad, text = False, f"(no summary: {type(exc).__name__}: {exc})"
        degraded |= bad
        print(f"{node.get_name()}: {RUN_SUMMARY} {text}", file=sys.stderr, flush=True)
    return DEGRADED_EXIT_CODE if degraded else 0
