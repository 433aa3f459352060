"""The trajectory node's follow_joint_trajectory server, on a real TrajectoryNode with stand-in action types.

The pip install has no control_msgs, so rclpy's action transport is not exercised here: the server is
given stand-ins for ``FollowJointTrajectory`` (its Goal, Result and Feedback fields) and for
``ActionServer`` (which records the callbacks), and its goal coroutine is stepped by hand. What is
tested is the node's side: the goal takes the joint_trajectory path (acceptance and refusals), the
tolerances are checked on ``joint_states``, the result codes, feedback, preemption and cancel.
"""

from __future__ import annotations

import importlib.util
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from ros_harness import *  # noqa: F401,F403

pytestmark = pytest.mark.ros

NAMES = ("slider_x", "slider_y", "slider_z")
START_E = np.array([0.855, -0.0145, 0.0])  # trajectories.commanded.start_m


class FakeAction:
    """Stand-in for ``control_msgs.action.FollowJointTrajectory`` (the fields the server uses)."""

    class Result:
        def __init__(self, error_code=0, error_string=""):
            self.error_code, self.error_string = error_code, error_string

    class Feedback:
        def __init__(self):
            from std_msgs.msg import Header
            from trajectory_msgs.msg import JointTrajectoryPoint

            self.header, self.joint_names = Header(), []
            self.desired, self.actual, self.error = JointTrajectoryPoint(), JointTrajectoryPoint(), JointTrajectoryPoint()


class FakeHandle:
    """Stand-in for rclpy's ``ServerGoalHandle``: records how the goal ended and its feedback."""

    def __init__(self, request, goal_id):
        self.request, self.goal_id = request, goal_id
        self.is_cancel_requested = False
        self.status, self.feedback = "executing", []

    def abort(self):
        self.status = "aborted"

    def succeed(self):
        self.status = "succeeded"

    def canceled(self):
        assert self.is_cancel_requested, "rclpy cancels only a goal whose cancel was requested"
        self.status = "canceled"

    def publish_feedback(self, feedback):
        self.feedback.append(feedback)


class Goal:
    """One goal coroutine of the server, stepped by hand (rclpy's executor would run it)."""

    def __init__(self, server, request, goal_id):
        self.handle = FakeHandle(request, goal_id)
        self._coroutine = server.callbacks["execute_callback"](self.handle)
        self.result = None
        self.step()

    def step(self):
        if self.result is None:
            try:
                self._coroutine.send(None)
            except StopIteration as stop:
                self.result = stop.value
        return self.result


def _request(points, names=NAMES, path_tolerance=(), goal_tolerance=(), goal_time_s=0.0):
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from pantograph_control.nodes.conversions import s_to_duration

    trajectory = JointTrajectory(joint_names=list(names))
    trajectory.points = [JointTrajectoryPoint(positions=[float(v) for v in q], time_from_start=s_to_duration(t))
                         for t, q in points]
    tolerance = [SimpleNamespace(name=n, position=p, velocity=v, acceleration=a) for n, p, v, a in path_tolerance]
    goal = [SimpleNamespace(name=n, position=p, velocity=v, acceleration=a) for n, p, v, a in goal_tolerance]
    return SimpleNamespace(trajectory=trajectory, path_tolerance=tolerance, goal_tolerance=goal,
                           goal_time_tolerance=s_to_duration(goal_time_s) if goal_time_s else Duration())


@pytest.fixture
def node(ros_context):
    """A lockstep trajectory node alone (no /clock: t = 0 for ever) serving the stand-in action."""
    from rclpy.parameter import Parameter

    from pantograph_control.nodes.follow_joint_trajectory import FollowJointTrajectoryServer
    from pantograph_control.nodes.trajectory_node import TrajectoryNode

    node = TrajectoryNode(parameter_overrides=[Parameter("clock_mode", value="lockstep"),
                                               Parameter("trajectory.name", value="commanded")], context=ros_context)
    if importlib.util.find_spec("control_msgs") is None:
        assert node.commands.action is None  # the pip install: no control_msgs, no action server

    def factory(_node, action_type, name, **callbacks):
        assert action_type is FakeAction and name == "follow_joint_trajectory"
        server_callbacks.update(callbacks)
        return SimpleNamespace()

    server_callbacks: dict = {}
    node.commands.action = FollowJointTrajectoryServer(node.commands, FakeAction, factory)
    node.commands.action.callbacks = server_callbacks
    try:
        yield node
    finally:
        node.destroy_node()


def _joint_state(node, t_s, q, qd=(0.0, 0.0, 0.0)):
    """A joint_states message of time ``t_s`` handed to the node's callback."""
    from pantograph_control.nodes.conversions import joint_state_msg

    node.commands._on_joint_state(joint_state_msg(int(round(t_s * 1e9)), q, qd, [0.0, 0.0, 0.0]))


def _follow_plan(node, goal, t_values, offset=(0.0, 0.0, 0.0)):
    """Joint states on the node's plan (plus ``offset`` [m]) until the goal ends; its result."""
    plan = node.commands.commander.trajectory.plan
    for t_s in t_values:
        q, qd, _ = plan.state(t_s)
        _joint_state(node, t_s, q + np.asarray(offset), qd)
        if goal.step() is not None:
            return goal.result
    return None


def test_without_control_msgs_the_node_says_the_action_is_not_served(monkeypatch):
    from pantograph_control.nodes.follow_joint_trajectory import make_action_server

    for name in ("control_msgs", "control_msgs.action"):  # as the pip install, where it does not exist
        monkeypatch.setitem(sys.modules, name, None)
    lines = []
    interface = SimpleNamespace(node=SimpleNamespace(get_logger=lambda: SimpleNamespace(info=lines.append)))
    assert make_action_server(interface) is None
    assert len(lines) == 1 and "follow_joint_trajectory action not served: control_msgs cannot be imported" in lines[0]


def test_a_goal_follows_the_joint_trajectory_path_and_succeeds(node):
    q0 = node.commands.commander.trajectory.start.q_m
    request = _request([(0.5, q0 + [0.01, 0.0, 0.0]), (1.0, q0)],
                       goal_tolerance=[(n, 1e-4, 0.0, 0.0) for n in NAMES])
    goal = Goal(node.commands.action, request, goal_id=1)
    assert goal.result is None and node.commands.commander.kind == "joint_trajectory"
    assert node.commands.commander.end_s == pytest.approx(1.0)
    result = _follow_plan(node, goal, np.arange(0.0, 1.5, 0.01))
    assert goal.handle.status == "succeeded" and result.error_code == 0
    assert result.error_string == "Goal successfully reached!"
    node.commands.publish_state()  # no feedback once the goal has ended
    assert not goal.handle.feedback


def test_feedback_carries_desired_actual_and_error(node):
    q0 = node.commands.commander.trajectory.start.q_m
    goal = Goal(node.commands.action, _request([(1.0, q0 + [0.01, 0.0, 0.0])]), goal_id=1)
    plan = node.commands.commander.trajectory.plan
    q, qd, qdd = plan.state(0.5)
    _joint_state(node, 0.5, q - [0.001, 0.0, 0.0], qd)
    node.commands.publish_state()  # motion_state's timer sends the feedback
    feedback = goal.handle.feedback[-1]
    assert feedback.joint_names == list(NAMES)
    np.testing.assert_allclose(feedback.desired.positions, q)
    np.testing.assert_allclose(feedback.desired.accelerations, qdd)
    np.testing.assert_allclose(feedback.actual.positions, q - [0.001, 0.0, 0.0])
    np.testing.assert_allclose(feedback.error.positions, [0.001, 0.0, 0.0], atol=1e-12)
    assert feedback.desired.time_from_start.nanosec == 500_000_000
    assert goal.result is None


@pytest.mark.parametrize("names, offsets, code, why", [  # offsets [m] from the start, at time_from_start [s]
    (("slider_x", "slider_y", "elbow"), [(1.0, (0.01, 0.0, 0.0))], -2, "unknown joint name(s) ['elbow']"),
    (NAMES, [(1.0, (0.01, 0.0, 0.0)), (0.5, (0.0, 0.0, 0.0))], -1, "strictly increasing"),
    (NAMES, [(0.01, (0.01, 0.0, 0.0))], -1, "too fast"),
])
def test_a_refused_goal_is_aborted_with_its_code_and_reason(node, names, offsets, code, why):
    q0 = node.commands.commander.trajectory.start.q_m
    goal = Goal(node.commands.action, _request([(t, q0 + offset) for t, offset in offsets], names=names), goal_id=1)
    assert goal.handle.status == "aborted" and goal.result.error_code == code and why in goal.result.error_string
    assert node.commands.commander.refused == 1 and node.commands.commander.accepted == 0
    assert why in node.commands.commander.last_refusal  # kept for the diagnostics, as a topic refusal


def test_a_path_tolerance_violation_aborts_and_brakes_to_rest(node):
    q0 = node.commands.commander.trajectory.start.q_m
    request = _request([(1.0, q0 + [0.01, 0.0, 0.0])], path_tolerance=[("slider_y", 5e-4, 0.0, 0.0)])
    goal = Goal(node.commands.action, request, goal_id=1)
    result = _follow_plan(node, goal, np.arange(0.0, 1.0, 0.01), offset=(0.0, 6e-4, 0.0))
    assert goal.handle.status == "aborted" and result.error_code == -4
    assert "slider_y position error -0.0006 m > 0.0005" in result.error_string
    assert node.commands.commander.kind == "stop"  # braking from the first sample's plan state


def test_goal_time_tolerance_exceeded(node):
    q0 = node.commands.commander.trajectory.start.q_m
    request = _request([(0.5, q0 + [0.005, 0.0, 0.0])], goal_tolerance=[("slider_x", 1e-4, 0.0, 0.0)],
                       goal_time_s=0.2)
    goal = Goal(node.commands.action, request, goal_id=1)
    result = _follow_plan(node, goal, np.arange(0.0, 1.0, 0.01), offset=(2e-4, 0.0, 0.0))
    assert goal.handle.status == "aborted" and result.error_code == -5
    assert "goal_time_tolerance exceeding by" in result.error_string


def test_a_new_command_preempts_the_goal(node):
    from geometry_msgs.msg import PointStamped

    q0 = node.commands.commander.trajectory.start.q_m
    first = Goal(node.commands.action, _request([(1.0, q0 + [0.01, 0.0, 0.0])]), goal_id=1)
    second = Goal(node.commands.action, _request([(2.0, q0 + [0.0, 0.01, 0.0])]), goal_id=2)
    assert first.step().error_code == -1 and first.handle.status == "aborted"
    assert first.result.error_string == "Current goal cancelled due to new incoming action."
    assert second.result is None
    goal_msg = PointStamped()
    goal_msg.point.x, goal_msg.point.y, goal_msg.point.z = (START_E + [0.01, 0.0, 0.0]).tolist()
    node.commands._on_goal(goal_msg)  # a topic command replaces the goal's trajectory too
    assert second.step().error_code == -1 and node.commands.commander.kind == "goal"


def test_cancel_brakes_to_rest_and_ends_the_goal_canceled(node):
    from rclpy.action import CancelResponse

    q0 = node.commands.commander.trajectory.start.q_m
    goal = Goal(node.commands.action, _request([(1.0, q0 + [0.01, 0.0, 0.0])]), goal_id=7)
    cancel = node.commands.action.callbacks["cancel_callback"]
    assert cancel(SimpleNamespace(goal_id=8)) == CancelResponse.REJECT  # not the active goal
    assert cancel(goal.handle) == CancelResponse.ACCEPT
    goal.handle.is_cancel_requested = True  # rclpy: the goal is now canceling
    node.commands.publish_state()  # the next motion_state tick handles it
    assert goal.step().error_code == 0 and goal.handle.status == "canceled"
    assert node.commands.commander.kind == "stop" and node.commands.action.active is None


def test_a_multi_dof_trajectory_is_refused(node):
    q0 = node.commands.commander.trajectory.start.q_m
    request = _request([(1.0, q0 + [0.01, 0.0, 0.0])])
    request.multi_dof_trajectory = SimpleNamespace(points=[object()])
    goal = Goal(node.commands.action, request, goal_id=1)
    assert goal.result.error_code == -1 and "multi_dof_trajectory has 1 points" in goal.result.error_string
    assert node.commands.commander.refused == 1 and node.commands.commander.accepted == 0
