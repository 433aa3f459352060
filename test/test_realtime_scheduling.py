"""scheduling.thread_priority and scheduling.lock_memory (nodes/runtime.py): one request per process, applied to
its loop thread only, refusals said and survived."""

import os
import re
import signal
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import pytest

from pantograph_control.core.parameter_file import find_share_file
from pantograph_control.nodes import runtime
from pantograph_control.core.node_settings import SchedulingSettings
from pantograph_control.nodes.runtime import apply_scheduling, scheduling_request, set_fifo
from ros_harness import domain_id, ros_context, ros_domain, ros_environment  # noqa: F401 (fixtures)


class _Node:
    """What scheduling_request reads of a node: its name, what it declares, its validated settings."""

    def __init__(self, name, scheduling=None):
        self._name, self._scheduling = name, scheduling
        self.params = SimpleNamespace(settings=SimpleNamespace(scheduling=scheduling or SchedulingSettings()))

    def get_name(self):
        return self._name

    def has_parameter(self, key):
        return self._scheduling is not None and key.startswith("scheduling.")


def _scheduled(name, priority, lock):
    return _Node(name, SchedulingSettings(thread_priority=priority, lock_memory=lock))


def test_one_request_per_process_from_the_nodes_that_declare_it():
    assert scheduling_request([_Node("trajectory_node")]) is None
    request = scheduling_request([_scheduled("plant_node", 50, True), _Node("trajectory_node"),
                                  _scheduled("controller_node", 50, True)])
    assert request == SchedulingSettings(50, True)
    with pytest.raises(ValueError, match="same on all nodes of one process"):
        scheduling_request([_scheduled("plant_node", 50, True), _scheduled("controller_node", 0, True)])


def test_normal_scheduling_and_lockstep_are_said_and_change_nothing(monkeypatch):
    monkeypatch.setattr(runtime, "set_fifo", lambda *a: pytest.fail("no FIFO request expected"))
    monkeypatch.setattr(runtime, "lock_memory", lambda: pytest.fail("no memory lock expected"))
    logged = []
    apply_scheduling(SchedulingSettings(0, False), {"realtime"}, lambda line, refused: logged.append((line, refused)))
    apply_scheduling(SchedulingSettings(50, True), {"lockstep"}, lambda line, refused: logged.append((line, refused)))
    assert [refused for _, refused in logged] == [False, False]
    assert logged[0][0].startswith("normal scheduling") and logged[1][0].startswith("lockstep: ")
    assert apply_scheduling(None, {"realtime"}, lambda *a: pytest.fail("nothing to say")) == []


def test_the_loop_thread_gets_fifo_or_the_refusal_says_why():
    """On a thread that only waits (a FIFO thread that waits takes no CPU), then ends."""
    release = threading.Event()
    thread = threading.Thread(target=release.wait, name="test loop")
    thread.start()
    try:
        granted, line = set_fifo(thread, 10)
        if granted:
            assert line == "SCHED_FIFO 10 granted to thread 'test loop'"
            assert os.sched_getscheduler(thread.native_id) == os.SCHED_FIFO
        else:
            assert re.fullmatch(r"SCHED_FIFO 10 refused for thread 'test loop': .+; running with normal scheduling", line)
    finally:
        release.set()
        thread.join()


def test_a_bounded_memlock_limit_or_an_unknown_platform_is_refused_before_mlockall(monkeypatch):
    import resource

    monkeypatch.setattr(resource, "getrlimit", lambda which: (65536, 65536))
    monkeypatch.setattr(runtime, "_effective_capability", lambda bit: False)
    locked, line = runtime.lock_memory()
    assert not locked and "RLIMIT_MEMLOCK is 65536 bytes" in line and line.endswith("running unlocked")
    monkeypatch.setattr(runtime.platform, "machine", lambda: "sparc64")
    locked, line = runtime.lock_memory()
    assert not locked and "mlockall flags not known" in line


def test_a_controller_process_logs_what_it_got_and_runs_on():
    """The controller alone (no plant: its loop thread, the executor's, only waits) asks for SCHED_FIFO 50 and
    locked memory; it logs the outcome of each, keeps running, and stops cleanly."""
    command = [sys.executable, "-m", "pantograph_control.nodes.controller_node", "--ros-args",
               "--params-file", str(find_share_file("config/pantograph.yaml")),
               "--params-file", str(find_share_file("config/realtime_scheduling.yaml")),
               "-p", "clock_mode:=realtime", "-r", f"__ns:=/scheduling_test_{os.getpid()}"]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               start_new_session=True)
    lines = []
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not any("SCHED_FIFO 50" in line for line in lines):
            line = process.stdout.readline()
            if not line:
                break
            lines.append(line)
        assert process.poll() is None, "".join(lines)
    finally:
        process.send_signal(signal.SIGINT)
        try:
            code = process.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            code = process.wait()
        lines += process.stdout.readlines()
        process.stdout.close()
    text = "".join(lines)
    assert re.search(r"memory locked \(mlockall|lock_memory refused: ", text), text
    assert re.search(r"SCHED_FIFO 50 granted to thread 'MainThread'|SCHED_FIFO 50 refused for thread 'MainThread': "
                     r".+; running with normal scheduling", text), text
    assert code == 0, text


FAILING_LOOP = """
import sys
from rclpy.node import Node
from pantograph_control.nodes.runtime import DeadlineThread, run_node

class Failing(Node):
    def __init__(self):
        super().__init__("failing_loop_node")
        self.ticks = 0
        self.thread = DeadlineThread(lambda: 0, self.tick, "failing loop")
        self.thread.start()

    def tick(self):
        self.ticks += 1
        if self.ticks == 3:
            raise RuntimeError("a tick that fails")
        return True

sys.exit(run_node(Failing, "failing_loop_node"))
"""


@pytest.mark.ros
def test_a_loop_thread_that_fails_stops_its_process_with_a_failure_code():
    """A tick's exception stops the process (SIGTERM to itself) and the exit code says it failed, never 0."""
    done = subprocess.run([sys.executable, "-c", FAILING_LOOP], env=ros_environment(domain_id()),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == runtime.LOOP_FAILED_EXIT_CODE != 0, done.stderr
    assert "failing loop: tick failed, stopping the process" in done.stderr
    assert "RuntimeError: a tick that fails" in done.stderr
    assert "loop thread(s) failing loop failed" in done.stderr.splitlines()[-1]


@pytest.mark.ros
def test_one_call_site_logs_at_both_severities(ros_context):
    """rclpy refuses a call site that changes severity; log_at gives each severity its own."""
    import rclpy

    node = rclpy.create_node("log_at_test", context=ros_context)
    try:
        for warn in (True, False, True):
            runtime.log_at(node.get_logger(), warn, f"warn={warn}")
        with pytest.raises(ValueError, match="severity cannot be changed"):  # what log_at avoids
            for warn in (True, False):
                (node.get_logger().warning if warn else node.get_logger().info)("one call site")
    finally:
        node.destroy_node()


def test_no_node_picks_its_log_severity_in_an_expression():
    """The pattern that crashed the composed process when its gain schedule switched back: use log_at."""
    import ast
    from pathlib import Path

    import pantograph_control

    severities = {"debug", "info", "warning", "warn", "error", "fatal"}
    found = []
    for path in Path(pantograph_control.__file__).parent.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.IfExp) and all(isinstance(b, ast.Attribute) and b.attr in severities
                                                   for b in (node.body, node.orelse)):
                found.append(f"{path.name}:{node.lineno}")
    assert not found, found
