"""The plant node: the PyBullet pantograph (:class:`pantograph_sim.plant.Plant`) on ROS topics.

Publishes ``joint_states`` (names ``slider_x/y/z``; position [m], velocity
[m/s], effort = the force applied over the last period [N]), ``end_effector``
(``PointStamped``, the simulated platform point E [m]) and ``/diagnostics``;
subscribes ``force_command`` (``JointState`` with names and ``effort`` [N],
stamped with the time of the state it answers). In lockstep it also publishes
``/clock``.

Clock modes:

* ``realtime``: a wall-clock timer at ``rates.control_hz`` steps the plant one
  control period (``physics_hz / control_hz`` physics steps) with the newest
  valid command held. Watchdog: with no valid command for ``command_timeout_s``
  the holding brake engages (:meth:`Plant.engage_brake`: drives off, every slider
  braked to rest by a velocity motor of bounded force ``plant.brake_force_N``;
  zero force would let y fall under gravity; simulated time keeps running) and
  releases only at a valid command that answers a state published after it
  engaged (the controller has seen the braked robot and asks to move it).
* ``lockstep``: the plant advances exactly one control period per command that
  answers the current state (its stamp equals the state's), then publishes
  ``/clock`` and the new state. Nothing depends on wall-clock time, so a run is
  deterministic and as fast as the exchange allows. If no answer arrives
  within ``lockstep_resend_s`` (a command lost before discovery completed),
  the same state is published again.

Refused commands (logged with the reason, counted in diagnostics): wrong or
reordered joint names, wrong effort size, non-finite values, stale stamps
(older than ``command_timeout_s``, older than the command in use, or from
before the brake engaged, in real time), future stamps (answering a state not
published yet). In lockstep only an answer to the current state advances the
plant; older stamps are repeats (counted, ignored). A simulation that diverges
stops the plant for good (diagnostics ERROR with the reason; nothing more is
published on ``joint_states``). See docs/reliability.md.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from pantograph_control.core.config import Geometry, Rates
from pantograph_control.nodes import conversions as cv
from pantograph_control.core.control_loop import control_period_ns
from pantograph_control.nodes.diagnostics import PeriodMonitor, status_array
from pantograph_control.nodes.parameters import ParameterManager, schema_for
from pantograph_control.nodes.runtime import run_node
from pantograph_control.nodes.qos import CLOCK_MODES, topic_qos

__all__ = ["PlantConfig", "build_plant_config", "PlantNode", "main"]

DEFAULT_NAMESPACE = "pantograph"

#: Real time: at most this many control periods are replayed after a late tick [-].
MAX_CATCH_UP_STEPS = 50


@dataclass(frozen=True)
class PlantConfig:
    """Validated configuration of the plant node (sections as the core dataclasses)."""

    geometry: Geometry
    rates: Rates
    mechanism: Any
    plant: Any
    payload_kg: float
    initial_q_m: np.ndarray
    period_ns: int
    command_timeout_s: float


def build_plant_config(document: Mapping[str, Any]) -> PlantConfig:
    """Validate the plant node's parameters with the core dataclasses.

    The initial configuration is ``initial_position_m`` or, when that is all
    zeros, the start point of trajectory ``trajectory.name`` (what the
    in-process loop uses).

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
    initial = np.asarray(s.initial_position_m, dtype=float)
    if not np.any(initial):
        trajectory = make_trajectory(s.trajectory.name, s.trajectories, kinematics)
        initial = trajectory.sample_many([0.0])[0][0]  # as run_closed_loop: the desired point at t_0
    kinematics.check_workspace(initial, "initial_position_m")
    return PlantConfig(
        geometry=s.geometry, rates=s.rates, mechanism=s.mechanism, plant=s.plant, payload_kg=s.payload_kg,
        initial_q_m=initial, period_ns=control_period_ns(s.rates.control_hz),
        command_timeout_s=s.command_timeout_s,
    )


class PlantNode(Node):
    """ROS shell around :class:`pantograph_sim.plant.Plant`.

    Parameters
    ----------
    defaults : dict, optional
        Nested parameter defaults (default: the package's YAML).
    **kwargs
        Passed to ``rclpy.node.Node``.
    """

    def __init__(self, defaults=None, **kwargs):
        from pantograph_sim.plant import Plant

        kwargs.setdefault("namespace", DEFAULT_NAMESPACE)
        super().__init__("plant_node", **kwargs)
        self.params = ParameterManager(self, schema_for("plant_node", defaults), build_plant_config,
                                       self._commit)
        config: PlantConfig = self.params.snapshot
        self.config = config
        self.clock_mode = self.get_parameter("clock_mode").value
        if self.clock_mode not in CLOCK_MODES:
            raise ValueError(f"clock_mode must be one of {CLOCK_MODES}, got {self.clock_mode!r}")
        self.lockstep = self.clock_mode == "lockstep"
        self.plant = Plant(geometry=config.geometry, mechanism=config.mechanism, plant=config.plant,
                           rates=config.rates, payload_kg=config.payload_kg)
        self.plant.reset(config.initial_q_m)
        self.period_ns = config.period_ns
        qos = topic_qos(self.clock_mode)
        self.pub_state = self.create_publisher(JointState, "joint_states", qos.joint_states)
        self.pub_ee = self.create_publisher(PointStamped, "end_effector", qos.end_effector)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos.diagnostics)
        self.create_subscription(JointState, "force_command", self._on_command, qos.force_command)
        self._wall = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)

        self.steps = 0  # control periods simulated
        self.counters = dict(commands=0, refused_names=0, refused_size=0, refused_nonfinite=0,
                             refused_stale=0, refused_future=0, ignored_repeats=0, brake_engagements=0,
                             brake_releases=0, resends=0, catch_up_steps=0, dropped_steps=0)
        self.last_refusal = ""
        self.last_reasons: dict[str, str] = {}  # counter -> reason of its last refusal
        self.failure: str | None = None
        self._command: np.ndarray | None = None  # newest valid command (real time)
        self._command_wall_ns = 0
        self.braking = False
        self._brake_stamp_ns = -1  # stamp of the first state published with the brake engaged
        self._brake_engaged_sim_s: float | None = None
        self._state_stamp_ns: int | None = None  # newest state published
        self._command_stamp_ns = -1  # stamp of the command in use (real time)
        self.latency_ns: list[int] = []  # real time: state stamp -> command arrival [ns]
        self.monitor = PeriodMonitor(self.period_ns)

        if self.lockstep:
            self.pub_clock = self.create_publisher(Clock, "/clock", qos.clock)
            self._last_publish_wall = 0
            self._publish_state(0)
            self.create_timer(self.get_parameter("lockstep_resend_s").value, self._resend, clock=self._wall)
        else:
            self._command_wall_ns = self._wall.now().nanoseconds  # the watchdog starts counting now
            # Simulated time k T is stamped as ROS time epoch + k T (wall-clock based).
            self._epoch_wall_ns = self._wall.now().nanoseconds
            self._epoch_ros_ns = self.get_clock().now().nanoseconds
            self.timer = self.create_timer(self.period_ns * 1e-9, self._on_tick)
        self.create_timer(self.get_parameter("diagnostics_period_s").value, self._publish_diagnostics,
                          clock=self._wall)
        self.get_logger().info(
            f"plant at q = {np.round(config.initial_q_m, 5).tolist()} m, control {config.rates.control_hz} Hz, "
            f"physics {config.rates.physics_hz} Hz, payload {config.payload_kg} kg, clock_mode={self.clock_mode}"
        )

    # -- parameters
    def _commit(self, config: PlantConfig, names) -> None:
        # Only the payload and the watchdog timeout are settable (the rest is read-only).
        if config.payload_kg != self.plant.payload_kg:
            self.plant.set_payload(config.payload_kg)
        self.config = config
        self.get_logger().info(f"parameters {names} accepted (payload {config.payload_kg} kg)")

    # -- time
    def _sim_ns(self) -> int:
        return self.steps * self.period_ns

    # -- outputs
    def _publish_state(self, stamp_ns: int) -> None:
        q, qd = self.plant.measure()
        if self.lockstep:
            self.pub_clock.publish(Clock(clock=cv.ns_to_time(stamp_ns)))
        msg = cv.joint_state_msg(stamp_ns, q, qd, self.plant.last_force_N)
        self._state_msg = msg
        self._state_stamp_ns = stamp_ns
        self.pub_state.publish(msg)
        self.pub_ee.publish(cv.point_msg(stamp_ns, self.plant.end_effector()))
        if self.lockstep:
            self._last_publish_wall = self._wall.now().nanoseconds

    def _refuse(self, counter: str, reason: str) -> None:
        self.counters[counter] += 1
        self.last_refusal = reason
        self.last_reasons[counter] = reason
        self.get_logger().warning(f"refused force command: {reason}", throttle_duration_sec=1.0)

    # -- inputs
    def _on_command(self, msg: JointState) -> None:
        try:
            stamp_ns, force = cv.parse_force_command(msg)
        except cv.ConversionError as exc:
            self._refuse({"names": "refused_names", "nonfinite": "refused_nonfinite"}.get(exc.kind, "refused_size"),
                         str(exc))
            return
        if self.failure is not None:
            return
        if self._state_stamp_ns is None or stamp_ns > self._state_stamp_ns:
            self._refuse("refused_future", f"stamp {stamp_ns} ns is ahead of the newest state "
                                           f"{self._state_stamp_ns} ns (answers a state never published)")
            return
        if self.lockstep:
            if stamp_ns != self._state_stamp_ns:
                # An answer to an older state: a repeat (or a flood), not this step's.
                self.counters["ignored_repeats"] += 1
                return
            self.counters["commands"] += 1
            self._step(force)
            if self.failure is None:
                self._publish_state(self._sim_ns())
            return
        now_ns = self.get_clock().now().nanoseconds
        age_s = (now_ns - stamp_ns) * 1e-9
        if age_s > self.config.command_timeout_s:
            self._refuse("refused_stale", f"command is {age_s * 1e3:.1f} ms old (> command_timeout_s)")
            return
        if stamp_ns < self._command_stamp_ns:
            self._refuse("refused_stale", f"stamp {stamp_ns} ns is older than the command in use "
                                          f"({self._command_stamp_ns} ns)")
            return
        if self.braking and stamp_ns < self._brake_stamp_ns:
            self._refuse("refused_stale", f"stamp {stamp_ns} ns answers a state from before the brake "
                                          f"engaged ({self._brake_stamp_ns} ns)")
            return
        self._command_stamp_ns = stamp_ns
        self.counters["commands"] += 1
        self.latency_ns.append(now_ns - stamp_ns)
        if len(self.latency_ns) > 100000:
            del self.latency_ns[:50000]
        self._command = force
        self._command_wall_ns = self._wall.now().nanoseconds

    def _step(self, force) -> None:
        from pantograph_sim.plant import PlantDivergedError

        try:
            self.plant.step(force)
        except (PlantDivergedError, ValueError) as exc:
            self.failure = str(exc)
            self.get_logger().error(f"plant stopped: {exc}")
            self._publish_diagnostics()  # say so now, not at the next report
            return
        self.steps += 1

    def _on_tick(self) -> None:
        now_wall = self._wall.now().nanoseconds
        self.monitor.tick(now_wall)
        if self.failure is not None:
            return
        # Keep simulated time on wall time: step every control period that has elapsed since
        # the start (a late tick catches up, holding the command), so a loaded machine slows
        # the loop's rate but never the plant's physics relative to the trajectory.
        due = (now_wall - self._epoch_wall_ns) // self.period_ns - self.steps
        if due <= 0:
            return
        if due > MAX_CATCH_UP_STEPS:
            # A stall this long is not worth replaying: drop the excess (counted), resync.
            self.counters["dropped_steps"] += int(due - MAX_CATCH_UP_STEPS)
            self._epoch_wall_ns += int(due - MAX_CATCH_UP_STEPS) * self.period_ns
            self._epoch_ros_ns += int(due - MAX_CATCH_UP_STEPS) * self.period_ns
            due = MAX_CATCH_UP_STEPS
        fresh = self._command is not None and (now_wall - self._command_wall_ns) * 1e-9 <= self.config.command_timeout_s
        engaged = False
        if fresh and self.braking:
            self.braking = False
            self.plant.release_brake()
            self.counters["brake_releases"] += 1
            self.get_logger().info("fresh force commands: holding brake released")
        elif not fresh and not self.braking:
            engaged = self.braking = True
            self.plant.engage_brake()  # drives off, sliders braked to rest; time runs on
            self._command = None  # only a command answering a braked state releases it
            self._brake_engaged_sim_s = self._sim_ns() * 1e-9
            self.counters["brake_engagements"] += 1
            self.get_logger().warning("no valid force command: holding brake engaged")
        for _ in range(int(due)):
            self._step(None if self.braking else self._command)
            if self.failure is not None:
                return
        self.counters["catch_up_steps"] += int(due) - 1
        self._publish_state(self._epoch_ros_ns + self._sim_ns())
        if engaged:
            self._brake_stamp_ns = self._state_stamp_ns
            self._publish_diagnostics()  # the transition is reported at once

    def _resend(self) -> None:
        # Lockstep start-up: a command may have been lost before discovery completed.
        quiet_ns = self._wall.now().nanoseconds - self._last_publish_wall
        if self.failure is None and quiet_ns > 0.9 * self.get_parameter("lockstep_resend_s").value * 1e9:
            self.counters["resends"] += 1
            self.pub_clock.publish(Clock(clock=cv.ns_to_time(self._state_stamp_ns)))
            self.pub_state.publish(self._state_msg)
            self._last_publish_wall = self._wall.now().nanoseconds

    def _publish_diagnostics(self) -> None:
        values = {"clock_mode": self.clock_mode, "sim_time_s": f"{self._sim_ns() * 1e-9:.3f}",
                  "payload_kg": self.plant.payload_kg, "braking": self.braking,
                  "brake_engaged_at_s": ("" if self._brake_engaged_sim_s is None
                                         else f"{self._brake_engaged_sim_s:.3f}"),
                  "brake_force_N": [round(float(v), 1) for v in self.plant.brake_force_applied_N],
                  "closure_error_m": f"{self.plant.closure_error_m():.2e}", "last_refusal": self.last_refusal}
        if not self.lockstep:
            values.update(self.monitor.report(self._wall.now().nanoseconds))
            if self.latency_ns:
                recent = np.asarray(self.latency_ns[-1000:]) * 1e-6
                values["latency_p50_ms"] = f"{np.median(recent):.3f}"
                values["latency_max_ms"] = f"{recent.max():.3f}"
        values.update(self.counters)
        values.update({f"reason_{name}": reason for name, reason in self.last_reasons.items()})
        if self.failure is not None:
            level, message = "ERROR", f"stopped: {self.failure}"
        elif self.braking:
            level, message = "WARN", "holding brake engaged (no valid force command)"
        else:
            level, message = "OK", "running"
        self.pub_diag.publish(status_array(self.get_clock().now().to_msg(),
                                           f"{self.get_namespace().strip('/')}/plant_node".strip("/"),
                                           "pantograph", level, message, values))

    def destroy_node(self):
        """Close the physics client too."""
        self.plant.close()
        return super().destroy_node()


def main(args=None) -> int:
    """Entry point of ``ros2 run pantograph_control plant_node``."""
    return run_node(PlantNode, "plant_node", args)


if __name__ == "__main__":
    sys.exit(main())
