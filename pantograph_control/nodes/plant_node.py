"""The plant node: the PyBullet pantograph on ROS topics by the rules of :class:`~pantograph_sim.plant_loop.PlantLoop`
(topics, ``interop.*``, ``command_source.*``: docs/ros_interface.md, docs/reliability.md)."""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, replace

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from pantograph_control.core.kinematics import SLIDER_JOINTS, PantographKinematics
from pantograph_control.core.loop_health import LatencyMonitor, PeriodMonitor
from pantograph_control.core.run_summary import phrase
from pantograph_control.core.setpoints import control_period_ns
from pantograph_control.core.settings import Settings
from pantograph_control.nodes import conversions as cv
from pantograph_control.nodes.diagnostics import LoopHealth, status_array, timed_tick
from pantograph_control.nodes.parameters import ParameterManager, schema_for
from pantograph_control.nodes.runtime import DeadlineThread, SubscribedGate, locked, run_node
from pantograph_control.nodes.qos import topic_qos
from pantograph_sim.command_source import ExclusiveSource, source_node
from pantograph_sim.live_view import MechanismView
from pantograph_sim.plant_loop import LoopOutput, PlantLoop, plant_braked, resolve_start_point

__all__ = ["PlantConfig", "build_plant_config", "PlantNode", "main"]


@dataclass(frozen=True)
class PlantConfig:
    """Validated configuration of the plant node: its settings, start point [m] and control period [ns]."""

    settings: Settings
    initial_q_m: np.ndarray
    period_ns: int


def build_plant_config(s: Settings) -> PlantConfig:
    """The plant node's configuration of validated settings ``s`` (WorkspaceError); the start point by
    :func:`~pantograph_sim.plant_loop.resolve_start_point`."""
    initial = resolve_start_point(s.initial_position_m, s.trajectory.name, s.trajectories,
                                  PantographKinematics(s.geometry))
    return PlantConfig(s, initial, control_period_ns(s.rates.control_hz))


class PlantNode(Node):
    """ROS shell around :class:`~pantograph_sim.plant_loop.PlantLoop`; ``defaults``: nested parameter defaults."""

    def __init__(self, defaults=None, **kwargs):
        from pantograph_sim.plant import Plant  # PyBullet: loaded with the node, not with its config

        kwargs.setdefault("namespace", "pantograph")
        super().__init__("plant_node", **kwargs)
        self._start_point_m: np.ndarray | None = None
        self.params = ParameterManager(self, schema_for("plant_node", defaults), self._build, self._commit)
        self.config = config = self.params.snapshot
        s = self.params.settings
        self._start_point_m = config.initial_q_m  # fixed (read-only inputs): a change never rebuilds it
        self.clock_mode = s.clock_mode
        self.lockstep = self.clock_mode == "lockstep"
        qos = topic_qos(self.clock_mode)
        self.plant = Plant(config.settings)
        self.plant.reset(config.initial_q_m)
        resend_ns = int(s.lockstep_resend_s * 1e9)
        self.loop = PlantLoop(self.plant, config.period_ns, lockstep=self.lockstep,
                              command_timeout_s=s.command_timeout_s, resend_after_ns=resend_ns,
                              logger=self.get_logger())
        self.monitor = PeriodMonitor(config.period_ns)
        self.tick_lateness = LatencyMonitor()  # real time: deadline -> its tick running [ns]
        self.health = LoopHealth(self.get_logger(), config.period_ns,
                                 None if self.lockstep else s.overload.overrun_fraction,
                                 recovery_s=s.overload.recovery_s)
        self.pub_state = self.create_publisher(JointState, "joint_states", qos.joint_states)
        self._state_msg = cv.JointStateWriter()
        self.pub_ee = self.create_publisher(PointStamped, "end_effector", qos.end_effector)
        self._ee_msg = cv.PointWriter()
        self._ee_gate = None if self.lockstep else SubscribedGate(self.pub_ee)  # real time: only if read
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos.diagnostics)
        self._command_subscription = self.create_subscription(JointState, "force_command", self._on_command,
                                                              qos.force_command)
        self._setup_interop(qos, s.interop, s.command_source)
        self._state_listener = None  # composed, real time: the in-process controller's state input
        steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)  # time.monotonic_ns's clock
        self.view = MechanismView(self.plant.kinematics, s.visualization.rate_hz) if s.visualization.rate_hz else None
        if self.view is not None:
            self.pub_markers = self.create_publisher(MarkerArray, "markers", qos.markers)
            self._markers = cv.MechanismMarkers()
            self.create_subscription(PointStamped, "desired_end_effector", self._on_desired, qos.view_input)
        if self.lockstep:
            self.pub_clock = self.create_publisher(Clock, "/clock", qos.clock)
        # Step 0's deadline is before the tick timer's start, so a tick on time steps exactly once.
        self.lock = threading.RLock()  # real time: the clock thread's ticks against the executor's callbacks
        self._emit(self.loop.start(time.monotonic_ns(), self.get_clock().now().nanoseconds))
        self._clock_thread = None
        if self.lockstep:
            self.create_timer(resend_ns * 1e-9, self._on_resend, clock=steady)
        else:  # the plant clock: its own thread, woken at each absolute deadline
            self._clock_thread = DeadlineThread(self.loop.next_deadline_ns, self._on_tick, "plant clock",
                                                int(s.clock_spin_s * 1e9))
            self._clock_thread.start()
        self.create_timer(s.diagnostics_period_s, self._publish_diagnostics, clock=steady)
        self.get_logger().info(f"plant at q = {np.round(config.initial_q_m, 5).tolist()} m, control "
                               f"{s.rates.control_hz} Hz, physics {s.rates.physics_hz} Hz, payload "
                               f"{s.payload_kg} kg, clock_mode={self.clock_mode}")

    def _setup_interop(self, qos, interop, command_source) -> None:
        """The topic_based_ros2_control topics (``interop.*``) and the one-source rule (``command_source.*``)."""
        self._joint_map = cv.JointMap(interop)
        self._command_topics = [self.resolve_topic_name("force_command")]
        if interop.commands_topic:
            self.create_subscription(JointState, interop.commands_topic, self._on_joint_command, qos.force_command)
            self._command_topics.append(self.resolve_topic_name(interop.commands_topic))
        # Reliable depth 10 (ros2_control's SystemDefaultsQoS): matches a reliable or a best-effort reader.
        self.pub_interop_state = (self.create_publisher(JointState, interop.states_topic, 10)
                                  if interop.states_topic else None)
        self.sources = (ExclusiveSource(int(command_source.release_s * 1e9),
                                        lambda node: node in self._command_publishers())
                        if command_source.exclusive else None)

    def _command_publishers(self) -> list[str]:
        """The nodes publishing on the command topics (the graph), fully qualified."""
        return [f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                for topic in self._command_topics for info in self.get_publishers_info_by_topic(topic)]

    def _admit(self, source: str) -> bool:
        """The one-source rule (:class:`~pantograph_sim.command_source.ExclusiveSource`) for a command of ``source``."""
        if self.sources is None:
            return True
        owner, takeovers = self.sources.owner, self.sources.takeovers
        if self.sources.admit(source, time.monotonic_ns()):
            if self.sources.takeovers != takeovers:
                self.get_logger().info(f"{source_node(source) or 'an unnamed source'} took over the force input "
                                       f"from {source_node(owner) or 'an unnamed source'}, which has gone away")
            return True
        if self.sources.first_refusal(source):
            owner = source_node(self.sources.owner) or "an unnamed source"
            self.get_logger().warning(
                f"refused force commands from a second source, {source_node(source) or 'unnamed'} (publishers of "
                f"{', '.join(self._command_topics)}: {', '.join(self._command_publishers())}): {owner} keeps control "
                "until it goes away (command_source.release_s)")
        return False

    def _build(self, settings: Settings) -> PlantConfig:
        if self._start_point_m is not None:  # no trajectory rebuild
            settings = replace(settings, initial_position_m=tuple(self._start_point_m.tolist()))
        return build_plant_config(settings)

    @locked
    def _commit(self, config: PlantConfig, names) -> None:
        payload_kg = config.settings.payload_kg
        if payload_kg != self.config.settings.payload_kg:
            self.plant.set_payload(payload_kg)  # under the lock: between two steps
        self.loop.command_timeout_s = config.settings.command_timeout_s
        self.config = config
        self.get_logger().info(f"parameters {names} accepted (payload {payload_kg} kg)")

    @locked
    def _on_command(self, msg: JointState) -> None:
        if self._admit(msg.header.frame_id):
            self._emit(self.loop.command(cv.time_to_ns(msg.header.stamp), msg.name, msg.effort, time.monotonic_ns()))

    @locked
    def _on_joint_command(self, msg: JointState) -> None:
        """A topic_based_ros2_control command: efforts by the robot's names, for the newest state (no stamp)."""
        if self._admit(msg.header.frame_id):
            try:
                self.apply_command(self.loop.state_stamp_ns, self._joint_map.parse_efforts(msg))
            except cv.ConversionError as exc:
                self.loop.refuse(f"refused_{exc.kind}", str(exc))

    @locked
    def apply_command(self, stamp_ns: int, force_N) -> None:
        """A force command [ns, N] handed over in the process (composed, real time), ruled as from the topic."""
        self._emit(self.loop.command(stamp_ns, SLIDER_JOINTS, force_N, time.monotonic_ns()))

    @locked
    def hand_states_to(self, on_state) -> None:
        """Composed, real time: each due state goes to ``on_state(stamp_ns, q_m, qd_m_s, braked)``, whose
        answer comes back through :meth:`apply_command` within the tick (no period of delay, as lockstep)."""
        self._state_listener = on_state
        self.destroy_subscription(self._command_subscription)

    @locked
    def _on_desired(self, msg: PointStamped) -> None:
        self.view.add_desired(cv.time_to_ns(msg.header.stamp), (msg.point.x, msg.point.y, msg.point.z))

    @timed_tick
    @locked
    def _on_tick(self) -> bool:
        """A deadline passed (clock thread): publish its state; False once the plant has stopped."""
        now_ns = time.monotonic_ns()
        self.monitor.tick(now_ns)
        self.health.lateness_ns = self.loop.lateness_ns(now_ns)
        self.tick_lateness.add(self.health.lateness_ns)
        self._emit(self.loop.tick(now_ns))
        if self._state_listener is not None:
            self._emit(self.loop.advance())  # the in-process controller has answered: integrate with it
        return self.loop.failure is None

    @locked
    def _on_resend(self) -> None:
        self._emit(self.loop.resend(time.monotonic_ns()))

    def _emit(self, out: LoopOutput) -> None:
        if out.state is not None:
            self._publish_state(out.state, out.repeat)
        if out.report:
            self._publish_diagnostics()

    def _publish_state(self, s, repeat: bool) -> None:
        """A plant state out: the clock (lockstep), the in-process controller, the state topics; a repeated
        (resent) state not to the end effector and the view again."""
        if self.lockstep:
            self.pub_clock.publish(Clock(clock=cv.ns_to_time(s.stamp_ns)))
        if self._state_listener is not None:
            self._state_listener(s.stamp_ns, s.q_m, s.qd_m_s, plant_braked(s.effort_N))
        self.pub_state.publish(self._state_msg.state(s.stamp_ns, s.q_m, s.qd_m_s, s.effort_N))
        if self.pub_interop_state is not None:
            self.pub_interop_state.publish(self._joint_map.state(s.stamp_ns, s.q_m, s.qd_m_s, s.effort_N))
        if repeat:
            return
        if self._ee_gate is None or self._ee_gate.open():
            self.pub_ee.publish(self._ee_msg.write(s.stamp_ns, s.end_effector_m))
        frame = self.view.observe(s.stamp_ns, s.q_m, s.end_effector_m) if self.view is not None else None
        if frame is not None:
            self.pub_markers.publish(self._markers.fill(s.stamp_ns, frame))

    def _publish_diagnostics(self) -> None:
        """Read the values under the lock; build and publish the message outside it (off the clock's path)."""
        self.pub_diag.publish(status_array(*self._diagnostics()))

    @locked
    def _diagnostics(self) -> tuple:
        level, message, values = self.loop.status()
        timing = {} if self.lockstep else {**self.monitor.report(time.monotonic_ns()),
                                           **self.tick_lateness.report("tick_lateness")}
        values = {"clock_mode": self.clock_mode, **values, **timing, **self.health.report(),
                  **(self.sources.report() if self.sources is not None else {})}
        level, message = self.health.verdict(level, message)
        # Lockstep: stamped with the simulated time this node is the clock source of (no use_sim_time).
        stamp = cv.ns_to_time(self.loop.sim_time_ns()) if self.lockstep else self.get_clock().now().to_msg()
        return stamp, self.get_namespace(), "plant_node", level, message, values

    def run_summary(self) -> tuple[bool, str]:
        """``(degraded during the run, one line)``: simulated time, brake engagements, real time lost, overloads."""
        counters = self.loop.counters
        parts = [phrase("simulated", simulated_s=f"{self.loop.sim_time_ns() * 1e-9:.1f}"),
                 phrase("brake", brake_engaged=counters["brake_engagements"],
                        brake_released=counters["brake_releases"])]
        if self.sources is not None:
            parts.append(phrase("second_source", second_source_refused=self.sources.refused_total))
        if counters["real_time_losses"]:
            parts.append(phrase("behind", real_time_losses=counters["real_time_losses"]))
        return self.health.run_summary(parts, degraded=counters["real_time_losses"] > 0)

    def destroy_node(self):
        """Stop the clock thread, then close the physics client too."""
        if self._clock_thread is not None:
            self._clock_thread.stop()
        self.plant.close()
        return super().destroy_node()


def main(args=None) -> int:
    """Entry point of ``ros2 run pantograph_control plant_node``."""
    return run_node(PlantNode, "plant_node", args)


if __name__ == "__main__":
    sys.exit(main())
