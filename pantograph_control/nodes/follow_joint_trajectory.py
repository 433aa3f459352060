"""The trajectory node's ``follow_joint_trajectory`` action, served where ``control_msgs`` imports: a goal takes
the ``joint_trajectory`` path; tolerances, result codes, preemption and cancel follow joint_trajectory_controller
(:mod:`pantograph_control.core.follow_joint_trajectory`; docs/ros_interface.md)."""

from __future__ import annotations

from dataclasses import dataclass

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.task import Future

from pantograph_control.core.commands import CommandRefused
from pantograph_control.core.follow_joint_trajectory import (GoalMonitor, GoalOutcome, GoalTolerances, ResultCode,
                                                             goal_tolerances, refusal_code)
from pantograph_control.core.kinematics import SLIDER_JOINTS
from pantograph_control.nodes import conversions as cv

__all__ = ["ACTION_NAME", "FollowJointTrajectoryServer", "make_action_server"]

ACTION_NAME = "follow_joint_trajectory"
PREEMPTED = "Current goal cancelled due to new incoming action."


def make_action_server(interface):
    """The action server of ``interface``'s node, or None (one INFO line) if ``control_msgs`` is missing."""
    try:
        from control_msgs.action import FollowJointTrajectory
    except ImportError as exc:
        interface.node.get_logger().info(
            f"{ACTION_NAME} action not served: control_msgs cannot be imported ({exc}); the pip install has no "
            "control_msgs (ROS from apt has it). The joint_trajectory topic takes the same trajectories.")
        return None
    return FollowJointTrajectoryServer(interface, FollowJointTrajectory, ActionServer)


@dataclass
class _Active:
    handle: object  # rclpy ServerGoalHandle
    monitor: GoalMonitor
    future: object  # rclpy Future, set to the Result
    feedback: object = None  # the newest Feedback, sent with motion_state


class FollowJointTrajectoryServer:
    """Goals of ``follow_joint_trajectory`` (``action_type``, served by ``server_factory``: rclpy's ``ActionServer``
    or one of its signature) on the trajectory node's ``CommandInterface``."""

    def __init__(self, interface, action_type, server_factory):
        self.interface = interface
        self.node = interface.node
        self.action_type = action_type
        self.defaults = GoalTolerances.defaults(interface.commander.limits)
        self.active: _Active | None = None
        # Its own group: an executing goal awaits its result without blocking the node's other callbacks.
        self.server = server_factory(self.node, action_type, ACTION_NAME, execute_callback=self._execute,
                                     goal_callback=lambda _goal: GoalResponse.ACCEPT,
                                     cancel_callback=self._on_cancel, callback_group=ReentrantCallbackGroup())

    async def _execute(self, goal_handle):
        """Accept or refuse the goal's trajectory, then await its end (:meth:`check`, :meth:`preempt`)."""
        goal = goal_handle.request
        refusal = self.interface.run(ACTION_NAME, lambda: self._accept(goal))
        if refusal is not None:
            goal_handle.abort()
            return self._result(GoalOutcome(refusal_code(refusal.kind), str(refusal)))
        tolerances, warning = goal_tolerances(
            self.defaults, SLIDER_JOINTS, [_tolerance(t) for t in goal.path_tolerance],
            [_tolerance(t) for t in goal.goal_tolerance], cv.duration_to_s(goal.goal_time_tolerance))
        if warning:
            self.node.get_logger().warning(f"{ACTION_NAME}: {warning}")
        future = Future()
        self.active = _Active(goal_handle, GoalMonitor(tolerances, self.interface.commander.end_s, SLIDER_JOINTS),
                              future)
        return await future

    def _accept(self, goal) -> str:
        multi_dof = getattr(goal, "multi_dof_trajectory", None)
        if multi_dof is not None and multi_dof.points:
            raise CommandRefused(f"multi_dof_trajectory has {len(multi_dof.points)} points: not supported (slider "
                                 "joints only; end-effector waypoints go to the cartesian_trajectory topic)")
        return self.interface.joint_trajectory_command(goal.trajectory)

    def _on_cancel(self, goal_handle):
        """Cancel the active goal only (the arm brakes at the next check)."""
        accept = self.active is not None and self.active.handle.goal_id == goal_handle.goal_id
        return CancelResponse.ACCEPT if accept else CancelResponse.REJECT

    def preempt(self) -> None:
        """A newer command replaced the active goal's trajectory: abort it with ``INVALID_GOAL``."""
        self._finish(GoalOutcome(ResultCode.INVALID_GOAL, PREEMPTED), aborted=True)

    def check(self, t_s: float, q, qd) -> None:
        """One actual state (trajectory time ``t_s`` [s], ``q`` [m], ``qd`` [m/s]) against the active goal."""
        active = self.active
        if active is None or self._cancelled(active):
            return
        desired = self.interface.commander.trajectory.plan.state(t_s)
        actual, error, outcome = active.monitor.observe(t_s, desired, q, qd)
        active.feedback = (t_s, desired, actual, error)
        if outcome is None:
            return
        if not outcome.succeeded:  # JTC holds where it is on an abort; here the arm brakes to rest
            self.node.get_logger().warning(f"{ACTION_NAME}: {outcome.error_string}")
            self.interface.run("stop", self.interface.stop_command, preempt=False)
        self._finish(outcome, aborted=not outcome.succeeded)

    def publish_feedback(self) -> None:
        """Send the newest ``desired``, ``actual`` and ``error`` of the active goal (at the motion_state rate)."""
        active = self.active
        if active is None or self._cancelled(active) or active.feedback is None:
            return
        t_s, desired, actual, error = active.feedback
        feedback = self.action_type.Feedback()
        feedback.header.stamp = self.node.get_clock().now().to_msg()
        feedback.header.frame_id = cv.WORLD_FRAME
        feedback.joint_names = list(SLIDER_JOINTS)
        for point, values in ((feedback.desired, desired), (feedback.actual, actual), (feedback.error, error)):
            point.positions, point.velocities = values[0].tolist(), values[1].tolist()
            if len(values) > 2:
                point.accelerations = values[2].tolist()
            point.time_from_start = cv.s_to_duration(t_s - self.interface.commander.start_s)
        active.handle.publish_feedback(feedback)

    def _cancelled(self, active: _Active) -> bool:
        """Handle a cancel request of ``active``: brake to rest, hold, end the goal canceled (True)."""
        if not active.handle.is_cancel_requested:
            return False
        self.active = None
        self.interface.run("stop", self.interface.stop_command, preempt=False)
        active.handle.canceled()
        active.future.set_result(self._result(GoalOutcome(ResultCode.SUCCESSFUL, "Goal canceled: holding at rest")))
        return True

    def _finish(self, outcome: GoalOutcome, *, aborted: bool) -> None:
        active, self.active = self.active, None
        if active is None:
            return
        (active.handle.abort if aborted else active.handle.succeed)()
        active.future.set_result(self._result(outcome))

    def _result(self, outcome: GoalOutcome):
        return self.action_type.Result(error_code=int(outcome.code), error_string=outcome.error_string)


def _tolerance(tolerance) -> tuple:
    """``control_msgs/JointTolerance`` as ``(name, position, velocity, acceleration)``."""
    return tolerance.name, tolerance.position, tolerance.velocity, tolerance.acceleration
