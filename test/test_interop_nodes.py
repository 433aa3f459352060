"""ros2_control interop and the one-source rule through the real nodes (lockstep, in one process).

The peer plays a ros2_control stack in miniature, on its exact message types and topic names:
joint_state_broadcaster (``/joint_states``, other joints and another order), a
JointGroupEffortController (``/effort_controller/commands``, ``std_msgs/Float64MultiArray`` in
its joints' order) and topic_based_ros2_control's hardware (``/robot_joint_states`` in,
``/robot_joint_commands`` out, ``JointState`` efforts). Lockstep: what is asserted is where the
arm went and what was refused, never latency.
"""

from __future__ import annotations

import numpy as np
import pytest

from ros_harness import *  # noqa: F401,F403
from ros_harness import spin_until

pytestmark = pytest.mark.ros

START_E = np.array([0.855, -0.0145, 0.0])  # trajectories.commanded.start_m
ROBOT = ["rail_x", "rail_y", "rail_z"]
CONTROLLER_JOINTS = ["rail_z", "rail_x", "rail_y"]  # the effort controller's yaml order


class Ros2ControlPeer:
    """joint_state_broadcaster + JointGroupEffortController + topic_based_ros2_control, reduced to their topics."""

    def __init__(self, context):
        import rclpy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        self.node = rclpy.create_node("controller_manager", context=context)
        self.JointState = JointState
        self.broadcast = self.node.create_publisher(JointState, "/joint_states", 10)
        self.hardware_commands = self.node.create_publisher(JointState, "/robot_joint_commands", 10)
        self.node.create_subscription(JointState, "/robot_joint_states", self._on_hardware_state, 10)
        self.node.create_subscription(Float64MultiArray, "/effort_controller/commands", self._on_commands, 10)
        self.commands = 0

    def _on_hardware_state(self, msg):
        """read(): the hardware's state, broadcast as joint_state_broadcaster does (its own order, a gripper)."""
        order = [msg.name.index(name) for name in ("rail_z", "rail_y", "rail_x")]
        out = self.JointState(name=["gripper_joint", "rail_z", "rail_y", "rail_x"])
        out.header.stamp = msg.header.stamp
        out.position = [0.0] + [msg.position[k] for k in order]
        out.velocity = [0.0] + [msg.velocity[k] for k in order]
        out.effort = [0.0] + [msg.effort[k] for k in order]
        self.broadcast.publish(out)

    def _on_commands(self, msg):
        """write(): the effort controller's command to the hardware, as topic_based_ros2_control sends it."""
        self.commands += 1
        out = self.JointState(name=list(CONTROLLER_JOINTS), effort=list(msg.data))
        out.header.stamp = self.node.get_clock().now().to_msg()
        self.hardware_commands.publish(out)


def test_the_controller_drives_a_ros2_control_robot_through_its_topics(ros_context):
    """Controller -> /effort_controller/commands -> topic_based hardware -> plant -> /joint_states -> controller."""
    from geometry_msgs.msg import PointStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from pantograph_control.nodes.controller_node import ControllerNode
    from pantograph_control.nodes.plant_node import PlantNode
    from pantograph_control.nodes.trajectory_node import TrajectoryNode

    common = [Parameter("clock_mode", value="lockstep"), Parameter("trajectory.name", value="commanded"),
              Parameter("interop.joint_names", value=", ".join(ROBOT))]
    controller_params = [*common, Parameter("controller.type", value="ffopid"),
                         Parameter("interop.joint_states_topic", value="/joint_states"),
                         Parameter("interop.effort_commands_topic", value="/effort_controller/commands"),
                         Parameter("interop.command_joints", value=", ".join(CONTROLLER_JOINTS))]
    plant_params = [*common, Parameter("interop.commands_topic", value="/robot_joint_commands"),
                    Parameter("interop.states_topic", value="/robot_joint_states")]
    peer = Ros2ControlPeer(ros_context)
    # The controller's own force_command goes to /arm/force_command, which no plant reads: the plant is
    # driven through the ros2_control topics only.
    plant = PlantNode(parameter_overrides=plant_params, context=ros_context)
    controller = ControllerNode(parameter_overrides=controller_params, namespace="arm", context=ros_context)
    trajectory = TrajectoryNode(parameter_overrides=common, namespace="arm", context=ros_context)
    nodes = [plant, controller, trajectory]
    executor = SingleThreadedExecutor(context=ros_context)
    for node in [peer.node, *nodes]:
        executor.add_node(node)
    try:
        assert spin_until(executor, lambda: plant.loop.steps >= 50, 60.0), (plant.loop.counters, peer.commands)
        assert plant.loop.counters["commands"] >= 50 and peer.commands >= 50
        goal_pub = peer.node.create_publisher(PointStamped, "/arm/goal", 10)
        goal = START_E + [0.02, 0.0, 0.0]
        msg = PointStamped()
        msg.header.frame_id = "world"
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in goal)
        assert spin_until(executor, lambda: goal_pub.get_subscription_count() > 0, 10.0)
        goal_pub.publish(msg)
        assert spin_until(executor, lambda: trajectory.commands.commander.accepted == 1, 30.0)
        end_ns = int((trajectory.commands.commander.end_s + 0.1) * 1e9)
        assert spin_until(executor, lambda: plant.loop.sim_time_ns() >= end_ns, 120.0), plant.loop.counters
        np.testing.assert_allclose(plant.plant.end_effector(), goal, atol=1e-4)  # it went there, commanded through ros2_control's topics
        refused = {k: v for k, v in plant.loop.counters.items() if k.startswith("refused") and v}
        assert not refused and plant.sources.refused_total == 0, (refused, plant.sources.report())
    finally:
        for node in [*nodes, peer.node]:
            node.destroy_node()


class RecordingLogger:
    """A node's logger that keeps the warnings (and still logs them)."""

    def __init__(self, logger):
        self._logger, self.warnings = logger, []

    def warning(self, message, **kwargs):
        self.warnings.append(message)
        return self._logger.warning(message, **kwargs)

    def __getattr__(self, name):
        return getattr(self._logger, name)


def test_a_second_command_source_is_refused_and_named_until_the_first_goes_away(ros_context):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from pantograph_control.nodes import conversions as cv
    from pantograph_control.nodes.controller_node import ControllerNode
    from pantograph_control.nodes.plant_node import PlantNode
    from pantograph_control.nodes.qos import topic_qos
    from pantograph_control.nodes.trajectory_node import TrajectoryNode

    params = [Parameter("clock_mode", value="lockstep"), Parameter("trajectory.name", value="commanded"),
              Parameter("controller.type", value="ffopid"), Parameter("diagnostics_period_s", value=0.1)]
    # release_s longer than any wait below: the first goes away by leaving the graph, not by silence.
    plant = PlantNode(parameter_overrides=[*params, Parameter("command_source.release_s", value=60.0)],
                      context=ros_context)
    log = RecordingLogger(plant.get_logger())
    plant.get_logger = lambda: log
    first = ControllerNode(parameter_overrides=params, context=ros_context)
    trajectory = TrajectoryNode(parameter_overrides=params, context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (plant, first, trajectory):
        executor.add_node(node)
    second = stray = None
    try:
        assert spin_until(executor, lambda: plant.loop.steps >= 20, 60.0), plant.loop.counters
        assert plant.sources.owner.startswith("/pantograph/controller_node#")
        # A second controller (another node name), answering the same states.
        second = ControllerNode(parameter_overrides=params, context=ros_context,
                                cli_args=["--ros-args", "-r", "__node:=controller_b"])
        executor.add_node(second)
        steps = plant.loop.steps
        assert spin_until(executor, lambda: plant.sources.refused_total >= 20, 60.0), plant.sources.report()
        assert plant.loop.steps >= steps + 19  # the first kept driving
        assert plant.sources.owner.startswith("/pantograph/controller_node#")
        named = [w for w in log.warnings if "second source" in w]
        assert len(named) == 1 and "/pantograph/controller_b" in named[0], log.warnings
        # A stray unnamed publisher (as `ros2 topic pub`): refused too, its node named from the graph.
        stray = rclpy.create_node("stray", namespace="pantograph", context=ros_context)
        executor.add_node(stray)
        pub = stray.create_publisher(cv.JointState, "force_command", topic_qos("lockstep").force_command)
        assert spin_until(executor, lambda: pub.get_subscription_count() > 0, 10.0)
        pub.publish(cv.force_command_msg(plant.loop.state_stamp_ns, [1.0e4, 0.0, 0.0]))
        assert spin_until(executor, lambda: plant.sources.refused.get("", 0) == 1, 10.0), plant.sources.report()
        named = [w for w in log.warnings if "second source, unnamed" in w]
        assert len(named) == 1 and "/pantograph/stray" in named[0], log.warnings
        stray.destroy_node()
        executor.remove_node(stray)
        stray = None
        # The first goes away (its node leaves the graph): the second takes over and drives.
        executor.remove_node(first)
        first.destroy_node()
        first = None
        assert spin_until(executor, lambda: plant.sources.takeovers == 1, 30.0), plant.sources.report()
        assert plant.sources.owner.startswith("/pantograph/controller_b#")
        steps = plant.loop.steps
        assert spin_until(executor, lambda: plant.loop.steps >= steps + 20, 60.0), plant.loop.counters
        report = plant.sources.report()
        assert report["source_takeovers"] == "1" and report["command_source"] == "/pantograph/controller_b"
    finally:
        for node in (plant, first, second, trajectory, stray):
            if node is not None:
                node.destroy_node()


def test_the_plants_joint_commands_are_read_by_name_and_bad_ones_refused_and_counted(ros_context):
    """topic_based_ros2_control commands, callbacks called directly (lockstep: each valid one is a step)."""
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from pantograph_control.nodes.plant_node import PlantNode

    plant = PlantNode(parameter_overrides=[Parameter("clock_mode", value="lockstep"),
                                           Parameter("interop.joint_names", value=", ".join(ROBOT)),
                                           Parameter("interop.commands_topic", value="/robot_joint_commands")],
                      context=ros_context)
    try:
        hold = JointState(name=["rail_y", "rail_z", "rail_x"], effort=[-198.0, 0.0, -165.0])
        plant._on_joint_command(hold)
        assert plant.loop.steps == 1 and plant.loop.counters["commands"] == 1
        # The state published after the step carries the force applied over it, in x, y, z.
        np.testing.assert_allclose(plant._state_msg.msg.effort, [-165.0, -198.0, 0.0])
        for bad, counter in ((JointState(name=["rail_x", "rail_y"], effort=[0.0, 0.0]), "refused_names"),
                             (JointState(name=list(ROBOT), effort=[0.0]), "refused_size"),
                             (JointState(name=list(ROBOT), effort=[0.0, float("nan"), 0.0]), "refused_nonfinite")):
            plant._on_joint_command(bad)
            assert plant.loop.counters[counter] == 1, (counter, plant.loop.counters)
        assert plant.loop.steps == 1  # none of them stepped the plant
        assert plant.sources.refused_total == 0  # one (unnamed) source throughout
    finally:
        plant.destroy_node()
