"""Commanding the arm through the real nodes (lockstep, in one process): goal, waypoints, replacement, refusals.

Waiting uses ``spin_until`` with generous limits; what is asserted is where the arm went,
what ``motion_state`` and ``/diagnostics`` say, never latency.
"""

from __future__ import annotations

import numpy as np
import pytest

from ros_harness import *  # noqa: F401,F403
from ros_harness import spin_until

pytestmark = pytest.mark.ros

START_E = np.array([0.855, -0.0145, 0.0])  # trajectories.commanded.start_m


class Client:
    """A user's node: publishes commands, records E, motion_state and the trajectory node's diagnostics."""

    def __init__(self, context):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped
        from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

        from pantograph_control.nodes.qos import topic_qos

        self.node = rclpy.create_node("client", namespace="pantograph", context=context)
        self.E: dict[int, np.ndarray] = {}
        self.state: dict = {}
        self.diagnostics: dict = {}
        self.goal = self.node.create_publisher(PointStamped, "goal", 10)
        self.joint_trajectory = self.node.create_publisher(JointTrajectory, "joint_trajectory", 10)
        self.cartesian = self.node.create_publisher(MultiDOFJointTrajectory, "cartesian_trajectory", 10)
        self.node.create_subscription(PointStamped, "end_effector", self._on_E, topic_qos("lockstep").end_effector)
        self.node.create_subscription(DiagnosticArray, "motion_state", self._on_state, 10)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)

    def _on_E(self, msg):
        from pantograph_control.nodes.conversions import time_to_ns

        self.E[time_to_ns(msg.header.stamp)] = np.array([msg.point.x, msg.point.y, msg.point.z])

    def _on_state(self, msg):
        status = msg.status[0]
        self.state = {"state": status.message, **{kv.key: kv.value for kv in status.values}}

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if status.name.endswith("trajectory_node"):
                self.diagnostics = {kv.key: kv.value for kv in status.values}

    @property
    def now_ns(self) -> int:
        return max(self.E, default=-1)

    def E_at(self, t_s: float) -> np.ndarray:
        return self.E[int(round(t_s * 1000)) * 1_000_000]

    def send_goal(self, E, frame="world"):
        from geometry_msgs.msg import PointStamped

        msg = PointStamped()
        msg.header.frame_id = frame
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in E)
        self.goal.publish(msg)

    def send_cartesian(self, points, duration_s=1.0, rotation=(0.0, 0.0, 0.0, 1.0)):
        from builtin_interfaces.msg import Duration
        from geometry_msgs.msg import Transform
        from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

        msg = MultiDOFJointTrajectory(joint_names=["end_effector"])
        for i, E in enumerate(points, start=1):
            transform = Transform()
            transform.translation.x, transform.translation.y, transform.translation.z = (float(v) for v in E)
            transform.rotation.x, transform.rotation.y, transform.rotation.z, transform.rotation.w = rotation
            msg.points.append(MultiDOFJointTrajectoryPoint(transforms=[transform],
                                                           time_from_start=Duration(sec=int(i * duration_s))))
        self.cartesian.publish(msg)

    def send_joints(self, names, times, positions):
        from builtin_interfaces.msg import Duration
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        msg = JointTrajectory(joint_names=list(names))
        for t, q in zip(times, positions):
            sec, nanosec = divmod(int(round(t * 1e9)), 1_000_000_000)
            msg.points.append(JointTrajectoryPoint(positions=[float(v) for v in q],
                                                   time_from_start=Duration(sec=sec, nanosec=nanosec)))
        self.joint_trajectory.publish(msg)


@pytest.fixture
def arm(ros_context):
    """The three nodes in lockstep with trajectory.name commanded (FFOPID), and a client."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from pantograph_control.nodes.controller_node import ControllerNode
    from pantograph_control.nodes.plant_node import PlantNode
    from pantograph_control.nodes.trajectory_node import TrajectoryNode

    params = [Parameter("clock_mode", value="lockstep"), Parameter("trajectory.name", value="commanded"),
              Parameter("controller.type", value="ffopid"), Parameter("diagnostics_period_s", value=0.1)]
    client = Client(ros_context)
    nodes = [PlantNode(parameter_overrides=params, context=ros_context),
             ControllerNode(parameter_overrides=params, context=ros_context),
             TrajectoryNode(parameter_overrides=params, context=ros_context)]
    executor = SingleThreadedExecutor(context=ros_context)
    for node in [client.node, *nodes]:
        executor.add_node(node)
    try:
        yield client, executor, nodes[2]
    finally:
        for node in [*nodes, client.node]:
            node.destroy_node()


def run_until(executor, client, t_s, timeout_s=120.0):
    assert spin_until(executor, lambda: client.now_ns >= int(t_s * 1e9), timeout_s), client.now_ns


def test_goal_then_waypoints_replaced_mid_motion(arm):
    client, executor, trajectory_node = arm
    run_until(executor, client, 0.05)
    assert client.state["state"] == "waiting for the first command"
    np.testing.assert_allclose(client.E_at(0.05), START_E, atol=1e-6)  # held at the start point

    goal = START_E + [0.06, 0.0, 0.08]  # 0.1 m: 0.375 s at the default limits
    client.send_goal(goal)
    assert spin_until(executor, lambda: trajectory_node.commands.commander.accepted == 1, 30.0)
    end_s = trajectory_node.commands.commander.end_s
    run_until(executor, client, end_s + 0.1)
    np.testing.assert_allclose(client.E_at(end_s + 0.1), goal, atol=1e-4)
    assert client.state["state"] == "holding" and client.state["command"] == "goal"
    assert float(client.state["progress"]) == 1.0 and float(client.state["error_m"]) < 1e-4

    # Three slider waypoints, names in another order, replaced half way by a goal.
    q0 = goal / np.array([5.75, -4.75, -4.75])
    order = ["slider_z", "slider_x", "slider_y"]
    waypoints = [q0 + [0.005, 0.005, 0.0], q0 + [0.01, 0.0, 0.005], q0]
    client.send_joints(order, [0.3, 0.6, 0.9], [[p[2], p[0], p[1]] for p in waypoints])
    assert spin_until(executor, lambda: trajectory_node.commands.commander.accepted == 2, 30.0)
    start_s = trajectory_node.commands.commander.start_s
    run_until(executor, client, start_s + 0.45)
    assert client.state["command"] == "joint_trajectory" and client.state["state"] == "moving"
    second = START_E + [0.0, 0.02, 0.0]
    client.send_goal(second)
    assert spin_until(executor, lambda: trajectory_node.commands.commander.accepted == 3, 30.0)
    end_s = trajectory_node.commands.commander.end_s
    run_until(executor, client, end_s + 0.1)
    np.testing.assert_allclose(client.E_at(end_s + 0.1), second, atol=1e-4)
    # The path went through the first waypoint and never jumped (the replacement is C2).
    E = np.array([client.E[k] for k in sorted(client.E)])
    assert np.abs(np.diff(E, axis=0)).max() < 0.5 * 1e-3 * 1.01  # below max_speed * T
    np.testing.assert_allclose(client.E_at(start_s + 0.3), waypoints[0] * [5.75, -4.75, -4.75], atol=1e-4)
    assert trajectory_node.commands.commander.refused == 0


def test_refused_commands_leave_the_motion_unchanged(arm):
    client, executor, trajectory_node = arm
    run_until(executor, client, 0.02)
    goal = START_E + [0.05, 0.0, 0.0]
    client.send_goal(goal)
    commander = trajectory_node.commands.commander
    assert spin_until(executor, lambda: commander.accepted == 1, 30.0)
    plan = trajectory_node.config.trajectory.plan
    refusals = [
        (lambda: client.send_goal([1.2, 0.0, 0.0]), "outside the workspace"),
        (lambda: client.send_goal(goal, frame="tool0"), "is not 'world'"),
        (lambda: client.send_joints(["slider_x", "slider_y", "elbow"], [1.0], [[0.15, 0.0, 0.0]]), "unknown joint"),
        (lambda: client.send_joints(["slider_x", "slider_y", "slider_z"], [1.0], [[np.nan, 0.0, 0.0]]),
         "not finite"),
        (lambda: client.send_joints(["slider_x", "slider_y", "slider_z"], [0.5, 0.2], [[0.15, 0.0, 0.0]] * 2),
         "strictly increasing"),
        (lambda: client.send_cartesian([goal], rotation=(0.0, 0.0, 0.7071, 0.7071)), "translations only"),
        (lambda: client.send_joints(["slider_x", "slider_y", "slider_z"], [0.02], [[0.16, 0.0, 0.0]]), "too fast"),
    ]
    for count, (send, reason) in enumerate(refusals, start=1):
        send()
        assert spin_until(executor, lambda: commander.refused == count, 30.0), reason
        assert reason in commander.last_refusal
    assert trajectory_node.config.trajectory.plan is plan  # unchanged
    end_s = commander.end_s
    run_until(executor, client, end_s + 0.3)
    np.testing.assert_allclose(client.E_at(end_s + 0.1), goal, atol=1e-4)  # the goal was reached all the same
    assert spin_until(executor, lambda: client.diagnostics.get("commands_refused") == str(len(refusals)), 30.0)
    assert "too fast" in client.diagnostics["last_command_refusal"]
    assert client.state["refused"] == str(len(refusals))


@pytest.mark.parametrize("clock_mode, trajectory, reason, state", [
    # A paper trajectory is never preempted.
    ("lockstep", "sine_20", "trajectory.name is 'sine_20'", "never preempted"),
    # Real time, no controller subscribed yet: t = 0 is not fixed.
    ("realtime", "commanded", "no controller has subscribed yet", "waiting for a controller to subscribe"),
])
def test_a_trajectory_node_alone_refuses_commands(ros_context, clock_mode, trajectory, reason, state):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from pantograph_control.nodes.trajectory_node import TrajectoryNode

    node = TrajectoryNode(parameter_overrides=[Parameter("clock_mode", value=clock_mode),
                                               Parameter("trajectory.name", value=trajectory)], context=ros_context)
    client = Client(ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    for n in (node, client.node):
        executor.add_node(n)
    try:
        assert spin_until(executor, lambda: client.goal.get_subscription_count() > 0, 30.0)
        client.send_goal(START_E + [0.01, 0.0, 0.0])
        assert spin_until(executor, lambda: node.commands.commander.refused == 1, 30.0)
        assert reason in node.commands.commander.last_refusal
        assert spin_until(executor, lambda: state in client.state.get("state", ""), 30.0)
    finally:
        node.destroy_node()
        client.node.destroy_node()


def test_pantograph_goal_reports_acceptance_and_refusal(ros_context, ros_domain):
    """The console script against a trajectory node alone (lockstep, no /clock: t = 0 for ever)."""
    import subprocess
    import sys
    import threading

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from pantograph_control.nodes.trajectory_node import TrajectoryNode

    node = TrajectoryNode(parameter_overrides=[Parameter("clock_mode", value="lockstep"),
                                               Parameter("trajectory.name", value="commanded")], context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    done = threading.Event()

    def spin():
        while not done.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin)
    spinner.start()
    try:
        def goal(*argv):
            return subprocess.run([sys.executable, "-m", "pantograph_control.tools.goal", *argv, "--wait", "60"],
                                  env=ros_environment(ros_domain), capture_output=True, text=True, timeout=120)

        accepted = goal("0.9", "0.0", "0.02", "--duration", "2")
        assert accepted.returncode == 0, accepted.stderr
        assert "accepted" in accepted.stdout and "0.9" in accepted.stdout
        assert node.commands.commander.kind == "cartesian_trajectory"
        assert node.commands.commander.end_s == pytest.approx(2.0)
        refused = goal("0.95", "0.0", "0.02", "--duration", "0.01")
        assert refused.returncode == 2 and "refused: too fast" in refused.stdout, refused.stdout + refused.stderr
    finally:
        done.set()
        spinner.join()
        node.destroy_node()


def test_a_parameter_change_keeps_the_commanded_motion(ros_context):
    """trajectory.window_s set at run time builds a new configuration: the accepted plan carries over."""
    from rclpy.parameter import Parameter

    from pantograph_control.nodes.trajectory_node import TrajectoryNode

    node = TrajectoryNode(parameter_overrides=[Parameter("clock_mode", value="lockstep"),
                                               Parameter("trajectory.name", value="commanded")], context=ros_context)
    try:
        commander = node.commands.commander
        commander.goal(0.0, None, START_E + [0.02, 0.0, 0.0])
        plan = node.config.trajectory.plan
        assert node.set_parameters([Parameter("trajectory.window_s", value=0.3)])[0].successful
        assert node.config.window_points == 301
        assert node.config.trajectory.plan is plan and commander.trajectory is node.config.trajectory
    finally:
        node.destroy_node()
