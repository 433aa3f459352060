"""The controller node: the selected controller on the measured joint states (topics, ``realtime.trigger``:
docs/ros_interface.md; the rules: :class:`~pantograph_control.core.supervisor.ControllerSupervisor`)."""

from __future__ import annotations

import collections
import sys
import threading
import time
import uuid

import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from geometry_msgs.msg import PointStamped, Vector3Stamped
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64MultiArray

from pantograph_control.core.control_loop import ControlLoop, build_controller_config
from pantograph_control.core.gain_schedule import DelayGainSchedule, load_delay_schedule
from pantograph_control.core.loop_health import LatencyMonitor, PeriodMonitor, StampGapMonitor
from pantograph_control.core.run_summary import TrackingErrorStats, phrase
from pantograph_control.core.schema import ConfigError
from pantograph_control.core.supervisor import REPEAT, TRACKING_STATES, ControllerSupervisor, degraded_reason
from pantograph_control.nodes import conversions as cv
from pantograph_control.nodes.diagnostics import LoopHealth, status_array, timed_tick
from pantograph_control.nodes.parameters import ParameterManager, schema_for
from pantograph_control.nodes.runtime import SubscribedGate, locked, log_at, run_node
from pantograph_control.nodes.qos import topic_qos
from pantograph_sim.plant_loop import plant_braked

__all__ = ["ControllerNode", "main"]


class ControllerNode(Node):
    """ROS shell around :class:`~pantograph_control.core.supervisor.ControllerSupervisor`; ``defaults``:
    nested parameter defaults (default: the package's YAML)."""

    def __init__(self, defaults=None, **kwargs):
        kwargs.setdefault("namespace", "pantograph")
        super().__init__("controller_node", **kwargs)
        self.params = ParameterManager(self, schema_for("controller_node", defaults), build_controller_config,
                                       self._commit)
        config, s = self.params.snapshot, self.params.settings
        self.clock_mode = s.clock_mode
        self.lockstep = self.clock_mode == "lockstep"
        self.loop = ControlLoop(config, hold_when_uncovered=not self.lockstep)
        self.supervisor = ControllerSupervisor(self.loop, self.lockstep, warn=self.get_logger().warning)
        self.period_ns = config.period_ns
        self.trigger = s.realtime.trigger
        self.monitor_decimation = s.monitor_decimation
        self.design_delay_periods = s.realtime.design_delay_periods
        self._monitor_count = 0
        self._apply_command = None  # composed, real time: the plant's in-process command input
        # Composed, real time: screened windows for the next tick to merge (the newest 0.4 s at 20 Hz).
        self._windows = collections.deque(maxlen=8)
        self.lock = threading.RLock()  # composed, real time: the plant's, shared with its clock thread
        self._create_topics(topic_qos(self.clock_mode), s.interop)
        self._wall = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
        self.monitor = PeriodMonitor(self.period_ns)  # real time: interval between commands
        self.state_gaps = StampGapMonitor(self.period_ns)  # real time: states never answered
        self.state_age = LatencyMonitor()  # real time: state stamp -> command out (published, or handed over) [ns]
        self.health = LoopHealth(self.get_logger(), self.period_ns,
                                 None if self.lockstep else s.overload.overrun_fraction,
                                 s.overload.unanswered_fraction, s.overload.recovery_s)
        self.schedule = None if self.lockstep or not s.realtime.gain_schedule else self._gain_schedule(config, s)
        if not self.lockstep:  # trigger 'timer': the control tick; 'state': a watchdog for stale states only
            self.timer = (self.create_timer(self.period_ns * 1e-9, self._on_tick) if self.trigger == "timer" else
                          self.create_timer(s.realtime.watchdog_period_s, self._on_watchdog, clock=self._wall))
        self.create_timer(s.diagnostics_period_s, self._publish_diagnostics, clock=self._wall)
        self.get_logger().info(
            f"controller '{config.name}' at {config.settings.rates.control_hz} Hz, clock_mode={self.clock_mode}"
            + ("" if self.lockstep else f", trigger={self.trigger}, design delay {self.design_delay_periods} period(s)")
        )

    def _create_topics(self, qos, interop) -> None:
        """The publishers and the two subscriptions (``interop``: the ros2_control options)."""
        self.pub_force = self.create_publisher(JointState, "force_command", qos.force_command)
        self._command_msg = cv.JointStateWriter()
        # The source identity the plant's one-source rule reads (pantograph_sim/command_source.py).
        self._command_msg.msg.header.frame_id = f"{self.get_fully_qualified_name()}#{uuid.uuid4().hex[:8]}"
        self._joint_map = cv.JointMap(interop)
        # Reliable depth 10, as the forward_command_controller's subscription (SystemDefaultsQoS).
        self.pub_effort = (self.create_publisher(Float64MultiArray, interop.effort_commands_topic, 10)
                           if interop.effort_commands_topic else None)
        self._parse_state = self._joint_map.parse_state if interop.joint_states_topic else cv.parse_joint_state
        # (publisher, reused message, real time: published only while read, StepOutput field)
        self._monitors = [(pub := self.create_publisher(kind, topic, qos.monitor), cv.PointWriter(kind),
                           None if self.lockstep else SubscribedGate(pub), field)
                          for topic, kind, field in (("desired_end_effector", PointStamped, "E_desired_m"),
                                                     ("actual_end_effector", PointStamped, "E_m"),
                                                     ("tracking_error", Vector3Stamped, "error_m"))]
        self.pub_payload = self.create_publisher(Vector3Stamped, "payload_estimate", qos.monitor)
        self._payload_msg = cv.PointWriter(Vector3Stamped)
        # The live view's input: the answered state and its command, only while someone reads it.
        self.pub_answered = self.create_publisher(JointState, "answered_state", qos.answered_state)
        self._answered_gate = SubscribedGate(self.pub_answered)
        self._answered_msg = cv.JointStateWriter()
        self.tracking = TrackingErrorStats()  # max and RMS |E_des - E| of the monitoring samples (run summary)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos.diagnostics)
        self._state_subscription = self.create_subscription(
            JointState, interop.joint_states_topic or "joint_states", self._on_state, qos.joint_states)
        self._trajectory_subscription = self.create_subscription(JointTrajectory, "trajectory",
                                                                 self._on_trajectory, qos.trajectory)

    def _gain_schedule(self, config, s):
        """Real time, ``realtime.gain_schedule``: the stacks per measured loop delay, or None (logged)."""
        try:
            gains = load_delay_schedule(control_hz=config.settings.rates.control_hz)
        except ConfigError as exc:  # e.g. a lower rate's overlay: no schedule designed for it
            self.get_logger().warning(f"no gain schedule: {exc}")
            return None
        return DelayGainSchedule(
            build_controller_config, s, gains, self.design_delay_periods,
            s.realtime.gain_schedule_hold_s, self.period_ns,
            max_gap_periods=max(1, config.state_timeout_ns // self.period_ns))

    @locked
    def _commit(self, config, names) -> None:
        """Hand a validated configuration (its stack built) to the loop for the next tick; with the gain
        schedule, its stacks are rebuilt from the new values (docs/reliability.md)."""
        text = f"parameters {names} accepted; controller '{config.name}' from the next tick"
        if self.schedule is not None:
            config = self.schedule.rebuild(config.settings, base_config=config)
            text += self.schedule.gains_note(config.name, names)
        self.loop.reconfigure(config)
        self.get_logger().info(text)

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            self.on_window(cv.msg_to_window(msg))
        except cv.ConversionError as exc:
            self._refuse_window(exc)

    def on_window(self, window) -> None:
        """A setpoint window from ``trajectory`` or handed over, screened before the lock; composed in real
        time queued for the next tick (which holds the plant's lock), otherwise merged now."""
        screened = self.loop.screen(window)
        if self._apply_command is not None:
            self._windows.append(screened)  # deque: atomic between the threads
            return
        with self.lock:
            self._merge_window(screened)

    def _merge_window(self, screened) -> None:
        try:
            self._send(self.supervisor.window(screened))
        except ValueError as exc:  # control_loop.SetpointRefused (outside the workspace)
            self._refuse_window(exc)

    def _merge_queued_windows(self) -> None:
        """Composed, real time (under the lock): the windows handed over since the last tick, in order."""
        while self._windows:
            self._merge_window(self._windows.popleft())

    def _refuse_window(self, exc: ValueError) -> None:
        self.supervisor.refused_window()
        self.get_logger().warning(f"refused trajectory window: {exc}", throttle_duration_sec=1.0)

    @locked
    def _on_state(self, msg: JointState) -> None:
        try:
            stamp_ns, q, qd = self._parse_state(msg)
        except cv.ConversionError as exc:
            self.supervisor.refused_state()
            self.get_logger().warning(f"refused joint state: {exc}", throttle_duration_sec=1.0)
            return
        if self.lockstep:
            self._lockstep_state(stamp_ns, q, qd)
            return
        # A ros2_control robot's efforts say nothing of a brake: only the package's plant's do.
        self.on_plant_state(stamp_ns, q, qd, self._parse_state is cv.parse_joint_state and plant_braked(msg.effort))

    @timed_tick
    def _lockstep_state(self, stamp_ns: int, q, qd) -> None:
        """Lockstep: answer a state (this mode's tick)."""
        self._send(self.supervisor.lockstep_state(stamp_ns, q, qd))

    @timed_tick
    @locked
    def on_plant_state(self, stamp_ns: int, q, qd, braked: bool) -> None:
        """A real-time state [ns, m, m/s]: from ``joint_states``, or handed over in the process (composed)."""
        arrived = time.monotonic_ns()  # self._wall's clock (steady), without building a Time (~10 us)
        self._merge_queued_windows()
        self.supervisor.realtime_state(stamp_ns, q, qd, arrived, braked)
        if self.trigger == "state" and self._new_state(stamp_ns):  # not older than the last answered
            self.monitor.tick(arrived)
            self._send(self.supervisor.answer_newest())

    def _new_state(self, stamp_ns: int) -> bool:
        """Count a state about to be answered, and the states skipped before it; False if it is not newer."""
        if self.state_gaps.seen(stamp_ns):
            return False
        self.health.states(1, self.state_gaps.last_skipped)
        return True

    def hand_commands_to(self, apply_command, lock) -> None:
        """Composed, real time: give each command to ``apply_command(stamp_ns, force_N)`` under the plant's
        ``lock``; states and windows then come through :meth:`on_plant_state` and :meth:`on_window` only."""
        self._apply_command = apply_command
        self.lock = lock
        self.destroy_subscription(self._state_subscription)
        self.destroy_subscription(self._trajectory_subscription)

    @locked
    def _on_watchdog(self) -> None:
        """Trigger 'state': the watchdog only detects stale (or missing) joint states."""
        self.supervisor.stale(self._wall.now().nanoseconds)

    @timed_tick
    @locked
    def _on_tick(self) -> None:
        """Trigger 'timer': answer the newest state with the setpoint of the tick's time."""
        now_wall = self._wall.now().nanoseconds
        self._merge_queued_windows()
        self.monitor.tick(now_wall)
        if not self.supervisor.stale(now_wall):
            self._new_state(self.supervisor.newest_stamp_ns)
            self._send(self.supervisor.answer_newest(self.get_clock().now().nanoseconds))

    def _send(self, answer) -> None:
        """Publish an :class:`~pantograph_control.core.supervisor.Answer` (None: nothing to publish)."""
        if answer is None:
            return
        if answer is REPEAT:  # lockstep: the last command again (the writer's message holds it)
            self.pub_force.publish(self._command_msg.msg)
            if self.pub_effort is not None:
                self.pub_effort.publish(self._joint_map.last_commands)
            return
        out = answer.output
        if self._apply_command is not None:  # composed: the command reaches the plant here, the topic is a copy
            self._apply_command(answer.command_stamp_ns, out.force_N)
            self._command_out(answer.command_stamp_ns)
        # First: the monitoring messages must not delay the command.
        self.pub_force.publish(self._command_msg.command(answer.command_stamp_ns, out.force_N))
        if self.pub_effort is not None:
            self.pub_effort.publish(self._joint_map.commands(out.force_N))
        if self._apply_command is None:
            self._command_out(answer.command_stamp_ns)
        self._monitor_count += 1
        if self._monitor_count >= self.monitor_decimation:
            self._monitor_count = 0
            for pub, writer, gate, field in self._monitors:  # E and E_des are computed here, when read
                if gate is None or gate.open():
                    pub.publish(writer.write(answer.tick_ns, getattr(out, field)))
            self.tracking.add(out.error_m)
            if self._answered_gate.open():
                self.pub_answered.publish(self._answered_msg.answered(answer.tick_ns, out.q_m, out.force_N))
            if (p := self.loop.payload_estimate()) is not None:  # x, y, z: estimate, its std, the model's [kg]
                self.pub_payload.publish(self._payload_msg.write(answer.tick_ns, (p.estimate_kg, p.std_kg,
                                                                                  p.applied_kg)))

    def _command_out(self, stamp_ns: int) -> None:
        """Real time, a command out: its state's age [ns] and, with the gain schedule, the delay it acts after."""
        if self.lockstep:
            return
        clock = self.get_clock()  # ROS time: the system clock unless simulated time drives it
        age_ns = (clock.now().nanoseconds if clock.ros_time_is_active else time.time_ns()) - stamp_ns
        self.state_age.add(age_ns)
        if self.schedule is None:
            return
        acts_after = self.schedule.delay.acts_after_periods(age_ns, handed_over=self._apply_command is not None)
        switch = self.schedule.answer(stamp_ns, acts_after)
        if switch is not None:
            d, config = switch
            self.loop.reconfigure(config)  # prebuilt: a reference; the loop's handover makes it bumpless
            text = f"loop delay {d} periods measured: gains for d = {d}"
            log_at(self.get_logger(), d > self.design_delay_periods,
                   text if d > self.design_delay_periods else text + " (the file's gains: the delay has gone)")

    def _publish_diagnostics(self) -> None:
        """Read the values under the lock; build and publish the message outside it (off the loop's path)."""
        self.pub_diag.publish(status_array(self.get_clock().now().to_msg(), self.get_namespace(), "controller_node",
                                           *self._diagnostics()))

    @locked
    def _diagnostics(self) -> tuple:
        status = self.supervisor.status
        values = {"controller": self.loop.config.name, "clock_mode": self.clock_mode,
                  "state": status, "switches": self.loop.switches}
        level = "OK" if status in TRACKING_STATES else "WARN"
        if not self.lockstep:
            values.update({"trigger": self.trigger, "design_delay_periods": self.design_delay_periods,
                           **self.monitor.report(self._wall.now().nanoseconds), **self.state_gaps.report(),
                           **self.state_age.report("state_to_command")})
            values["degraded"] = degraded_reason(values, self.design_delay_periods, self.period_ns) or "no"
            level = "WARN" if values["degraded"] != "no" else level
            if self.schedule is not None:
                values.update(self.schedule.report())
        gains = self.loop.config.settings.controller.gains()  # the active controller's (a live retune shows here)
        # Then the counters, the safety (clamped setpoints, rejoins, last refusal) and payload estimate reports.
        values.update({**self.health.report(), "K": list(gains.K), "Kp": list(gains.Kp), "Ki": list(gains.Ki),
                       **self.supervisor.counters, **self.loop.safety_report(), **self.loop.payload_report()})
        level, message = self.health.verdict(level, status)
        if not self.health.overloaded and values.get("degraded", "no") != "no":
            message += f"; degraded loop: {values['degraded']}"
        return level, message, values

    def run_summary(self) -> tuple[bool, str]:
        """``(degraded during the run, one line)``: states answered, tracking error, refusals, gain switches."""
        gaps = self.state_gaps
        total = gaps.answered_total + gaps.skipped_total
        parts = [phrase("commands", commands=self.supervisor.counters["commands"])]
        if not self.lockstep:
            parts.append(phrase("unanswered", unanswered=gaps.skipped_total, states=total)
                         + (f" ({100.0 * gaps.skipped_total / total:.1f} %)" if total else ""))
        parts.append(self.tracking.phrase())
        parts.append(phrase("windows", windows_refused=self.supervisor.counters["rejected_windows"]))
        if self.schedule is not None:
            largest = self.schedule.delay.max_d
            measured = f"largest loop delay measured {largest} periods" if largest else "no loop delay measured"
            parts.append(f"gains switched {self.schedule.switches} time(s) ({measured})")
        return self.health.run_summary(parts)


def main(args=None) -> int:
    """Entry point of ``ros2 run pantograph_control controller_node``."""
    return run_node(ControllerNode, "controller_node", args)


if __name__ == "__main__":
    sys.exit(main())
