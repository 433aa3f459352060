"""Process and domain fixtures for tests that start the nodes (reused by other tests).

Use from a test module::

    from ros_harness import *  # noqa: F401,F403  (fixtures: ros_domain, ros_context, node_processes)

Isolation
---------
``ros_domain`` gives each pytest run its own ``ROS_DOMAIN_ID`` (conftest.py
derives it from the pid unless ``ROS_DOMAIN_ID`` was exported; export
``PANTOGRAPH_TEST_DOMAIN_ID`` to force one) and limits discovery to this host
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; the deprecated
``ROS_LOCALHOST_ONLY`` is removed). Children inherit both.

Processes
---------
``node_processes`` starts nodes with ``python -m <module> --ros-args ...``
(:func:`pantograph_control.tools.launcher.node_command`), each in its own session.
Its finalizer stops them as the launcher does (SIGINT to the pid, then
SIGTERM/SIGKILL to the group after a grace period) and then checks that no
process of any group is left; a leftover fails the test.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from pantograph_control.tools.launcher import ManagedProcess, node_command, stop_all  # noqa: E402

__all__ = [
    "in_process_reference",
    "domain_id",
    "ros_environment",
    "transport_environment",
    "udp_transport",
    "UDP_LOCALHOST_PROFILE",
    "ros_domain",
    "ros_context",
    "node_processes",
    "NodeProcesses",
    "spin_until",
]


def domain_id() -> int:
    """This run's domain id: ``PANTOGRAPH_TEST_DOMAIN_ID``, else ``ROS_DOMAIN_ID``, else from the pid (0-101)."""
    forced = os.environ.get("PANTOGRAPH_TEST_DOMAIN_ID")
    if forced:
        return int(forced)
    if os.environ.get("ROS_DOMAIN_ID"):
        return int(os.environ["ROS_DOMAIN_ID"])
    return 1 + os.getpid() % 101


#: Fast DDS over UDP on 127.0.0.1 only, no shared memory (config/fastdds_udp_localhost.xml): for
#: fault injection, where a process killed or stopped inside its shared-memory port's lock would stall
#: its peers for up to 1 s (docs/reliability.md, "Transport").
UDP_LOCALHOST_PROFILE = REPO_ROOT / "config" / "fastdds_udp_localhost.xml"

TRANSPORTS = ("default", "udp")


def transport_environment(transport: str) -> dict:
    """The variables that select ``transport``: ``default`` (ROS's, shared memory and UDP, localhost
    discovery) or ``udp`` (the UDP-only profile; its interface list keeps it on this host, and the
    discovery range must not be LOCALHOST, for which rmw_fastrtps adds shared memory itself)."""
    if transport not in TRANSPORTS:
        raise ValueError(f"transport must be one of {TRANSPORTS}, got {transport!r}")
    if transport == "udp":
        return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "FASTRTPS_DEFAULT_PROFILES_FILE": str(UDP_LOCALHOST_PROFILE)}
    return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def ros_environment(domain: int | None = None, transport: str = "default") -> dict:
    """Environment for a node process: isolated domain, localhost-only traffic, importable package."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id() if domain is None else domain)
    env.update(transport_environment(transport))
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; it would warn in every node
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = str(REPO_ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


@pytest.fixture(scope="session")
def ros_domain() -> int:
    """Set this process's ROS environment (before rclpy.init) and return the domain id."""
    domain = domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ.update(transport_environment("default"))
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    return domain


@pytest.fixture
def udp_transport(monkeypatch):
    """This test's node processes talk UDP on 127.0.0.1 only (:data:`UDP_LOCALHOST_PROFILE`), no shared memory.

    The test process gets the same variables, so that a context it creates afterwards discovers them
    (range SUBNET); Fast DDS reads the profile file only at its first participant in a process, so an
    in-process context may keep the built-in transports, and reaches the nodes over UDP all the same
    (they have no shared-memory port). Request it before any fixture that creates a context.
    """
    for name, value in transport_environment("udp").items():
        monkeypatch.setenv(name, value)
    return "udp"


@pytest.fixture
def ros_context(ros_domain):
    """A fresh rclpy context for an in-process test; shut down afterwards."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


def in_process_reference(config_file, n_samples: int, controller: str = "ffopid", trajectory: str = "sine_20"):
    """The in-process closed loop (``simulation.run_closed_loop`` on the PyBullet plant) of one case.

    What a lockstep run of the three nodes with ``config_file`` must reproduce; returns the RunResult.
    """
    from pantograph_control.core.controllers import make_controller
    from pantograph_control.core.dynamics import NominalModel
    from pantograph_control.core.estimation import make_estimator
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.settings import load_settings
    from pantograph_control.core.closed_loop import run_closed_loop
    from pantograph_control.core.trajectories import make_trajectory
    from pantograph_sim.plant import Plant

    s = load_settings(config_file)
    rate = s.rates.control_hz
    path = make_trajectory(trajectory, s.trajectories, PantographKinematics(s.geometry))
    model = NominalModel.from_settings(s)
    law = make_controller(controller, s.controller, model, rate, s.actuators.force_limit_N)
    with Plant(s) as plant:
        return run_closed_loop(law, path, plant, rate, duration_s=(n_samples - 1) / rate,
                               estimator=make_estimator(s.estimator, rate, model=model))


def spin_until(executor, predicate, timeout_s: float, step_s: float = 0.01) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or ``timeout_s`` of wall time passed.

    Used to *wait* for an event, never to assert on timing.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=step_s)
    return bool(predicate())


class NodeProcesses:
    """Starts node processes for one test and stops all of them at the end."""

    def __init__(self, domain: int, log_dir: Path, transport: str = "default"):
        self.domain = domain
        self.log_dir = log_dir
        self.transport = transport  # of the processes started from now on (TRANSPORTS)
        self.processes: list[ManagedProcess] = []
        self.exit_codes: dict[str, int] = {}

    def start(self, name: str, params_file=None, parameters: dict | None = None,
              namespace: str | None = None) -> ManagedProcess:
        """Start node ``name`` (``plant``, ``controller``, ``trajectory``); output is logged, not printed."""
        return self.start_command(name, node_command(name, params_file, parameters, namespace))

    def start_command(self, name: str, command: list[str]) -> ManagedProcess:
        """Start any command as ``name`` in this test's domain; output is logged, not printed."""
        process = ManagedProcess(name, command, env=ros_environment(self.domain, self.transport), output=None,
                                 log_path=self.log_dir / f"{name}.log")
        self.processes.append(process)
        return process

    def start_launcher(self, name: str, *argv: str) -> ManagedProcess:
        """Start ``pantograph_launch <argv>`` as ``name``; it stops its nodes when stopped itself."""
        return self.start_command(name, [sys.executable, "-m", "pantograph_control.tools.launcher", *argv])

    def start_composed(self, params_file=None, overrides: dict | None = None,
                       namespace: str | None = None) -> ManagedProcess:
        """Start the three nodes in one process (``composed``), ``overrides`` per node (``{"plant": {...}}``)."""
        from pantograph_control.tools.launcher import composed_command, write_node_overrides

        overrides_file = write_node_overrides(self.log_dir / "composed_overrides.yaml", overrides) if overrides else None
        return self.start_command("composed", composed_command(params_file, overrides_file, namespace))

    def output(self, name: str) -> str:
        """Everything node ``name`` printed so far."""
        return "\n".join(line for p in self.processes if p.name == name for line in p.lines)

    def stop(self, grace_s: float = 5.0) -> dict[str, int]:
        """Stop every process (SIGINT, then escalate) and return their exit codes."""
        running = [p for p in self.processes if p.name not in self.exit_codes]
        self.exit_codes.update(stop_all(running, grace_s))
        return dict(self.exit_codes)

    def leftovers(self) -> list[str]:
        """Processes (by group) still alive."""
        return [f"{p.name} (pgid {p.pgid})" for p in self.processes if p.group_alive()]


@pytest.fixture
def node_processes(ros_domain, tmp_path, request):
    """Factory of node processes; all are stopped, and checked gone, after the test (UDP with ``udp_transport``)."""
    group = NodeProcesses(ros_domain, tmp_path, "udp" if "udp_transport" in request.fixturenames else "default")
    try:
        yield group
    finally:
        group.stop()
        left = group.leftovers()
        assert not left, f"processes left behind: {left}"
