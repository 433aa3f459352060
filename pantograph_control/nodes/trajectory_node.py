"""The trajectory node: streams time-stamped setpoint windows of one trajectory.

Each window is a ``trajectory_msgs/JointTrajectory`` of slider-space points on
the control grid (``rates.control_hz``), with positions, velocities and
accelerations, covering ``trajectory.window_s`` ahead; ``header.stamp`` is the
time of its first point. The controller interpolates between points, so the
two nodes' rates never alias.

Time base: the trajectory's global time ``t = k T`` (``T = 1/control_hz``) of
grid point ``k`` is exactly the ``t_k`` of ``simulation.run_closed_loop``.

* ``realtime``: ``t = 0`` is ``trajectory.start_delay_s`` after the first
  subscriber (the controller) is matched, on the ROS clock; windows are
  published at ``trajectory.publish_hz`` from then on.
* ``lockstep``: ``t = 0`` is simulated time 0 (``/clock`` of the plant); a
  window is published at start-up and whenever ``/clock`` passes the middle of
  the previous one.

Before ``trajectories.start_time_s`` and after the motion the trajectory
holds its start and end point at rest (the core's convention), so the stream
never ends. A trajectory outside the workspace is refused at start-up with the
core's reason (the node exits with status 1 and publishes nothing); every
window is checked again before it is published (a window with a non-finite
point or one past the singularity margins is not published: logged, counted
in diagnostics ``refused_windows``, status ERROR), so the controller is never
handed such a point (docs/reliability.md).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import JointTrajectory

from pantograph_control.core.config import Rates
from pantograph_control.nodes import conversions as cv
from pantograph_control.core.control_loop import control_period_ns
from pantograph_control.nodes.diagnostics import status_array
from pantograph_control.nodes.parameters import ParameterManager, schema_for
from pantograph_control.nodes.runtime import run_node
from pantograph_control.nodes.qos import CLOCK_MODES, topic_qos
from pantograph_control.core.setpoints import SetpointWindow

__all__ = ["TrajectoryConfig", "build_trajectory_config", "window_at", "TrajectoryNode", "main"]

DEFAULT_NAMESPACE = "pantograph"


@dataclass(frozen=True)
class TrajectoryConfig:
    """Validated configuration of the trajectory node."""

    trajectory: Any
    rates: Rates
    period_ns: int
    window_points: int
    publish_hz: float
    start_delay_s: float
    kinematics: Any = None


def build_trajectory_config(document: Mapping[str, Any]) -> TrajectoryConfig:
    """Build the trajectory (the core checks the workspace) and the window layout.

    Raises
    ------
    ConfigError, WorkspaceError
        With the core's reason.
    """
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.settings import Settings
    from pantograph_control.core.trajectories import make_trajectory

    s = Settings.from_document(document)
    kinematics = PantographKinematics(s.geometry)
    trajectory = make_trajectory(s.trajectory.name, s.trajectories, kinematics)
    points = int(round(s.trajectory.window_s * s.rates.control_hz)) + 1
    return TrajectoryConfig(trajectory, s.rates, control_period_ns(s.rates.control_hz), points,
                            s.trajectory.publish_hz, s.trajectory.start_delay_s, kinematics)


def window_at(config: TrajectoryConfig, first_index: int, epoch_ns: int) -> SetpointWindow:
    """The window of grid points ``first_index ...`` (``t_k = k T``), stamped from ``epoch_ns``.

    Sampled with the core's vectorised ``sample_many`` at ``t_k = k * (1 / control_hz)``,
    the same floats as the in-process loop.
    """
    k = np.arange(first_index, first_index + config.window_points)
    t = k * (1.0 / config.rates.control_hz)
    q, qd, qdd = config.trajectory.sample_many(t)
    return SetpointWindow(epoch_ns + k * config.period_ns, q, qd, qdd)


class TrajectoryNode(Node):
    """Publishes setpoint windows on ``trajectory`` (reliable, transient local).

    Parameters
    ----------
    defaults : dict, optional
        Nested parameter defaults (default: the package's YAML).
    **kwargs
        Passed to ``rclpy.node.Node``.
    """

    def __init__(self, defaults=None, **kwargs):
        kwargs.setdefault("namespace", DEFAULT_NAMESPACE)
        super().__init__("trajectory_node", **kwargs)
        self.params = ParameterManager(
            self, schema_for("trajectory_node", defaults), build_trajectory_config, self._commit
        )
        self.config: TrajectoryConfig = self.params.snapshot
        self.clock_mode = self.get_parameter("clock_mode").value
        if self.clock_mode not in CLOCK_MODES:
            raise ValueError(f"clock_mode must be one of {CLOCK_MODES}, got {self.clock_mode!r}")
        qos = topic_qos(self.clock_mode)
        self.pub = self.create_publisher(JointTrajectory, "trajectory", qos.trajectory)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos.diagnostics)
        self.windows = 0
        self.refused_windows = 0
        self.last_refusal = ""
        self._last_first_ns: int | None = None
        if self.clock_mode == "lockstep":
            self.epoch_ns = 0
            self.create_subscription(Clock, "/clock", self._on_clock, qos.clock)
            self._publish_window(0)
        else:
            # t = 0 is fixed once a controller subscribes (see _on_timer).
            self.epoch_ns = None
            self.create_timer(1.0 / self.config.publish_hz, self._on_timer)
        self.create_timer(self.get_parameter("diagnostics_period_s").value, self._publish_diagnostics)
        traj = self.config.trajectory
        self.get_logger().info(
            f"streaming '{traj.name}' ({traj.duration_s} s of motion from t = {traj.start_time_s} s), "
            f"windows of {self.config.window_points} points, clock_mode={self.clock_mode}"
        )

    def _commit(self, config: TrajectoryConfig, names) -> None:
        # Settable parameters (window length, trajectory shapes) apply from the next window.
        self.config = config
        self.get_logger().info(f"parameters {names} accepted; used from the next window")

    def _publish_window(self, first_index: int) -> None:
        window = window_at(self.config, first_index, self.epoch_ns)
        if self.config.kinematics is not None:
            from pantograph_control.core.control_loop import window_violation

            reason = window_violation(self.config.kinematics, window)
            if reason is not None:
                self.refused_windows += 1
                self.last_refusal = reason
                self.get_logger().error(f"window not published: {reason}", throttle_duration_sec=1.0)
                return
        self.pub.publish(cv.window_to_msg(window))
        self._last_first_ns = window.start_ns
        self.windows += 1

    def _on_timer(self) -> None:
        now = self.get_clock().now().nanoseconds
        if self.epoch_ns is None:
            # Real time: start the clock of the trajectory only once a subscriber (the
            # controller) is matched, so slow discovery cannot make it join a trajectory that
            # is already moving; t = 0 is start_delay_s later, on a whole control period.
            if self.pub.get_subscription_count() == 0:
                return
            delay_ns = int(round(self.config.start_delay_s * 1e9))
            self.epoch_ns = ((now + delay_ns) // self.config.period_ns) * self.config.period_ns
            self.get_logger().info(f"subscriber matched: trajectory t = 0 in {self.config.start_delay_s} s")
        # The window starts at the grid point at or before now: the current tick is covered.
        self._publish_window((now - self.epoch_ns) // self.config.period_ns)

    def _on_clock(self, msg: Clock) -> None:
        now = cv.time_to_ns(msg.clock)
        half = (self.config.window_points - 1) * self.config.period_ns // 2
        if self._last_first_ns is None or now >= self._last_first_ns + half:
            self._publish_window(now // self.config.period_ns)

    def _publish_diagnostics(self) -> None:
        traj = self.config.trajectory
        values = {"trajectory": traj.name, "clock_mode": self.clock_mode, "windows": self.windows,
                  "window_points": self.config.window_points,
                  "epoch_ns": "waiting for a subscriber" if self.epoch_ns is None else self.epoch_ns,
                  "refused_windows": self.refused_windows, "last_refusal": self.last_refusal}
        level, message = ("ERROR", f"refusing windows: {self.last_refusal}") if self.refused_windows else (
            "OK", f"streaming {traj.name}")
        self.pub_diag.publish(status_array(self.get_clock().now().to_msg(),
                                           f"{self.get_namespace().strip('/')}/trajectory_node".strip("/"),
                                           "pantograph", level, message, values))


def main(args=None) -> int:
    """Entry point of ``ros2 run pantograph_control trajectory_node``."""
    return run_node(TrajectoryNode, "trajectory_node", args)


if __name__ == "__main__":
    sys.exit(main())
