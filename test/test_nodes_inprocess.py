"""Node shells in one process: conversions, setpoint interpolation, schema, lockstep stepping.

No timed assertions: waiting uses ``spin_until`` with generous limits; what is
asserted is content (values, counts), never latency.
"""

from __future__ import annotations

import numpy as np
import pytest

from ros_harness import *  # noqa: F401,F403
from ros_harness import spin_until


def _plant_reads(msg):
    """What the plant node takes from a ``force_command``: its stamp [ns] and the checked force [N]."""
    from pantograph_control.nodes.conversions import time_to_ns
    from pantograph_sim.plant_loop import check_force_command

    return time_to_ns(msg.header.stamp), check_force_command(msg.name, msg.effort)

pytestmark = pytest.mark.ros


# ------------------------------------------------------------------ conversions
def test_joint_state_round_trip_and_refusals():
    from pantograph_control.nodes import conversions as cv
    from pantograph_sim.plant_loop import ForceCommandRefused, plant_braked

    msg = cv.joint_state_msg(1_234_567_890_123, [0.1, 0.2, 0.3], [1.0, 2.0, 3.0], [4.0, 5.0, 6.0])
    stamp, q, qd = cv.parse_joint_state(msg)
    assert stamp == 1_234_567_890_123
    assert q.tolist() == [0.1, 0.2, 0.3] and qd.tolist() == [1.0, 2.0, 3.0]
    assert list(msg.effort) == [4.0, 5.0, 6.0]
    assert not plant_braked(msg.effort) and plant_braked(cv.joint_state_msg(0, [0.1] * 3, [0.0] * 3, [0.0] * 3).effort)
    assert not plant_braked([0.0, -1e-300, 0.0]) and not plant_braked([])  # exactly zero, on all three

    command = cv.force_command_msg(42, [1.5, -2.5, 0.0])
    assert _plant_reads(command) == (42, pytest.approx(np.array([1.5, -2.5, 0.0])))
    for names, effort, reason in [
        (["slider_y", "slider_x", "slider_z"], [0.0, 0.0, 0.0], "names"),
        (["slider_x", "slider_y", "slider_z"], [0.0, 0.0], "3 entries"),
        (["slider_x", "slider_y", "slider_z"], [0.0, float("nan"), 0.0], "finite"),
    ]:
        command.name, command.effort = names, effort
        with pytest.raises(ForceCommandRefused, match=reason):
            _plant_reads(command)


def test_reused_messages_serialise_as_newly_built_ones():
    """JointStateWriter (one message refilled per tick) carries what a new message would, every time.

    Compared after a round trip through CDR (serialised bytes hold uninitialised padding, so they are not
    compared as bytes).
    """
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    from pantograph_control.nodes import conversions as cv

    def wire(msg):
        return deserialize_message(serialize_message(msg), JointState)

    writer = cv.JointStateWriter()
    for stamp, q, qd, effort in [(1_234_567_890_123, [0.1, 0.2, 0.3], [1.0, 2.0, 3.0], [4.0, 5.0, 6.0]),
                                 (7, np.array([-1e-3, 0.0, 5.0]), np.zeros(3), [0.0, 0.0, 0.0])]:
        assert wire(writer.state(stamp, q, qd, effort)) == wire(cv.joint_state_msg(stamp, q, qd, effort))
    command_writer = cv.JointStateWriter()
    for stamp, force in [(42, [1.5, -2.5, 0.0]), (43, np.array([0.25, 1e6, -3.0]))]:
        msg = command_writer.command(stamp, force)
        assert wire(msg) == wire(cv.force_command_msg(stamp, force))
        assert _plant_reads(msg) == (stamp, pytest.approx(np.asarray(force, dtype=float)))
    assert wire(command_writer.command(44, [1.0, 2.0, 3.0])) != wire(cv.force_command_msg(44, [1.0, 2.0, 3.5]))


def test_window_round_trip_is_exact():
    from pantograph_control.nodes import conversions as cv
    from pantograph_control.core.setpoints import SetpointWindow

    rng = np.random.default_rng(1)
    times = 5_000_000_000 + np.arange(11) * 1_000_000
    window = SetpointWindow(times, rng.normal(size=(11, 3)), rng.normal(size=(11, 3)), rng.normal(size=(11, 3)))
    back = cv.msg_to_window(cv.window_to_msg(window))
    assert np.array_equal(back.times_ns, window.times_ns)
    for name in ("q", "qd", "qdd"):
        assert np.array_equal(getattr(back, name), getattr(window, name))


# ---------------------------------------------------------------- setpoints
def _quintic(t):
    c = np.array([[0.1, -0.2, 0.3], [0.5, 0.1, -0.4], [-1.0, 2.0, 0.5], [3.0, -1.0, 2.0], [-2.0, 0.5, 1.0], [1.5, 0.2, -0.7]])
    q = sum(c[i] * t**i for i in range(6))
    qd = sum(i * c[i] * t ** (i - 1) for i in range(1, 6))
    qdd = sum(i * (i - 1) * c[i] * t ** (i - 2) for i in range(2, 6))
    return q, qd, qdd


def test_buffer_is_exact_on_samples_and_for_quintic_polynomials():
    from pantograph_control.core.setpoints import SetpointBuffer, SetpointWindow

    period = 1_000_000
    times = np.arange(0, 21) * period
    samples = [_quintic(t * 1e-9) for t in times]
    window = SetpointWindow(times, *[np.array([s[i] for s in samples]) for i in range(3)])
    buffer = SetpointBuffer(max_gap_ns=4 * period)
    buffer.add(window)
    # On a sample time: the sample itself, bit for bit.
    q, qd, qdd = buffer.sample(7 * period)
    assert np.array_equal(q, window.q[7]) and np.array_equal(qdd, window.qdd[7])
    # Between samples: the quintic Hermite reproduces a degree-5 polynomial.
    for t_ns in (int(7.3 * period), int(12.77 * period), 19 * period + 999_999):
        expected = _quintic(t_ns * 1e-9)
        got = buffer.sample(t_ns)
        for g, e in zip(got, expected):
            np.testing.assert_allclose(g, e, rtol=1e-9, atol=1e-9)
    assert buffer.sample(-1) is None and buffer.sample(20 * period + 1) is None


def test_buffer_newer_window_supersedes_and_gaps_are_not_bridged():
    from pantograph_control.core.setpoints import SetpointBuffer, SetpointWindow

    z = np.zeros((3, 3))
    buffer = SetpointBuffer(max_gap_ns=10)
    buffer.add(SetpointWindow([0, 10, 20], z, z, z))
    buffer.add(SetpointWindow([10, 20, 30], z + 1.0, z, z))
    assert buffer.sample(0)[0].tolist() == [0.0, 0.0, 0.0]
    assert buffer.sample(20)[0].tolist() == [1.0, 1.0, 1.0]
    buffer.add(SetpointWindow([100, 110], z[:2] + 2.0, z[:2], z[:2]))
    assert buffer.sample(60) is None  # 30 -> 100 is a gap, not interpolated
    assert buffer.sample(105) is not None


def test_control_loop_holds_or_waits_without_setpoints():
    from pantograph_control.core.control_loop import ControlLoop, build_controller_config
    from pantograph_control.core.settings import Settings
    from pantograph_control.nodes.parameters import load_defaults
    from pantograph_control.core.setpoints import SetpointWindow

    document = load_defaults()
    q0 = np.array([0.1487, 0.0031, 0.0])
    window = SetpointWindow([0, 1_000_000], np.array([q0, q0]), np.zeros((2, 3)), np.zeros((2, 3)))
    for hold in (True, False):
        loop = ControlLoop(build_controller_config(Settings.from_document(document)), hold_when_uncovered=hold)
        assert loop.step(0, q0, np.zeros(3)) is None  # nothing received yet: no command
        loop.add_window(window)
        assert loop.step(1_000_000, q0, np.zeros(3)) is not None
        late = loop.step(5_000_000, q0, np.zeros(3))
        assert (late is not None and late.holding) if hold else late is None


# ---------------------------------------------------------------- parameters
def _flat(name: str, value) -> dict:
    """``{dotted name: value}`` of a nested document entry."""
    if not isinstance(value, dict):
        return {name: value}
    return {key: v for child, sub in value.items() for key, v in _flat(f"{name}.{child}", sub).items()}


def test_schema_declares_every_yaml_key_with_description_and_unit():
    from pantograph_control.core.schema import ALL_NODES
    from pantograph_control.nodes.parameters import load_defaults, schema_for

    document = load_defaults()
    for kind in ALL_NODES:
        specs = {spec.name: spec for spec in schema_for(kind, document)}
        for section in {name.split(".", 1)[0] for name in specs} & set(document):  # the sections the node declares
            for name, default in _flat(section, document[section]).items():
                if isinstance(default, list) and not default:
                    continue
                assert name in specs, f"{kind} does not declare {name}"
        for spec in specs.values():
            assert spec.description
        assert specs["clock_mode"].read_only
        assert specs["geometry.a_m"].read_only and specs["rates.control_hz"].read_only
    controller = {spec.name: spec for spec in schema_for("controller_node", document)}
    assert not controller["controller.ffopid.K"].read_only
    assert "N s/m" in controller["controller.ffopid.K"].description
    plant = {spec.name: spec for spec in schema_for("plant_node", document)}
    assert not plant["payload_kg"].read_only and plant["payload_kg"].range == (0.0, 4.0)


# ------------------------------------------------------------- lockstep, one process
def _lockstep_nodes(context, overrides=(), plant_overrides=()):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from pantograph_control.nodes.controller_node import ControllerNode
    from pantograph_control.nodes.trajectory_node import TrajectoryNode
    from pantograph_control.nodes.plant_node import PlantNode

    params = [Parameter("clock_mode", value="lockstep"), *overrides]
    nodes = [PlantNode(parameter_overrides=params + list(plant_overrides), context=context),
             ControllerNode(parameter_overrides=params, context=context),
             TrajectoryNode(parameter_overrides=params, context=context)]
    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    return nodes, executor


@pytest.mark.parametrize(
    "controller_name, trajectory_name, noise_m2, estimator",
    [("ffopid", "sine_20", 0.0, "measured"), ("nric", "quintic", 1e-9, "kalman"), ("ipid", "pick_and_place", 0.0, "difference")],
)
def test_lockstep_in_one_process_equals_run_closed_loop(ros_context, controller_name, trajectory_name,
                                                        noise_m2, estimator):
    import dataclasses

    import rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from pantograph_control.core.controllers import make_controller
    from pantograph_control.core.dynamics import NominalModel
    from pantograph_control.core.estimation import make_estimator
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.nodes.conversions import time_to_ns
    from pantograph_control.nodes.qos import topic_qos
    from pantograph_control.core.settings import load_settings
    from pantograph_control.core.closed_loop import run_closed_loop
    from pantograph_control.core.trajectories import make_trajectory
    from pantograph_sim.plant import Plant

    n = 200
    settings = load_settings()
    settings = dataclasses.replace(
        settings,
        plant=dataclasses.replace(settings.plant, noise_variance_m2=noise_m2),
        estimator=dataclasses.replace(settings.estimator, type=estimator),
    )
    rate = settings.rates.control_hz
    trajectory = make_trajectory(trajectory_name, settings.trajectories, PantographKinematics(settings.geometry))
    model = NominalModel.from_settings(settings)
    controller = make_controller(controller_name, settings.controller, model, rate, settings.actuators.force_limit_N)
    with Plant(settings) as plant:
        reference = run_closed_loop(controller, trajectory, plant, rate, duration_s=(n - 1) / rate,
                                    estimator=make_estimator(settings.estimator, rate, model=model))

    recorder = rclpy.create_node("recorder", namespace="pantograph", context=ros_context)
    forces = {}
    recorder.create_subscription(JointState, "force_command",
                                 lambda m: forces.setdefault(time_to_ns(m.header.stamp), np.array(m.effort)),
                                 topic_qos("lockstep").force_command)
    overrides = [Parameter("controller.type", value=controller_name),
                 Parameter("trajectory.name", value=trajectory_name),
                 Parameter("plant.noise_variance_m2", value=noise_m2),
                 Parameter("estimator.type", value=estimator)]
    nodes, executor = _lockstep_nodes(ros_context, overrides)
    executor.add_node(recorder)
    try:
        assert spin_until(executor, lambda: len(forces) >= n, 120.0), f"{len(forces)} commands"
        plant_node = nodes[0]
        assert plant_node.loop.failure is None
        assert plant_node.loop.counters["refused_names"] == plant_node.loop.counters["refused_size"] == 0
    finally:
        for node in [*nodes, recorder]:
            node.destroy_node()
    stamps = sorted(forces)[:n]
    assert stamps == [k * 1_000_000 for k in range(n)]
    got = np.array([forces[s] for s in stamps])
    np.testing.assert_array_equal(got, reference.f[:n])  # bit for bit


def test_lockstep_with_payload_estimation_equals_run_closed_loop(ros_context):
    """controller.payload_estimation.enabled, the plant carrying 4 kg the model does not know: the nodes'
    forces and payload estimates are the in-process loop's (the study's ``-pe`` runs), bit for bit."""
    import rclpy
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from pantograph_control.core.closed_loop import run_closed_loop
    from pantograph_control.core.composition import build_control_stack
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.payload_estimation import PayloadEstimationSettings
    from pantograph_control.core.settings import load_settings
    from pantograph_control.core.trajectories import make_trajectory
    from pantograph_control.nodes.conversions import time_to_ns
    from pantograph_control.nodes.qos import topic_qos
    from pantograph_sim.plant import Plant

    n, payload_kg = 200, 4.0
    settings = load_settings()
    rate = settings.rates.control_hz
    trajectory = make_trajectory("pick_and_place", settings.trajectories, PantographKinematics(settings.geometry))
    stack = build_control_stack(settings, controller_type="ffopid",
                                payload_estimation=PayloadEstimationSettings(enabled=True))
    estimates_in_process = []

    class Recording:  # the stack's estimator, its estimate recorded after each update
        def __getattr__(self, name):
            return getattr(stack.payload_estimator, name)

        def update(self, *args):
            applied = stack.payload_estimator.update(*args)
            estimates_in_process.append(stack.payload_estimator.estimate_kg)
            return applied

    with Plant(settings, payload_kg=payload_kg) as plant:
        reference = run_closed_loop(stack.controller, trajectory, plant, rate, duration_s=(n - 1) / rate,
                                    estimator=stack.estimator, payload_estimator=Recording())

    recorder = rclpy.create_node("recorder", namespace="pantograph", context=ros_context)
    forces, estimates = {}, {}
    qos = topic_qos("lockstep")
    recorder.create_subscription(JointState, "force_command",
                                 lambda m: forces.setdefault(time_to_ns(m.header.stamp), np.array(m.effort)),
                                 qos.force_command)
    recorder.create_subscription(Vector3Stamped, "payload_estimate",
                                 lambda m: estimates.setdefault(time_to_ns(m.header.stamp), m.vector.x), qos.monitor)
    overrides = [Parameter("controller.type", value="ffopid"), Parameter("trajectory.name", value="pick_and_place"),
                 Parameter("controller.payload_estimation.enabled", value=True)]
    nodes, executor = _lockstep_nodes(ros_context, overrides, [Parameter("payload_kg", value=payload_kg)])
    executor.add_node(recorder)
    try:
        assert spin_until(executor, lambda: len(forces) >= n and len(estimates) >= n, 120.0), len(forces)
    finally:
        for node in [*nodes, recorder]:
            node.destroy_node()
    stamps = sorted(forces)[:n]
    assert stamps == [k * 1_000_000 for k in range(n)]
    np.testing.assert_array_equal(np.array([forces[s] for s in stamps]), reference.f[:n])  # bit for bit
    got = [estimates[s] for s in sorted(estimates)[:n]]
    assert got == estimates_in_process[:n]
    assert abs(got[-1] - payload_kg) < 0.2  # and it did learn the payload


def test_plant_node_refuses_bad_commands_and_counts_them(ros_context):
    import rclpy
    from sensor_msgs.msg import JointState

    from pantograph_control.nodes import conversions as cv
    from pantograph_control.nodes.qos import topic_qos
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from pantograph_control.nodes.plant_node import PlantNode

    plant = PlantNode(parameter_overrides=[Parameter("clock_mode", value="lockstep")], context=ros_context)
    sender = rclpy.create_node("sender", namespace="pantograph", context=ros_context)
    pub = sender.create_publisher(JointState, "force_command", topic_qos("lockstep").force_command)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(plant)
    executor.add_node(sender)
    try:
        assert spin_until(executor, lambda: pub.get_subscription_count() > 0, 10.0)
        bad_names = cv.force_command_msg(0, [0.0, 0.0, 0.0])
        bad_names.name = ["x", "y", "z"]
        bad_size = cv.force_command_msg(0, [0.0, 0.0, 0.0])
        bad_size.effort = [1.0]
        future = cv.force_command_msg(5_000_000, [0.0, 0.0, 0.0])
        for msg in (bad_names, bad_size, future):
            pub.publish(msg)
        counters = plant.loop.counters
        assert spin_until(executor, lambda: counters["refused_names"] + counters["refused_size"]
                          + counters["refused_future"] >= 3, 10.0), counters
        assert plant.loop.steps == 0  # none of them advanced the plant
        pub.publish(cv.force_command_msg(0, [-165.0, -198.0, 0.0]))
        assert spin_until(executor, lambda: plant.loop.steps == 1, 10.0)
        assert "names" in plant.loop.last_refusal or "ahead" in plant.loop.last_refusal
    finally:
        plant.destroy_node()
        sender.destroy_node()


def test_realtime_controller_node_forwards_states_and_reports_stale_ones(ros_context):
    """The real-time shell, callbacks called directly: each new state is answered with its own stamp,
    a repeated one is not, and the watchdog turns an old state into 'joint states stale' in the diagnostics."""
    import time
    from types import SimpleNamespace

    from rclpy.parameter import Parameter

    from pantograph_control.core.setpoints import SetpointWindow
    from pantograph_control.nodes import conversions as cv
    from pantograph_control.nodes.controller_node import ControllerNode

    node = ControllerNode(parameter_overrides=[Parameter("clock_mode", value="realtime"),
                                               Parameter("state_timeout_s", value=0.02)], context=ros_context)
    try:
        forces, diagnostics = [], []
        # The node refills one message per command: keep each stamp as it is published.
        node.pub_force = SimpleNamespace(publish=lambda msg: forces.append(cv.time_to_ns(msg.header.stamp)))
        node.pub_diag = SimpleNamespace(publish=diagnostics.append)
        q0 = np.array([0.1487, 0.0031, 0.0])
        n = 100
        node._on_trajectory(cv.window_to_msg(SetpointWindow(np.arange(n) * 1_000_000, np.tile(q0, (n, 1)),
                                                            np.zeros((n, 3)), np.zeros((n, 3)))))
        bad = np.tile(q0, (n, 1))
        bad[50] = [0.195, 0.0031, 0.0]  # past the stretched singularity: the whole window is refused
        node._on_trajectory(cv.window_to_msg(SetpointWindow(np.arange(n) * 1_000_000, bad, np.zeros((n, 3)),
                                                            np.zeros((n, 3)))))
        assert node.supervisor.counters["rejected_windows"] == 1
        holding = np.array([-190.0, -180.0, 20.0])  # a driven plant's effort (not braked)
        for stamp_ns in (0, 1_000_000, 1_000_000, 2_000_000):
            node._on_state(cv.joint_state_msg(stamp_ns, q0, np.zeros(3), holding))
        assert forces == [0, 1_000_000, 2_000_000]
        assert node.supervisor.status == "tracking" and node.supervisor.counters["commands"] == 3
        time.sleep(0.03)
        node._on_watchdog()
        node._publish_diagnostics()
        values = {kv.key: kv.value for kv in diagnostics[-1].status[0].values}
        assert values["state"] == "joint states stale" and values["stale_ticks"] == "1"
        assert values["commands"] == "3" and diagnostics[-1].status[0].level == b"\x01"  # WARN
    finally:
        node.destroy_node()


def test_nodes_read_their_start_up_values_from_the_validated_settings(ros_context):
    """The read-only keys come from ParameterManager.settings (the overrides, validated by the schema once)."""
    from rclpy.parameter import Parameter

    from pantograph_control.core.schema import ConfigError
    from pantograph_control.nodes.controller_node import ControllerNode
    from pantograph_control.nodes.trajectory_node import TrajectoryNode

    overrides = [Parameter("clock_mode", value="realtime"), Parameter("realtime.trigger", value="timer"),
                 Parameter("monitor_decimation", value=7), Parameter("realtime.design_delay_periods", value=3),
                 Parameter("realtime.gain_schedule", value=False), Parameter("interop.joint_names", value="a, b, c"),
                 Parameter("interop.command_joints", value="c, a, b")]
    node = ControllerNode(parameter_overrides=overrides, context=ros_context)
    try:
        assert node.params.settings.realtime.trigger == node.trigger == "timer"
        assert (node.clock_mode, node.monitor_decimation, node.design_delay_periods) == ("realtime", 7, 3)
        assert node.schedule is None
        assert list(node._joint_map.commands(np.array([1.0, 2.0, 3.0])).data) == [3.0, 1.0, 2.0]
    finally:
        node.destroy_node()
    trajectory = TrajectoryNode(parameter_overrides=[Parameter("clock_mode", value="lockstep")], context=ros_context)
    try:
        assert trajectory.clock_mode == trajectory.params.settings.clock_mode == "lockstep"
    finally:
        trajectory.destroy_node()
    for name, value, reason in (("clock_mode", "fast", r"clock_mode must be one of \['realtime', 'lockstep'\]"),
                                ("realtime.trigger", "tick", r"realtime\.trigger must be one of \['state', 'timer'\]")):
        with pytest.raises(ConfigError, match=reason):
            ControllerNode(parameter_overrides=[Parameter(name, value=value)], context=ros_context)


def test_reused_point_messages_equal_built_ones():
    from geometry_msgs.msg import PointStamped, Vector3Stamped

    from pantograph_control.nodes import conversions as cv

    point, vector = cv.PointWriter(), cv.PointWriter(Vector3Stamped)
    for stamp_ns, values in ((1_500_000_123, np.array([0.1, -0.2, 0.3])), (7, (1.0, 2, 3.5))):
        assert point.write(stamp_ns, values) == cv.point_msg(stamp_ns, values)
        assert vector.write(stamp_ns, values) == cv.vector_msg(stamp_ns, values)
    assert isinstance(point.msg, PointStamped)
    # The 1 kHz writers' float64[] fields, from arrays and from sequences alike.
    writer = cv.JointStateWriter()
    assert writer.state(5, np.array([1.0, 2.0, 3.0]), [0.0, 0.5, 1.0], (4.0, 5.0, 6.0)) == \
        cv.joint_state_msg(5, [1.0, 2.0, 3.0], [0.0, 0.5, 1.0], [4.0, 5.0, 6.0])


def test_subscribed_gate_asks_while_closed_and_rechecks_while_open():
    from pantograph_control.nodes.runtime import SubscribedGate

    class Publisher:
        def __init__(self):
            self.subscribers, self.asked = 0, 0

        def get_subscription_count(self):
            self.asked += 1
            return self.subscribers

    publisher = Publisher()
    gate = SubscribedGate(publisher, recheck=3)
    assert not gate.open() and not gate.open() and publisher.asked == 2  # closed: asked every time
    publisher.subscribers = 1
    assert gate.open() and publisher.asked == 3  # a new reader: open at once
    assert gate.open() and gate.open() and publisher.asked == 3  # open: not asked for recheck - 1 calls
    publisher.subscribers = 0
    assert not gate.open() and publisher.asked == 4


def test_latency_report_equals_numpys_median_and_percentile():
    from pantograph_control.core.loop_health import LatencyMonitor

    rng = np.random.default_rng(2)
    monitor = LatencyMonitor(capacity=700)
    for n in (1, 2, 999, 1500):
        values = [int(v) for v in rng.integers(10_000, 5_000_000, n)]
        for v in values:
            monitor.add(v)
        kept = np.array(values[-700:], dtype=float) * 1e-6
        assert monitor.report("x") == {"x_p50_ms": round(float(np.median(kept)), 3),
                                       "x_p99_ms": round(float(np.percentile(kept, 99)), 3),
                                       "x_max_ms": round(float(kept.max()), 3)}
    assert monitor.report("x") == {}


def test_composed_controller_merges_a_handed_over_window_at_its_next_tick(ros_context):
    import threading
    from types import SimpleNamespace

    from rclpy.parameter import Parameter

    from pantograph_control.core.setpoints import SetpointWindow
    from pantograph_control.nodes.controller_node import ControllerNode

    node = ControllerNode(parameter_overrides=[Parameter("clock_mode", value="realtime")], context=ros_context)
    try:
        applied = []
        node.hand_commands_to(lambda stamp_ns, force: applied.append(stamp_ns), threading.RLock())
        node.pub_force = SimpleNamespace(publish=lambda msg: None)
        q0 = np.array([0.1487, 0.0031, 0.0])
        n = 100
        still = SetpointWindow(np.arange(n) * 1_000_000, np.tile(q0, (n, 1)), np.zeros((n, 3)), np.zeros((n, 3)))
        bad = np.tile(q0, (n, 1))
        bad[50] = [0.195, 0.0031, 0.0]
        node.on_window(still)
        node.on_window(SetpointWindow(still.times_ns, bad, still.qd, still.qdd))
        assert len(node.loop.setpoints) == 0  # queued: the executor thread did not take the plant's lock
        node.on_plant_state(0, q0, np.zeros(3), False)  # the tick merges both, in order, then answers
        assert applied == [0] and len(node.loop.setpoints) == n
        assert node.supervisor.counters["rejected_windows"] == 1 and not node._windows
        node.on_plant_state(1_000_000, q0, np.zeros(3), False)
        assert applied == [0, 1_000_000]
    finally:
        node.destroy_node()
