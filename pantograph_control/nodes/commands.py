"""The trajectory node's command inputs and ``motion_state`` output (docs/ros_interface.md, "Commanding the arm"):
``joint_trajectory``, ``goal`` and ``cartesian_trajectory`` converted for
:class:`~pantograph_control.core.commands.MotionCommander`; an accepted command is streamed at once."""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

from pantograph_control.core.commands import CommandRefused, MotionCommander
from pantograph_control.core.kinematics import SLIDER_JOINTS
from pantograph_control.nodes import conversions as cv
from pantograph_control.nodes.diagnostics import status_array
from pantograph_control.nodes.follow_joint_trajectory import make_action_server

__all__ = ["MOTION_STATE_HZ", "CommandInterface"]

#: Rate of ``motion_state`` [Hz] (on the node's clock: simulated time with ``use_sim_time``).
MOTION_STATE_HZ = 20.0
_COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
_STATE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)


def _cartesian_points(msg: MultiDOFJointTrajectory):
    """``(times, translations, linear velocities, linear accelerations)``; refuses rotations."""
    times, E, V, A = [], [], [], []
    for i, point in enumerate(msg.points):
        if len(point.transforms) != 1:
            raise CommandRefused(f"point {i}: exactly one transform (the end-effector) is needed, "
                                 f"got {len(point.transforms)}")
        r = point.transforms[0].rotation
        if (r.x, r.y, r.z) != (0.0, 0.0, 0.0) or r.w not in (0.0, 1.0):
            raise CommandRefused(f"point {i}: translations only; the rotation must be the identity, got "
                                 f"({r.x}, {r.y}, {r.z}, {r.w})")
        times.append(cv.duration_to_s(point.time_from_start))
        t = point.transforms[0].translation
        E.append([t.x, t.y, t.z])
        for out, twists, what in ((V, point.velocities, "velocities"), (A, point.accelerations, "accelerations")):
            if len(twists) > 1:
                raise CommandRefused(f"point {i}: at most one entry of {what}, got {len(twists)}")
            if twists and any((twists[0].angular.x, twists[0].angular.y, twists[0].angular.z)):
                raise CommandRefused(f"point {i}: translations only; angular {what} must be zero")
            out.append([twists[0].linear.x, twists[0].linear.y, twists[0].linear.z] if twists else [])
    return times, E, V, A


class CommandInterface:
    """Command topics, ``motion_state`` and the diagnostics keys of one ``TrajectoryNode``."""

    def __init__(self, node):
        self.node = node
        config = node.stream.config
        self.commander = MotionCommander(config.trajectory, config.kinematics, node.params.settings.motion,
                                         SLIDER_JOINTS)
        self._actual = None  # (stamp_ns, q) of the newest joint state
        node.create_subscription(JointTrajectory, "joint_trajectory", self._on_joint_trajectory, _COMMAND_QOS)
        node.create_subscription(PointStamped, "goal", self._on_goal, _COMMAND_QOS)
        node.create_subscription(MultiDOFJointTrajectory, "cartesian_trajectory", self._on_cartesian, _COMMAND_QOS)
        self.pub_state = node.create_publisher(DiagnosticArray, "motion_state", _COMMAND_QOS)
        self._state_subscription = None
        self.action = make_action_server(self)  # None without control_msgs (one INFO line)
        # A paper trajectory only refuses: its motion_state (which says so) once a second is enough.
        node.create_timer(1.0 / MOTION_STATE_HZ if self.commander.enabled else 1.0, self.publish_state)

    def _watch_joint_states(self) -> None:
        """Subscribe ``joint_states`` (the error against the plan) with the commanded trajectory, unless composed
        in real time without the action (the parsing would hold the loop's GIL)."""
        in_process = self.node.windows_in_process and self.action is None  # the action needs the states
        if self._state_subscription is None and self.commander.enabled and not in_process:
            self._state_subscription = self.node.create_subscription(JointState, "joint_states",
                                                                     self._on_joint_state, _STATE_QOS)

    def reconfigured(self, config) -> None:
        """A new configuration replaces the stream's: carry the current plan over to its trajectory."""
        if self.commander.enabled and hasattr(config.trajectory, "plan"):
            config.trajectory.plan = self.commander.trajectory.plan
        self.commander.trajectory = config.trajectory

    def _times(self, stamp) -> tuple[float, float | None]:
        """Trajectory time now and of ``stamp`` (None for a zero stamp or none) [s]."""
        epoch = self.node.stream.epoch_ns
        if epoch is None:
            raise CommandRefused("no controller has subscribed yet: the stream has not started")
        stamp_ns = 0 if stamp is None else cv.time_to_ns(stamp)
        return (self.node.now_ns() - epoch) * 1e-9, None if stamp_ns == 0 else (stamp_ns - epoch) * 1e-9

    def run(self, kind: str, command, preempt: bool = True) -> CommandRefused | None:
        """Run ``command()`` (its summary, or :class:`CommandRefused`): log, stream, answer on motion_state; an
        accepted one preempts the active action goal if ``preempt``. Returns the refusal, or None."""
        counted = self.commander.refused
        try:
            summary = command()
        except CommandRefused as exc:
            if self.commander.refused == counted:  # refused while converting, before the core saw it
                self.commander.refuse(str(exc), exc.kind)
            self.node.get_logger().warning(f"{kind} refused: {exc}")
            refusal = exc
        else:
            self.node.get_logger().info(summary)
            self.node.publish_window_now()
            if preempt and self.action is not None:
                self.action.preempt()
            refusal = None
        self.publish_state()  # the answer at once
        return refusal

    def joint_trajectory_command(self, msg: JointTrajectory) -> str:
        """Hand a ``JointTrajectory`` (topic or action goal) to the core; its summary, or :class:`CommandRefused`."""
        now_s, stamp_s = self._times(msg.header.stamp)
        points = msg.points
        return self.commander.joint_trajectory(
            now_s, stamp_s, list(msg.joint_names), [cv.duration_to_s(p.time_from_start) for p in points],
            [list(p.positions) for p in points], [list(p.velocities) for p in points],
            [list(p.accelerations) for p in points])

    def stop_command(self) -> str:
        """Brake to rest within the limits and hold (a cancelled or aborted action goal)."""
        return self.commander.stop(self._times(None)[0])

    def _on_joint_trajectory(self, msg: JointTrajectory) -> None:
        self.run("joint_trajectory", lambda: self.joint_trajectory_command(msg))

    def _on_goal(self, msg: PointStamped) -> None:
        def command():
            if msg.header.frame_id not in ("", cv.WORLD_FRAME):
                raise CommandRefused(f"goal frame '{msg.header.frame_id}' is not '{cv.WORLD_FRAME}' (the base frame)")
            now_s, stamp_s = self._times(msg.header.stamp)
            return self.commander.goal(now_s, stamp_s, [msg.point.x, msg.point.y, msg.point.z])
        self.run("goal", command)

    def _on_cartesian(self, msg: MultiDOFJointTrajectory) -> None:
        def command():
            times, E, V, A = _cartesian_points(msg)
            now_s, stamp_s = self._times(msg.header.stamp)
            return self.commander.cartesian_trajectory(now_s, stamp_s, times, E, V, A)
        self.run("cartesian_trajectory", command)

    def _on_joint_state(self, msg: JointState) -> None:
        try:
            stamp_ns, q, qd = cv.parse_joint_state(msg)
        except cv.ConversionError:
            return  # the controller counts bad states; the error against the plan just skips it
        self._actual = (stamp_ns, q)
        epoch = self.node.stream.epoch_ns
        if self.action is not None and epoch is not None:
            self.action.check((stamp_ns - epoch) * 1e-9, q, qd)

    def status(self) -> dict:
        """The core's motion status now (with the error against the plan once a joint state arrived)."""
        epoch = self.node.stream.epoch_ns
        if epoch is None:
            return {"state": "waiting for a controller to subscribe", "accepted": self.commander.accepted,
                    "refused": self.commander.refused, "last_refusal": self.commander.last_refusal}
        actual = () if self._actual is None else (self._actual[1], (self._actual[0] - epoch) * 1e-9)
        return self.commander.status((self.node.now_ns() - epoch) * 1e-9, *actual)

    def publish_state(self) -> None:
        """Publish ``motion_state``: level OK, message the state, the values of :meth:`status`."""
        self._watch_joint_states()
        if self.action is not None:
            self.action.publish_feedback()
        values = self.status()
        state = values.pop("state")
        self.pub_state.publish(status_array(self.node.get_clock().now().to_msg(), self.node.get_namespace(), "motion",
                                            "OK", state, values))

    def diagnostic_values(self) -> dict:
        """Keys added to the node's ``/diagnostics`` status (the last refusal is kept there)."""
        c = self.commander
        return {"commands_accepted": c.accepted, "commands_refused": c.refused,
                "last_command_refusal": c.last_refusal, "last_command": c.kind,
                "motion_end_s": c.end_s if c.accepted else math.nan}
