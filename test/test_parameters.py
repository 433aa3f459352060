"""Run-time parameters of the controller node, through the SetParameters service.

The service is what ``ros2 param set`` calls. The controller node runs in the
test process (lockstep mode, so every joint state the test publishes gets
exactly one command and nothing depends on timing). Its commands are compared
with a reference :class:`ControlLoop` fed the same inputs: a refused change
must leave the commands identical to the untouched reference, an accepted one
must make them equal to a reference reconfigured at the same tick.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ros_harness import *  # noqa: F401,F403
from ros_harness import spin_until

from pantograph_control.core.settings import Settings

pytestmark = pytest.mark.ros

NODE = "/pantograph/controller_node"


class Rig:
    """Controller node + a driver node that plays the plant and the trajectory node."""

    def __init__(self, context):
        import rclpy
        from rcl_interfaces.srv import SetParameters
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        from pantograph_control.nodes import conversions as cv
        from pantograph_control.core.control_loop import ControlLoop, build_controller_config
        from pantograph_control.nodes.controller_node import ControllerNode
        from pantograph_control.nodes.qos import topic_qos
        from pantograph_control.core.setpoint_stream import build_trajectory_config, window_at
        from pantograph_control.nodes.parameters import load_defaults

        self.cv = cv
        self.build = build_controller_config
        self.defaults = load_defaults()
        lockstep = [Parameter("clock_mode", value="lockstep")]
        self.node = ControllerNode(parameter_overrides=lockstep, context=context)
        self.driver = rclpy.create_node("driver", namespace="pantograph", context=context)
        qos = topic_qos("lockstep")
        self.pub_state = self.driver.create_publisher(JointState, "joint_states", qos.joint_states)
        self.pub_traj = self.driver.create_publisher(JointTrajectory, "trajectory", qos.trajectory)
        self.commands: dict[int, np.ndarray] = {}
        self.driver.create_subscription(
            JointState, "force_command",
            lambda m: self.commands.setdefault(cv.time_to_ns(m.header.stamp), np.array(m.effort)),
            qos.force_command)
        self.client = self.driver.create_client(SetParameters, f"{NODE}/set_parameters")
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.driver)

        document = dict(self.defaults)
        document["trajectory"] = {"name": "sine_20", "window_s": 1.0}
        traj_config = build_trajectory_config(Settings.from_document(document))
        self.window = window_at(traj_config, 0, 0)
        # A reference loop with its own controller, built from the node's current parameters.
        self.reference = ControlLoop(build_controller_config(Settings.from_document(self._document())),
                                     hold_when_uncovered=False)
        self.reference.add_window(self.window)
        self.k = 0
        self.q = self.window.q[0].copy()
        assert spin_until(self.executor, lambda: self.pub_traj.get_subscription_count() > 0
                          and self.pub_state.get_subscription_count() > 0, 10.0)
        self.pub_traj.publish(cv.window_to_msg(self.window))

    def _document(self, changes=None):
        document = self.node.params.document()
        if changes:
            document = self.node.params.document(changes)
        return document

    def tick(self) -> tuple[np.ndarray, np.ndarray]:
        """One lockstep exchange; returns (node command, reference command)."""
        t_ns = self.k * 1_000_000
        # A plausible measured state near the setpoint (its exact value does not matter).
        q = self.window.q[self.k] + 1e-4 * np.array([1.0, -1.0, 0.5])
        qd = self.window.qd[self.k]
        self.pub_state.publish(self.cv.joint_state_msg(t_ns, q, qd, np.zeros(3)))
        assert spin_until(self.executor, lambda: t_ns in self.commands, 10.0), f"no command for tick {self.k}"
        expected = self.reference.step(t_ns, q, qd).force_N
        self.k += 1
        return self.commands[t_ns], expected

    def set(self, name, value):
        """Call SetParameters (as `ros2 param set` does); returns the SetParametersResult."""
        return self.set_many([(name, value)])[0]

    def set_many(self, pairs, atomically=False):
        """One SetParameters request (`ros2 param load`), or SetParametersAtomically; the results."""
        from rcl_interfaces.srv import SetParametersAtomically
        from rclpy.parameter import Parameter

        client = self.client
        if atomically:
            client = self.driver.create_client(SetParametersAtomically, f"{NODE}/set_parameters_atomically")
        request = client.srv_type.Request()
        request.parameters = [Parameter(name, value=value).to_parameter_msg() for name, value in pairs]
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done(), "the parameter service did not answer"
        return [future.result().result] if atomically else list(future.result().results)

    def close(self):
        self.node.destroy_node()
        self.driver.destroy_node()


@pytest.fixture
def rig(ros_context):
    rig = Rig(ros_context)
    try:
        yield rig
    finally:
        rig.close()


def invalid_cases(node):
    """The refused cases, built from the node's current gains (whatever the YAML holds)."""
    kp = list(node.get_parameter("controller.ffopid.Kp").value)
    k = list(node.get_parameter("controller.ffopid.K").value)
    return [
        ("negative gain", "controller.ffopid.K", [-1.0, *k[1:]], "must be > 0"),
        ("Kp^2 <= 2 Ki", "controller.ffopid.Ki", [kp[0] ** 2 / 2.0, kp[1] ** 2 / 4.0, kp[2] ** 2 / 4.0],
         "Kp^2 > 2 Ki"),
        ("unknown controller", "controller.type", "pid", "must be one of"),
        ("wrong array length", "controller.ffopid.Kp", kp[:2], "3 entries"),
        ("NaN in an array", "controller.ffopid.Kp", [kp[0], math.nan, kp[2]], "Kp[y] must be finite"),
        ("NaN", "controller.ffopid.gamma", math.nan, "out of range"),  # rclpy's range check
        ("above the range of an array entry", "controller.ffopid.K", [*k[:2], 2.0e8], "K[z] must be <= 1e+08"),
        ("read-only geometry", "geometry.a_m", 0.2, "read-only"),
    ]


def test_invalid_changes_are_refused_with_a_reason_and_the_loop_runs_unchanged(rig):
    INVALID = invalid_cases(rig.node)
    for _ in range(5):
        got, expected = rig.tick()
        np.testing.assert_array_equal(got, expected)
    before = {name: rig.node.get_parameter(name).value for _, name, _, _ in INVALID}
    for label, name, value, reason in INVALID:
        result = rig.set(name, value)
        assert not result.successful, label
        assert reason in result.reason, (label, result.reason)
        # The loop keeps running and is untouched: the next command equals the reference's.
        got, expected = rig.tick()
        np.testing.assert_array_equal(got, expected, err_msg=label)
    for _, name, _, _ in INVALID:
        after = rig.node.get_parameter(name).value
        assert np.array_equal(np.asarray(after, dtype=object), np.asarray(before[name], dtype=object)), name


def test_valid_gain_change_takes_effect_at_the_next_tick(rig):
    for _ in range(5):
        rig.tick()
    # A larger Kp keeps Choi's condition Kp^2 > 2 Ki whatever the current gains are.
    new_kp = [1.2 * v for v in rig.node.get_parameter("controller.ffopid.Kp").value]
    result = rig.set("controller.ffopid.Kp", new_kp)
    assert result.successful, result.reason
    assert list(rig.node.get_parameter("controller.ffopid.Kp").value) == pytest.approx(new_kp, rel=0, abs=0)
    untouched = rig.reference  # what the old gains would give
    import copy

    shadow = copy.deepcopy(untouched)
    rig.reference.reconfigure(rig.build(Settings.from_document(rig.node.params.document())))
    # Next tick: the node equals the reconfigured reference (bumpless handover), and differs
    # from what the old gains would have commanded over the following ticks.
    diverged = False
    for _ in range(20):
        t_ns = rig.k * 1_000_000
        got, expected = rig.tick()
        np.testing.assert_array_equal(got, expected)
        q = rig.window.q[rig.k - 1] + 1e-4 * np.array([1.0, -1.0, 0.5])
        old = shadow.step(t_ns, q, rig.window.qd[rig.k - 1]).force_N
        diverged |= not np.allclose(old, got, rtol=0, atol=1e-9)
    assert diverged, "the new gain had no effect"
    assert rig.node.loop.switches == 1


def test_controller_switch_is_bumpless(rig):
    for _ in range(10):
        last, _ = rig.tick()
    result = rig.set("controller.type", "ipid")
    assert result.successful, result.reason
    got, _ = rig.tick()
    # Handover: the new law continues from the force applied last; the step is the ordinary
    # one-sample change, far from the feed-forward's size (about 200 N here).
    assert np.abs(got - last).max() < 20.0, (got, last)
    assert rig.node.loop.config.name == "ipid"


def test_plant_payload_is_settable_and_range_checked(ros_context):
    from rclpy.parameter import Parameter

    from pantograph_control.nodes.plant_node import PlantNode

    node = PlantNode(parameter_overrides=[Parameter("clock_mode", value="lockstep")], context=ros_context)
    try:
        result = node.set_parameters([Parameter("payload_kg", value=4.0)])[0]
        assert result.successful, result.reason
        assert node.plant.payload_kg == 4.0
        for value in (5.0, -1.0):
            result = node.set_parameters([Parameter("payload_kg", value=value)])[0]
            assert not result.successful and result.reason
        assert node.plant.payload_kg == 4.0
        result = node.set_parameters([Parameter("rates.physics_hz", value=4000.0)])[0]
        assert not result.successful and "read-only" in result.reason
    finally:
        node.destroy_node()


def test_trajectory_outside_the_workspace_is_refused_with_the_reason():
    from pantograph_control.core.kinematics import WorkspaceError
    from pantograph_control.nodes.parameters import load_defaults
    from pantograph_control.core.setpoint_stream import build_trajectory_config

    document = load_defaults()
    document["trajectory"] = {"name": "sine_20"}
    document["trajectories"]["sine_20"]["amplitude_x_m"] = [0.5, 0.3, 0.2]
    with pytest.raises(WorkspaceError, match="leaves the workspace"):
        build_trajectory_config(Settings.from_document(document))


def _gains(node):
    return (np.array(node.get_parameter("controller.ffopid.Kp").value),
            np.array(node.get_parameter("controller.ffopid.Ki").value))


def test_a_file_listing_ki_before_kp_loads_whole(rig):
    """`ros2 param load` sends one SetParameters request; its order must not half-apply a pair."""
    rig.tick()
    kp, ki = _gains(rig.node)
    # Raised together: the new Ki violates Choi's condition Kp^2 > 2 Ki with the old Kp, not with the new one.
    new_kp, new_ki = 2.0 * kp, 3.0 * ki
    assert np.all(kp**2 < 2.0 * new_ki) and np.all(new_kp**2 > 2.0 * new_ki)
    results = rig.set_many([("controller.ffopid.Ki", new_ki.tolist()), ("controller.ffopid.Kp", new_kp.tolist())])
    assert [r.successful for r in results] == [True, True], [r.reason for r in results]
    got_kp, got_ki = _gains(rig.node)
    np.testing.assert_array_equal(got_kp, new_kp)
    np.testing.assert_array_equal(got_ki, new_ki)
    rig.tick()  # the loop runs the pair (every configuration on the way was valid)
    gains = rig.node.loop.config.settings.controller.ffopid
    assert gains.Kp == tuple(new_kp) and gains.Ki == tuple(new_ki)
    # Lowered together, listed Kp first: the new Kp violates the condition with the old Ki.
    low_kp, low_ki = 0.5 * new_kp, 0.1 * new_ki
    assert np.all(low_kp**2 < 2.0 * new_ki) and np.all(low_kp**2 > 2.0 * low_ki)
    results = rig.set_many([("controller.ffopid.Kp", low_kp.tolist()), ("controller.ffopid.Ki", low_ki.tolist())])
    assert [r.successful for r in results] == [True, True], [r.reason for r in results]
    np.testing.assert_array_equal(_gains(rig.node)[0], low_kp)


def test_a_pair_no_order_can_apply_is_refused_with_the_rule_and_the_rest_applies(rig):
    kp, ki = _gains(rig.node)
    bad_ki = (kp**2).tolist()  # Kp^2 > 2 Ki fails with the old and with the new Kp
    new_kp = (1.1 * kp).tolist()
    results = rig.set_many([("controller.ffopid.Ki", bad_ki), ("controller.ffopid.Kp", new_kp)])
    assert not results[0].successful and "Kp^2 > 2 Ki" in results[0].reason
    assert results[1].successful, results[1].reason
    got_kp, got_ki = _gains(rig.node)
    np.testing.assert_array_equal(got_kp, new_kp)
    np.testing.assert_array_equal(got_ki, ki)


def test_set_parameters_atomically_checks_the_pending_pair(rig):
    """SetParametersAtomically: the cross-field rule sees both pending values; all or nothing."""
    kp, ki = _gains(rig.node)
    new_kp, new_ki = 2.0 * kp, 3.0 * ki
    alone = rig.set_many([("controller.ffopid.Ki", new_ki.tolist())], atomically=True)[0]
    assert not alone.successful and "Kp^2 > 2 Ki" in alone.reason
    pair = rig.set_many([("controller.ffopid.Ki", new_ki.tolist()), ("controller.ffopid.Kp", new_kp.tolist())],
                        atomically=True)[0]
    assert pair.successful, pair.reason
    np.testing.assert_array_equal(_gains(rig.node)[1], new_ki)
    # One bad entry refuses the whole set: nothing changes.
    refused = rig.set_many([("controller.ffopid.Kp", (1.5 * kp).tolist()), ("controller.ffopid.gamma", -1.0)],
                           atomically=True)[0]
    assert not refused.successful
    np.testing.assert_array_equal(_gains(rig.node)[0], new_kp)


def test_describe_shows_the_unit_and_a_range_on_every_number(rig):
    """What `ros2 param describe` prints, through the DescribeParameters service."""
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import DescribeParameters, ListParameters

    def call(srv, name, **fields):
        client = rig.driver.create_client(srv, f"{NODE}/{name}")
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(srv.Request(**fields))
        rig.executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done()
        return future.result()

    names = [n for n in call(ListParameters, "list_parameters").result.names if n != "use_sim_time"]
    assert "controller.ffopid.K" in names and "mechanism.link_ACD_kg" in names
    numbers = {ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_DOUBLE_ARRAY,
               ParameterType.PARAMETER_INTEGER}
    described = call(DescribeParameters, "describe_parameters", names=names).descriptors
    for d in described:
        assert d.description and "see config" not in d.description, d.name
        if d.type in numbers:
            ranges = d.integer_range if d.type == ParameterType.PARAMETER_INTEGER else d.floating_point_range
            assert len(ranges) == 1 and ranges[0].from_value < ranges[0].to_value, d.name
    k = next(d for d in described if d.name == "controller.ffopid.K")
    assert "FFOPID" in k.description and "[N s/m]" in k.description and not k.read_only
    assert (k.floating_point_range[0].from_value, k.floating_point_range[0].to_value) == (0.0, 1.0e8)
    assert "Kp^2 > 2 Ki" in next(d for d in described if d.name == "controller.ffopid.Kp").additional_constraints


# ------------------------------------------------ unknown parameters, run directly
def test_a_node_refuses_a_typo_given_with_p_and_names_the_parameter_it_meant(ros_context):
    """`ros2 run ... controller_node --ros-args -p controler.type:=nric`: rclpy would drop it, the node refuses it."""
    from pantograph_control.core.schema import ConfigError
    from pantograph_control.nodes.controller_node import ControllerNode

    with pytest.raises(ConfigError) as refused:
        ControllerNode(cli_args=["--ros-args", "-p", "clock_mode:=lockstep", "-p", "controler.type:=nric"],
                       context=ros_context)
    text = str(refused.value)
    assert text.startswith("unknown parameter(s) ['controler.type'] for controller_node; expected some of")
    assert "'controller'" in text and "did you mean 'controller.type'?" in text


def test_another_nodes_keys_and_ross_own_pass_and_a_key_no_node_declares_is_refused(ros_context, tmp_path):
    """A file's `/**` section reaches every node: the controller starts with the plant's and the trajectory's keys
    (and ROS's, and the view's), and refuses one that no node of the package declares, by name."""
    from rclpy.parameter import Parameter

    from pantograph_control.core.schema import ConfigError
    from pantograph_control.nodes.controller_node import ControllerNode
    from pantograph_control.nodes.plant_node import PlantNode

    shared = tmp_path / "shared.yaml"
    shared.write_text("/**:\n  ros__parameters:\n    clock_mode: lockstep\n    plant: {solver_iterations: 60}\n"
                      "    trajectory: {name: quintic}\n    use_sim_time: false\n    view: {port: 0}\n"
                      "    qos_overrides: {/clock: {subscription: {depth: 5}}}\n")
    node = ControllerNode(cli_args=["--ros-args", "--params-file", str(shared)], context=ros_context)
    try:
        assert not node.has_parameter("plant.solver_iterations") and node.loop.config.name == "ffopid"
    finally:
        node.destroy_node()
    stray = tmp_path / "stray.yaml"
    stray.write_text(shared.read_text() + "    plant_noise_seed: 3\n    plant: {solver_iteration: 60}\n")
    for make in (ControllerNode, PlantNode):
        with pytest.raises(ConfigError, match=r"unknown parameter\(s\) \['plant.solver_iteration', "
                                              r"'plant_noise_seed'\] for (controller|plant)_node") as refused:
            make(cli_args=["--ros-args", "--params-file", str(stray)], context=ros_context)
        assert "'plant.solver_iterations' (for 'plant.solver_iteration')" in str(refused.value)
    with pytest.raises(ConfigError, match=r"\['payload_kgs'\] for controller_node.*did you mean 'payload_kg'"):
        ControllerNode(parameter_overrides=[Parameter("clock_mode", value="lockstep"),
                                            Parameter("payload_kgs", value=1.0)], context=ros_context)


def test_run_node_prints_the_refusal_and_exits_1(ros_domain, monkeypatch, capsys):
    """The start-up refusal path of nodes/runtime.py, with the arguments as `ros2 run` passes them."""
    from pantograph_control.nodes import runtime
    from pantograph_control.nodes.controller_node import main

    monkeypatch.setattr(runtime.signal, "signal", lambda *args: None)  # leave pytest's handlers alone
    assert main(["controller_node", "--ros-args", "-p", "clock_mode:=lockstep", "-p", "controler.type:=nric"]) == 1
    assert ("controller_node: unknown parameter(s) ['controler.type'] for controller_node"
            in capsys.readouterr().err)
