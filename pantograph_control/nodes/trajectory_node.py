"""The trajectory node: streams the setpoint windows (``JointTrajectory``) of one trajectory by the rules of
:class:`~pantograph_control.core.setpoint_stream.SetpointStream`; commands: :mod:`pantograph_control.nodes.commands`."""

from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import JointTrajectory

from pantograph_control.core.run_summary import phrase
from pantograph_control.core.setpoint_stream import SetpointStream, TrajectoryConfig, build_trajectory_config
from pantograph_control.core.setpoints import SetpointRefused
from pantograph_control.nodes import conversions as cv
from pantograph_control.nodes.commands import CommandInterface
from pantograph_control.nodes.diagnostics import LoopHealth, status_array, timed_tick
from pantograph_control.nodes.parameters import ParameterManager, schema_for
from pantograph_control.nodes.runtime import run_node
from pantograph_control.nodes.qos import topic_qos

__all__ = ["TrajectoryNode", "main"]


class TrajectoryNode(Node):
    """Publishes setpoint windows on ``trajectory``; ``defaults``: nested parameter defaults (default: the
    package's YAML), ``kwargs`` go to ``rclpy.node.Node``."""

    def __init__(self, defaults=None, **kwargs):
        kwargs.setdefault("namespace", "pantograph")
        super().__init__("trajectory_node", **kwargs)
        self.params = ParameterManager(self, schema_for("trajectory_node", defaults), build_trajectory_config,
                                       self._commit)
        self.clock_mode = self.params.settings.clock_mode
        self.stream = SetpointStream(self.params.snapshot, lockstep=self.clock_mode == "lockstep")
        self._window_listener = None  # composed, real time: the in-process controller's window input
        self.health = LoopHealth(self.get_logger(), int(1e9 / self.stream.config.publish_hz))
        self._clock_ns = 0  # lockstep: the newest /clock
        qos = topic_qos(self.clock_mode)
        self.pub = self.create_publisher(JointTrajectory, "trajectory", qos.trajectory)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos.diagnostics)
        if self.clock_mode == "lockstep":
            self.create_subscription(Clock, "/clock", self._on_clock, qos.clock)
            self._publish_window(0)
        else:
            self.create_timer(1.0 / self.stream.config.publish_hz, self._on_timer)
        self.create_timer(self.params.settings.diagnostics_period_s, self._publish_diagnostics)
        self.commands = CommandInterface(self)  # joint_trajectory, goal, cartesian_trajectory; motion_state
        config = self.stream.config
        self.get_logger().info(
            f"streaming '{config.trajectory.name}' ({config.trajectory.duration_s} s of motion from "
            f"t = {config.trajectory.start_time_s} s), windows of {config.window_points} points, "
            f"clock_mode={self.clock_mode}"
        )

    @property
    def config(self) -> TrajectoryConfig:
        """The configuration in use."""
        return self.stream.config

    def _commit(self, config: TrajectoryConfig, names) -> None:
        self.commands.reconfigured(config)
        self.stream.reconfigure(config)
        self.get_logger().info(f"parameters {names} accepted; used from the next window")

    def hand_windows_to(self, on_window) -> None:
        """Composed, real time: each window to ``on_window(window)``; the ``trajectory`` topic then only while
        someone else subscribes (the message would hold the loop's GIL)."""
        self._window_listener = on_window

    def _publish_window(self, first_index: int | None) -> None:
        if first_index is None:
            return
        try:
            window = self.stream.window(first_index)
        except SetpointRefused as exc:
            self.get_logger().error(f"window not published: {exc}", throttle_duration_sec=1.0)
            return
        if self._window_listener is not None:
            self._window_listener(window)
        if self._window_listener is None or self.pub.get_subscription_count() > 0:
            self.pub.publish(cv.window_to_msg(window))

    @timed_tick
    def _on_timer(self) -> None:
        now = self.get_clock().now().nanoseconds
        if self.stream.epoch_ns is None:
            if self._window_listener is None and self.pub.get_subscription_count() == 0:
                return  # t = 0 is fixed only once a controller subscribes (or is handed the windows)
            self.stream.start(now)
            self.get_logger().info(f"subscriber matched: trajectory t = 0 in {self.config.start_delay_s} s")
        self._publish_window(self.stream.realtime_index(now))

    @timed_tick
    def _on_clock(self, msg: Clock) -> None:
        self._clock_ns = cv.time_to_ns(msg.clock)
        self._publish_window(self.stream.lockstep_index(self._clock_ns))

    @property
    def windows_in_process(self) -> bool:
        """True once :meth:`hand_windows_to` gave the windows to a controller in the process."""
        return self._window_listener is not None

    def now_ns(self) -> int:
        """Now on the stream's clock [ns]: the newest ``/clock`` in lockstep, the ROS clock in real time."""
        return self._clock_ns if self.clock_mode == "lockstep" else self.get_clock().now().nanoseconds

    def publish_window_now(self) -> None:
        """Publish the window from the current grid point at once (an accepted command changed the plan)."""
        if self.stream.epoch_ns is not None:
            self._publish_window((self.now_ns() - self.stream.epoch_ns) // self.config.period_ns)

    def _publish_diagnostics(self) -> None:
        level, message, values = self.stream.diagnostics()
        values.update(clock_mode=self.clock_mode, **self.health.report(), **self.commands.diagnostic_values())
        self.pub_diag.publish(status_array(self.get_clock().now().to_msg(), self.get_namespace(), "trajectory_node",
                                           level, message, values))

    def run_summary(self) -> tuple[bool, str]:
        """``(degraded during the run, one line)``: commands accepted and refused, windows refused, overloads."""
        commander = self.commands.commander
        parts = [phrase("goals", goals_accepted=commander.accepted, goals_refused=commander.refused),
                 phrase("windows", windows_refused=self.stream.refused_windows)]
        return self.health.run_summary(parts)


def main(args=None) -> int:
    """Entry point of ``ros2 run pantograph_control trajectory_node``."""
    return run_node(TrajectoryNode, "trajectory_node", args)


if __name__ == "__main__":
    sys.exit(main())
