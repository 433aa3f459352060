"""The common ``main()`` of the three nodes (Jazzy rclpy idioms)."""

from __future__ import annotations

import ctypes
import functools
import gc
import os
import platform
import resource
import signal
import sys
import threading
import time
import traceback
from typing import Callable, Sequence

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerOptions

from pantograph_control.core.loop_health import DEGRADED_EXIT_CODE, RUN_SUMMARY
from pantograph_control.core.node_settings import SchedulingSettings

__all__ = ["run_node", "run_nodes", "scheduling_request", "apply_scheduling", "lock_memory",
           "set_fifo", "prepare_realtime_process", "locked", "DeadlineThread", "SubscribedGate"]


def _executor(node):
    """The executor ``PANTOGRAPH_EXECUTOR`` chooses (``auto``: events for a real-time node or one with
    ``events_executor``, else single-threaded; docs/ros_interface.md, "Executor")."""
    choice = os.environ.get("PANTOGRAPH_EXECUTOR", "auto").strip() or "auto"
    if choice not in ("auto", "single", "events"):
        print(f"PANTOGRAPH_EXECUTOR={choice!r} is not one of ('auto', 'single', 'events'); using 'auto'",
              file=sys.stderr)
        choice = "auto"
    if choice == "events" or choice == "auto" and (getattr(node, "clock_mode", None) == "realtime"
                                                   or getattr(node, "events_executor", False)):
        return EventsExecutor()
    return SingleThreadedExecutor()


def locked(callback):
    """Run a node method under the node's ``lock`` (an RLock): no callback interleaves with a tick."""
    @functools.wraps(callback)
    def wrapper(self, *args, **kwargs):
        with self.lock:
            return callback(self, *args, **kwargs)
    return wrapper


class SubscribedGate:
    """Whether a monitoring publisher has a subscriber (real time: publish only then); asked on every
    call while closed, every ``recheck`` calls while open."""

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
    """The plant's real-time clock: calls ``tick()`` at each deadline ``next_deadline_ns()`` (monotonic) on a
    thread of its own, sleeping until ``spin_ns`` before it; False ends the thread, raising stops the process."""

    def __init__(self, next_deadline_ns: Callable[[], int], tick: Callable[[], bool], name: str,
                 spin_ns: int = 0):
        self._next_deadline_ns = next_deadline_ns
        self._spin_ns = int(spin_ns)
        self._tick = tick
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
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
    """``text`` at WARN if ``warn``, else at INFO, each from its own call site (rclpy refuses a call
    site that changes severity)."""
    if warn:
        logger.warning(text)
    else:
        logger.info(text)


#: Where ``mlockall``'s flags are the generic ones of <sys/mman.h> (alpha, powerpc and sparc differ).
_GENERIC_MCL_MACHINES = ("x86_64", "amd64", "i386", "i686", "aarch64", "arm64", "armv7l", "armv6l", "riscv64")


def scheduling_request(nodes) -> SchedulingSettings | None:
    """The ``scheduling`` section of the nodes that declare it (None: none); ValueError if they disagree."""
    values = {node.get_name(): node.params.settings.scheduling for node in nodes
              if node.has_parameter("scheduling.thread_priority")}
    if not values:
        return None
    if len(set(values.values())) > 1:
        raise ValueError(f"scheduling.thread_priority and scheduling.lock_memory must be the same on all nodes of one "
                         f"process, got { {name: (s.thread_priority, s.lock_memory) for name, s in values.items()} }")
    return next(iter(values.values()))


def _effective_capability(bit: int) -> bool:
    """Whether capability ``bit`` (linux/capability.h) is in /proc/self/status ``CapEff``."""
    try:
        with open("/proc/self/status", encoding="ascii") as stream:
            line = next(ln for ln in stream if ln.startswith("CapEff:"))
        return bool(int(line.split()[1], 16) >> bit & 1)
    except (OSError, StopIteration, ValueError, IndexError):
        return False


def lock_memory() -> tuple[bool, str]:
    """``mlockall(MCL_CURRENT | MCL_FUTURE)`` through ctypes; ``(locked, what to log)``.

    Refused up front under a bounded ``RLIMIT_MEMLOCK`` without ``CAP_IPC_LOCK`` (the process could not grow).
    """
    if not sys.platform.startswith("linux") or platform.machine().lower() not in _GENERIC_MCL_MACHINES:
        return False, (f"lock_memory refused: mlockall flags not known on {sys.platform} {platform.machine()}; "
                       "running unlocked")
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if soft != resource.RLIM_INFINITY and not _effective_capability(14):  # CAP_IPC_LOCK
        return False, (f"lock_memory refused: RLIMIT_MEMLOCK is {soft} bytes and no CAP_IPC_LOCK (a locked process "
                       "could not grow past it; set memlock unlimited); running unlocked")
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mlockall(1 | 2) != 0:  # MCL_CURRENT | MCL_FUTURE
        return False, f"lock_memory refused: {os.strerror(ctypes.get_errno())}; running unlocked"
    return True, "memory locked (mlockall MCL_CURRENT | MCL_FUTURE)"


def set_fifo(thread: threading.Thread, priority: int) -> tuple[bool, str]:
    """Give ``thread`` (running) SCHED_FIFO at ``priority`` (Linux: by its native id); ``(granted, what to log)``."""
    try:
        os.sched_setscheduler(thread.native_id, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError, TypeError) as exc:  # not permitted; no SCHED_FIFO or native ids here
        reason = getattr(exc, "strerror", None) or str(exc)
        return False, (f"SCHED_FIFO {priority} refused for thread '{thread.name}': {reason}; "
                       "running with normal scheduling")
    return True, f"SCHED_FIFO {priority} granted to thread '{thread.name}'"


def apply_scheduling(request: SchedulingSettings | None, clock_modes: set, log) -> list[str]:
    """Real time: lock the memory and give SCHED_FIFO to the loop thread only (the plant's clock, else the
    calling executor thread; the middleware's threads, made before, keep normal scheduling); each outcome
    to ``log(line, refused)``; returns the lines."""
    if request is None:
        return []
    lines: list[tuple[bool, str]] = []
    if request.thread_priority == 0 and not request.lock_memory:
        if clock_modes == {"realtime"}:
            lines.append((True, "normal scheduling (scheduling.thread_priority 0, scheduling.lock_memory false; "
                                "config/realtime_scheduling.yaml asks for SCHED_FIFO and locked memory)"))
    elif clock_modes != {"realtime"}:
        lines.append((True, "lockstep: scheduling.thread_priority and scheduling.lock_memory not applied "
                            "(no deadline)"))
    else:
        if request.lock_memory:
            lines.append(lock_memory())
        if request.thread_priority > 0:
            for thread in list(_LOOP_THREADS) or [threading.current_thread()]:
                lines.append(set_fifo(thread, request.thread_priority))
    for ok, line in lines:
        log(line, not ok)
    return [line for _, line in lines]


def prepare_realtime_process() -> None:
    """A real-time process, once its nodes are built: GIL switches of a quarter 1 kHz period (CPython's 5 ms
    would keep the clock thread five periods behind a callback), the start-up objects frozen out of the
    garbage collector (a full collection scanning them stalls the loop)."""
    sys.setswitchinterval(0.00025)
    gc.collect()
    gc.freeze()


def run_node(factory: Callable[[], "rclpy.node.Node"], name: str, args=None) -> int:
    """Create the node with ``factory`` and spin it until SIGINT/SIGTERM or shutdown (:func:`run_nodes`)."""
    return run_nodes([factory], name, args)


def run_nodes(factories: Sequence[Callable[[], "rclpy.node.Node"]], name: str, args=None,
              connect: Callable[[list], None] | None = None) -> int:
    """Create the nodes in order (one ``clock_mode``), wire them with ``connect(nodes)`` and spin them on one
    executor until SIGINT/SIGTERM (a flag checked between ``spin_once`` calls) or shutdown; 0, 1
    (configuration refused, why on stderr), :data:`LOOP_FAILED_EXIT_CODE` or
    :data:`~pantograph_control.core.loop_health.DEGRADED_EXIT_CODE` (each ``run_summary()`` printed)."""
    stop = threading.Event()
    code = 0
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except _rclpy.RCLError as exc:  # a --params-file that is missing or not YAML, a malformed -p: rcl's own words
        print(f"{name}: cannot start: {exc} (check the --ros-args: --params-file FILE, -p name:=value)",
              file=sys.stderr, flush=True)
        return 2
    for signum in (signal.SIGINT, signal.SIGTERM):  # SIGINT also when a non-interactive shell ignored it
        signal.signal(signum, lambda *_: stop.set())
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
        if executor is not None:  # the nodes ran: each summary on stderr, degraded if one says so
            for node in nodes:
                if hasattr(node, "run_summary"):
                    try:
                        bad, text = node.run_summary()
                    except Exception as exc:  # noqa: BLE001 - a summary must not hide the shutdown
                        bad, text = False, f"(no summary: {type(exc).__name__}: {exc})"
                    code = DEGRADED_EXIT_CODE if bad else code
                    print(f"{node.get_name()}: {RUN_SUMMARY} {text}", file=sys.stderr, flush=True)
            executor.shutdown(timeout_sec=1.0)
        if _FAILED_LOOPS:
            print(f"{name}: loop thread(s) {', '.join(_FAILED_LOOPS)} failed (traceback above): exit code "
                  f"{LOOP_FAILED_EXIT_CODE}", file=sys.stderr, flush=True)
            code = LOOP_FAILED_EXIT_CODE
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
    return code

