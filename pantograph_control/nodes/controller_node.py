"""The controller node: runs the selected controller on the measured joint states.

Topics (namespace ``/pantograph`` by default, see docs/ros_interface.md):
subscribes ``joint_states`` and ``trajectory``; publishes ``force_command``,
``desired_end_effector``, ``actual_end_effector``, ``tracking_error`` and
``/diagnostics``.

Clock modes:

* ``realtime``: ``realtime.trigger`` chooses when a command is computed.
  ``state`` (default): each joint state is answered at its arrival, with the
  setpoint of the state's own time (as in lockstep); a wall-clock watchdog
  timer (``realtime.watchdog_period_s``) only checks for stale states. This
  removes the timer-phase wait (up to one period) and one executor wake-up
  per period. ``timer``: a wall-clock timer at ``rates.control_hz`` takes the
  newest joint state and the setpoint of the tick's own time (the earlier
  design). Either way the command is stamped with the state's stamp, so the
  plant can tell stale commands and measure the loop latency, and a stale
  state (older than ``state_timeout_s``) stops the commanding without
  integrator wind-up. ``monitor_decimation`` publishes the monitoring topics
  (desired/actual end effector, tracking error) every N-th command only.
* ``lockstep``: one command per received joint state, computed with the
  setpoint of the state's time and stamped with it. A state no setpoint covers
  yet is kept until the trajectory window arrives. A repeated state (the plant
  re-sends when a command was lost at start-up) is answered with the cached
  command, so the run stays deterministic.

Run: ``ros2 run pantograph_control controller_node --ros-args --params-file config/pantograph.yaml``
or ``python -m pantograph_control.nodes.controller_node --ros-args ...``.
"""

from __future__ import annotations

import sys

import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from geometry_msgs.msg import PointStamped, Vector3Stamped
from diagnostic_msgs.msg import DiagnosticArray

from pantograph_control.nodes import conversions as cv
from pantograph_control.core.control_loop import ControlLoop, build_controller_config
from pantograph_control.nodes.diagnostics import LatencyMonitor, PeriodMonitor, StampGapMonitor, status_array
from pantograph_control.nodes.parameters import ParameterManager, schema_for
from pantograph_control.nodes.runtime import run_node
from pantograph_control.nodes.qos import CLOCK_MODES, topic_qos
from pantograph_control.core.settings import REALTIME_TRIGGERS

__all__ = ["ControllerNode", "main"]

DEFAULT_NAMESPACE = "pantograph"


class ControllerNode(Node):
    """ROS shell around :class:`~pantograph_control.core.control_loop.ControlLoop`.

    Parameters
    ----------
    defaults : dict, optional
        Nested parameter defaults (default: the package's YAML).
    **kwargs
        Passed to ``rclpy.node.Node`` (``namespace``, ``parameter_overrides``,
        ``context``, ...).
    """

    def __init__(self, defaults=None, **kwargs):
        kwargs.setdefault("namespace", DEFAULT_NAMESPACE)
        super().__init__("controller_node", **kwargs)
        self.params = ParameterManager(
            self, schema_for("controller_node", defaults), build_controller_config, self._commit
        )
        config = self.params.snapshot
        self.clock_mode = self.get_parameter("clock_mode").value
        if self.clock_mode not in CLOCK_MODES:
            raise ValueError(f"clock_mode must be one of {CLOCK_MODES}, got {self.clock_mode!r}")
        self.lockstep = self.clock_mode == "lockstep"
        self.loop = ControlLoop(config, hold_when_uncovered=not self.lockstep)
        self.period_ns = config.period_ns
        # Node-level parameters of the shared schema (nodes/parameters.py, NODE_PARAMETERS).
        self.trigger = self.get_parameter("realtime.trigger").value
        if self.trigger not in REALTIME_TRIGGERS:
            raise ValueError(f"realtime.trigger must be one of {REALTIME_TRIGGERS}, got {self.trigger!r}")
        watchdog_s = self.get_parameter("realtime.watchdog_period_s").value
        self.monitor_decimation = self.get_parameter("monitor_decimation").value
        self.design_delay_periods = self.get_parameter("realtime.design_delay_periods").value
        self._monitor_count = 0
        qos = topic_qos(self.clock_mode)

        self.pub_force = self.create_publisher(JointState, "force_command", qos.force_command)
        self.pub_desired = self.create_publisher(PointStamped, "desired_end_effector", qos.monitor)
        self.pub_actual = self.create_publisher(PointStamped, "actual_end_effector", qos.monitor)
        self.pub_error = self.create_publisher(Vector3Stamped, "tracking_error", qos.monitor)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos.diagnostics)
        self.create_subscription(JointState, "joint_states", self._on_state, qos.joint_states)
        self.create_subscription(JointTrajectory, "trajectory", self._on_trajectory, qos.trajectory)

        # Latest state (real time) or the state waiting for a setpoint (lockstep).
        self._state = None  # (stamp_ns, q, qd, arrival wall ns)
        self._last_answer = None  # lockstep: (stamp_ns, force message) for a repeated state
        self.counters = dict(commands=0, rejected_states=0, rejected_windows=0, stale_ticks=0,
                             no_setpoint_ticks=0, saturated_ticks=0, holding_ticks=0, repeats=0)
        self.status = "waiting for joint states"
        self._wall = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
        self.monitor = PeriodMonitor(self.period_ns)  # real time: interval between commands
        self.state_gaps = StampGapMonitor(self.period_ns)  # real time: states never answered
        self.state_age = LatencyMonitor()  # real time: state stamp -> command published [ns]
        if not self.lockstep:
            if self.trigger == "timer":
                # The control tick: wall-clock timer at the control rate.
                self.timer = self.create_timer(self.period_ns * 1e-9, self._on_tick)
            else:
                # Commands are computed at each state's arrival; this only watches for stale states.
                self.timer = self.create_timer(watchdog_s, self._on_watchdog, clock=self._wall)
        self.create_timer(self.get_parameter("diagnostics_period_s").value, self._publish_diagnostics,
                          clock=self._wall)
        self.get_logger().info(
            f"controller '{config.name}' at {config.rates.control_hz} Hz, clock_mode={self.clock_mode}"
            + ("" if self.lockstep else f", trigger={self.trigger}, design delay {self.design_delay_periods} period(s)")
        )

    # -- parameters
    def _commit(self, config, names) -> None:
        """Hand a validated configuration to the loop; it takes effect at the next tick."""
        self.loop.reconfigure(config)
        self.get_logger().info(f"parameters {names} accepted; controller '{config.name}' from the next tick")

    # -- inputs
    def _on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            self.loop.add_window(cv.msg_to_window(msg))
        except ValueError as exc:  # cv.ConversionError, control_loop.SetpointRefused (outside the workspace)
            self.counters["rejected_windows"] += 1
            self.get_logger().warning(f"refused trajectory window: {exc}", throttle_duration_sec=1.0)
            return
        if self.lockstep and self._state is not None:
            self._lockstep_answer()

    def _on_state(self, msg: JointState) -> None:
        try:
            stamp_ns, q, qd = cv.parse_joint_state(msg)
        except cv.ConversionError as exc:
            self.counters["rejected_states"] += 1
            self.get_logger().warning(f"refused joint state: {exc}", throttle_duration_sec=1.0)
            return
        if not self.lockstep:
            arrived = self._wall.now().nanoseconds
            self._state = (stamp_ns, q, qd, arrived)
            self.loop.plant_braked = cv.plant_braked(msg)  # braked robot: restart from it (docs/reliability.md)
            if self.trigger == "state":
                self._realtime_answer(arrived)
            return
        if self._last_answer is not None and stamp_ns <= self._last_answer[0]:
            # The plant re-sent a state we already answered: repeat the answer, compute nothing.
            if stamp_ns == self._last_answer[0]:
                self.counters["repeats"] += 1
                self.pub_force.publish(self._last_answer[1])
            return
        self._state = (stamp_ns, q, qd, 0)
        self._lockstep_answer()

    # -- ticks
    def _lockstep_answer(self) -> None:
        stamp_ns, q, qd, _ = self._state
        out = self.loop.step(stamp_ns, q, qd)
        if out is None:
            self.status = "waiting for a setpoint covering the state's time"
            return  # answered when the window arrives (_on_trajectory)
        self._state = None
        msg = self._publish(stamp_ns, stamp_ns, out)
        self._last_answer = (stamp_ns, msg)

    def _stale(self, now_wall: int) -> bool:
        """True (and commanding suspended) if the newest state is older than ``state_timeout_s``."""
        state = self._state
        if state is None:
            self.status = "waiting for joint states"
            return True
        if now_wall - state[3] > self.loop.config.state_timeout_s * 1e9:
            # Stale state: stop commanding (the plant's watchdog brakes) and restart fresh later.
            if self.status != "joint states stale":
                self.get_logger().warning("joint states stale: commanding stopped")
            self.status = "joint states stale"
            self.counters["stale_ticks"] += 1
            self.loop.suspend()
            return True
        return False

    def _realtime_answer(self, now_wall: int) -> None:
        """Trigger 'state': answer the state that just arrived, with the setpoint of its time."""
        stamp_ns, q, qd, _ = self._state
        if self.state_gaps.seen(stamp_ns):
            return  # not newer than the last state answered (reordered or repeated): nothing to do
        self.monitor.tick(now_wall)
        out = self.loop.step(stamp_ns, q, qd)
        if out is None:
            self.status = self.loop.idle_reason()  # e.g. "waiting for a trajectory"
            self.counters["no_setpoint_ticks"] += 1
            return
        self._publish(stamp_ns, stamp_ns, out)
        self.state_age.add(self.get_clock().now().nanoseconds - stamp_ns)

    def _on_watchdog(self) -> None:
        """Trigger 'state': the watchdog only detects stale (or missing) joint states."""
        self._stale(self._wall.now().nanoseconds)

    def _on_tick(self) -> None:
        now_wall = self._wall.now().nanoseconds
        self.monitor.tick(now_wall)
        if self._stale(now_wall):
            return
        stamp_ns, q, qd, _ = self._state
        self.state_gaps.seen(stamp_ns)
        tick_ns = self.get_clock().now().nanoseconds
        out = self.loop.step(tick_ns, q, qd)
        if out is None:
            self.status = self.loop.idle_reason()  # e.g. "waiting for a trajectory"
            self.counters["no_setpoint_ticks"] += 1
            return
        self._publish(stamp_ns, tick_ns, out)
        self.state_age.add(self.get_clock().now().nanoseconds - stamp_ns)

    def _publish(self, command_stamp_ns: int, tick_ns: int, out):
        self.status = "holding the last setpoint" if out.holding else "tracking"
        self.counters["commands"] += 1
        self.counters["saturated_ticks"] += int(out.saturated)
        self.counters["holding_ticks"] += int(out.holding)
        msg = cv.force_command_msg(command_stamp_ns, out.force_N)
        self.pub_force.publish(msg)  # first: the monitoring messages must not delay the command
        self._monitor_count += 1
        if self._monitor_count >= self.monitor_decimation:
            self._monitor_count = 0
            self.pub_desired.publish(cv.point_msg(tick_ns, out.E_desired_m))
            self.pub_actual.publish(cv.point_msg(tick_ns, out.E_m))
            self.pub_error.publish(cv.vector_msg(tick_ns, out.error_m))
        return msg

    def _publish_diagnostics(self) -> None:
        now = self._wall.now().nanoseconds
        values = {"controller": self.loop.config.name, "clock_mode": self.clock_mode,
                  "state": self.status, "switches": self.loop.switches}
        level = "OK" if self.status in ("tracking", "holding the last setpoint") else "WARN"
        if not self.lockstep:
            values["trigger"] = self.trigger
            values["design_delay_periods"] = self.design_delay_periods
            values.update(self.monitor.report(now))
            values.update(self.state_gaps.report())
            values.update(self.state_age.report("state_to_command"))
            degraded = self.degraded_reason(values)
            values["degraded"] = degraded or "no"
            if degraded and level == "OK":
                level = "WARN"
        values.update(self.counters)
        values.update(self.loop.safety_report())  # clamped setpoints, rejoins, last refusal
        message = self.status
        if values.get("degraded", "no") != "no":
            message += f"; degraded loop: {values['degraded']}"
        self.pub_diag.publish(status_array(self.get_clock().now().to_msg(),
                                           f"{self.get_namespace().strip('/')}/controller_node".strip("/"),
                                           "pantograph", level, message, values))

    def degraded_reason(self, values) -> str:
        """Why the real-time loop is degraded over the last report window ('' if it is not).

        Degraded: fewer than 90 % of the plant's states answered, or a median
        state-to-command latency above ``max(d - 1, 1)`` control periods, ``d`` =
        ``realtime.design_delay_periods`` (the plant applies a command at its next
        tick, one more period; see docs/tuning.md, real time).
        """
        reasons = []
        answered = values.get("states_answered_fraction")
        if answered is not None and answered < 0.9:
            reasons.append(f"{100 * answered:.0f} % of the states answered")
        p50 = values.get("state_to_command_p50_ms")
        if p50 is not None and p50 > max(self.design_delay_periods - 1, 1) * 1e-6 * self.period_ns:
            reasons.append(f"state-to-command latency p50 {p50:.2f} ms")
        return ", ".join(reasons)


def main(args=None) -> int:
    """Entry point of ``ros2 run pantograph_control controller_node``."""
    return run_node(ControllerNode, "controller_node", args)


if __name__ == "__main__":
    sys.exit(main())
