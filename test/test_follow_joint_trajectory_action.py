"""follow_joint_trajectory through rclpy's action transport, on the three nodes in lockstep (one process).

Runs only where ``control_msgs`` imports (ROS from apt); the pip install has none, so it skips there
(docs/ros_interface.md, "The follow_joint_trajectory action", says how it was run without apt ROS).
Waiting uses ``spin_until`` with generous limits; what is asserted is the results, never latency.
"""

from __future__ import annotations

import numpy as np
import pytest

from ros_harness import *  # noqa: F401,F403
from ros_harness import spin_until

pytestmark = pytest.mark.ros
control_msgs = pytest.importorskip("control_msgs.action", reason="control_msgs: ROS from apt only")

NAMES = ["slider_x", "slider_y", "slider_z"]


@pytest.fixture(params=["single", "events"])
def arm(ros_context, request):
    """The three nodes in lockstep with trajectory.name commanded (FFOPID), and an action client, on the
    single-threaded executor (lockstep's) and on the EventsExecutor (real time's)."""
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from pantograph_control.nodes.controller_node import ControllerNode
    from pantograph_control.nodes.plant_node import PlantNode
    from pantograph_control.nodes.trajectory_node import TrajectoryNode

    import rclpy

    params = [Parameter("clock_mode", value="lockstep"), Parameter("trajectory.name", value="commanded"),
              Parameter("controller.type", value="ffopid")]
    client = rclpy.create_node("client", namespace="pantograph", context=ros_context)
    nodes = [PlantNode(parameter_overrides=params, context=ros_context),
             ControllerNode(parameter_overrides=params, context=ros_context),
             TrajectoryNode(parameter_overrides=params, context=ros_context)]
    action = ActionClient(client, control_msgs.FollowJointTrajectory, "follow_joint_trajectory")
    if request.param == "events":
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor(context=ros_context)
    else:
        executor = SingleThreadedExecutor(context=ros_context)
    for node in [client, *nodes]:
        executor.add_node(node)
    assert nodes[2].commands.action is not None
    assert spin_until(executor, lambda: action.server_is_ready(), 30.0)
    try:
        yield executor, action, nodes[2]
    finally:
        action.destroy()
        for node in [*nodes, client]:
            node.destroy_node()


def _goal(node, offsets, names=NAMES, path=None, goal=None, goal_time_s=0.0):
    """A FollowJointTrajectory goal through ``(time_from_start, offset from the start [m])`` points."""
    from trajectory_msgs.msg import JointTrajectoryPoint

    from pantograph_control.nodes.conversions import s_to_duration

    q0 = node.commands.commander.trajectory.start.q_m
    request = control_msgs.FollowJointTrajectory.Goal()
    request.trajectory.joint_names = list(names)
    request.trajectory.points = [JointTrajectoryPoint(positions=(q0 + offset).tolist(), time_from_start=s_to_duration(t))
                                 for t, offset in offsets]
    for field, value in (("path_tolerance", path), ("goal_tolerance", goal)):
        if value is not None:
            from control_msgs.msg import JointTolerance

            setattr(request, field, [JointTolerance(name=n, position=value) for n in NAMES])
    request.goal_time_tolerance = s_to_duration(goal_time_s)
    return request


def _send(executor, action, request, feedback=None):
    future = action.send_goal_async(request, feedback_callback=feedback)
    assert spin_until(executor, future.done, 60.0)
    handle = future.result()
    assert handle.accepted  # every goal is accepted; a refused one is aborted with its code
    return handle


def _result(executor, handle):
    future = handle.get_result_async()
    assert spin_until(executor, future.done, 120.0)
    return future.result()


def test_goal_succeeds_refusals_and_path_violation_abort(arm):
    from action_msgs.msg import GoalStatus

    executor, action, node = arm
    feedback = []
    handle = _send(executor, action, _goal(node, [(0.5, [0.01, 0.0, 0.0]), (1.0, [0.0, 0.0, 0.0])], goal=1e-4,
                                           goal_time_s=0.5), feedback.append)
    done = _result(executor, handle)
    assert done.status == GoalStatus.STATUS_SUCCEEDED, done.result.error_string
    assert done.result.error_code == 0 and done.result.error_string == "Goal successfully reached!"
    assert feedback and list(feedback[-1].feedback.joint_names) == NAMES
    assert max(abs(e) for f in feedback for e in f.feedback.error.positions) < 1e-4

    refused = _result(executor, _send(executor, action, _goal(node, [(1.0, [0.01, 0, 0])], names=NAMES[:2] + ["x"])))
    assert refused.status == GoalStatus.STATUS_ABORTED and refused.result.error_code == -2
    assert "unknown joint name(s) ['x']" in refused.result.error_string

    violated = _result(executor, _send(executor, action, _goal(node, [(1.0, [0.02, 0.0, 0.0])], path=1e-9)))
    assert violated.status == GoalStatus.STATUS_ABORTED and violated.result.error_code == -4
    assert "path tolerance violation" in violated.result.error_string


def test_cancel_brakes_to_rest(arm):
    from action_msgs.msg import GoalStatus

    executor, action, node = arm
    feedback = []
    handle = _send(executor, action, _goal(node, [(2.0, [0.02, 0.0, 0.0])]), feedback.append)
    assert spin_until(executor, lambda: len(feedback) >= 3, 60.0)
    cancel = handle.cancel_goal_async()
    assert spin_until(executor, cancel.done, 30.0) and cancel.result().goals_canceling
    done = _result(executor, handle)
    assert done.status == GoalStatus.STATUS_CANCELED and done.result.error_code == 0
    assert node.commands.commander.kind == "stop"
    end_s = node.commands.commander.end_s
    assert end_s < 2.0 and np.isfinite(end_s)  # braking ends before the goal's last point
