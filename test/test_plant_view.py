"""The live view: :class:`pantograph_sim.live_view.MechanismView` (plain arrays) and its MarkerArray.

The geometry is checked against the link lengths (a, b) of the paper's mechanism, the
decimation against the rate, the paths against their time window; the node test runs the
plant node in lockstep in this process and reads ``markers`` back.
"""

from __future__ import annotations

import numpy as np
import pytest

from pantograph_control.core.settings import Geometry
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_sim.live_view import LINK_SEGMENTS, SLIDER_POINTS, MechanismView, PathHistory

from ros_harness import *  # noqa: F401,F403
from ros_harness import spin_until

GEOMETRY = Geometry()
KINEMATICS = PantographKinematics(GEOMETRY)
Q = np.array([0.1487, 0.0031, 0.01])
MS = 1_000_000


def test_segments_are_the_bars_with_their_lengths():
    view = MechanismView(KINEMATICS, 30.0)
    frame = view.observe(0, Q, KINEMATICS.points(Q).E)
    a, b = GEOMETRY.a_m, GEOMETRY.b_m
    expected = {("A", "C"): a, ("C", "D"): b, ("B", "C"): a, ("D", "F"): a, ("F", "E"): b, ("B", "F"): b}
    assert frame.segments.shape == (2 * len(LINK_SEGMENTS), 3)
    for k, pair in enumerate(LINK_SEGMENTS):
        length = np.linalg.norm(frame.segments[2 * k + 1] - frame.segments[2 * k])
        assert length == pytest.approx(expected[pair], abs=1e-12), pair
    points = KINEMATICS.points(Q)
    np.testing.assert_array_equal(frame.sliders, [getattr(points, name) for name in SLIDER_POINTS])
    # The sliders are where q puts them: B on x, A at (0, ya, za).
    np.testing.assert_array_equal(frame.sliders[2], [Q[0], 0.0, 0.0])
    np.testing.assert_array_equal(frame.sliders[0], [0.0, Q[1], Q[2]])
    np.testing.assert_array_equal(frame.end_effector, points.E)


def test_pictures_come_at_the_rate_on_stamp_time():
    view = MechanismView(KINEMATICS, 30.0)
    stamps = [k * MS for k in range(3000)]  # 3 s of 1 kHz states
    due = [s for s in stamps if view.observe(s, Q, np.zeros(3)) is not None]
    assert len(due) == 90  # 30 Hz over 3 s
    gaps = np.diff(due)
    assert gaps.min() >= 33 * MS and gaps.max() <= 34 * MS


def test_paths_hold_the_last_two_seconds_oldest_first():
    view = MechanismView(KINEMATICS, 10.0, history_s=2.0, path_sample_s=0.01)
    frame = None
    for k in range(5000):  # 5 s at 1 kHz; E moves along x by 1 mm per ms
        e = np.array([k * 1e-3, 0.0, 0.0])
        view.add_desired(k * MS, e + 1.0)
        out = view.observe(k * MS, Q, e)
        frame = out if out is not None else frame
    last = frame.actual_path
    assert np.all(np.diff(last[:, 0]) > 0)  # oldest first
    span_s = last[-1, 0] - last[0, 0]  # x [m] equals time [s] here
    assert 1.98 <= span_s <= 2.0 + 1e-9
    assert np.allclose(np.diff(last[:, 0]), 0.01)  # one point per 10 ms
    np.testing.assert_allclose(frame.desired_path[:, 0] - 1.0, last[:, 0])


def test_a_path_restarts_when_time_goes_back():
    history = PathHistory(2.0, 0.01)
    for k in range(100):
        history.add(k * 10 * MS, [k, 0.0, 0.0])
    history.add(0, [-1.0, 0.0, 0.0])  # a restarted run
    np.testing.assert_array_equal(history.points(0), [[-1.0, 0.0, 0.0]])


def test_nothing_is_drawn_outside_the_workspace_and_bad_rates_are_refused():
    view = MechanismView(KINEMATICS, 30.0)
    assert view.observe(0, [0.5, 0.0, 0.0], np.zeros(3)) is None
    with pytest.raises(ValueError, match="rate_hz"):
        MechanismView(KINEMATICS, 0.0)
    with pytest.raises(ValueError, match="duration_s"):
        PathHistory(0.0, 0.01)


def test_marker_array_carries_the_frame_in_world():
    from visualization_msgs.msg import Marker

    from pantograph_control.nodes import conversions as cv

    view, frame = MechanismView(KINEMATICS, 30.0), None
    for k in range(40):
        view.add_desired(k * 10 * MS, [0.85, -0.01, 0.0])
        frame = view.observe(k * 10 * MS, Q, [0.86, -0.02, 0.01]) or frame
    msg = cv.MechanismMarkers().fill(1_500_000_001, frame)
    kinds = {m.ns: m for m in msg.markers}
    assert set(kinds) == {"links", "sliders", "end_effector", "actual_path", "desired_path"}
    assert len({m.id for m in msg.markers}) == 5
    for m in msg.markers:
        assert m.header.frame_id == "world" and m.header.stamp.sec == 1 and m.header.stamp.nanosec == 500_000_001
        assert m.action == Marker.ADD and m.color.a == 1.0 and m.scale.x > 0.0
    links = kinds["links"]
    assert links.type == Marker.LINE_LIST
    np.testing.assert_array_equal([[p.x, p.y, p.z] for p in links.points], frame.segments)
    assert kinds["sliders"].type == Marker.CUBE_LIST and len(kinds["sliders"].points) == 3
    e = kinds["end_effector"].pose.position
    np.testing.assert_array_equal([e.x, e.y, e.z], frame.end_effector)
    for name, path in (("actual_path", frame.actual_path), ("desired_path", frame.desired_path)):
        assert kinds[name].type == Marker.LINE_STRIP
        np.testing.assert_array_equal([[p.x, p.y, p.z] for p in kinds[name].points], path)


def test_a_second_picture_with_shorter_paths_reuses_the_message_without_stale_points():
    from pantograph_control.nodes import conversions as cv

    markers = cv.MechanismMarkers()
    long_view, short_view = MechanismView(KINEMATICS, 30.0), MechanismView(KINEMATICS, 30.0)
    for k in range(100):
        long_frame = long_view.observe(k * 20 * MS, Q, [0.86 + 1e-4 * k, -0.02, 0.01]) or long_frame
    short_frame = None
    for k in range(5):
        short_frame = short_view.observe(k * 20 * MS, Q, [0.7, -0.03, 0.02 * k]) or short_frame
    markers.fill(0, long_frame)
    msg = markers.fill(7, short_frame)
    actual = next(m for m in msg.markers if m.ns == "actual_path")
    np.testing.assert_array_equal([[p.x, p.y, p.z] for p in actual.points], short_frame.actual_path)
    assert msg.markers[0].header.stamp.nanosec == 7


def test_a_strip_with_one_point_is_sent_empty():
    from pantograph_control.nodes import conversions as cv

    view = MechanismView(KINEMATICS, 30.0)
    frame = view.observe(0, Q, [0.86, -0.02, 0.01])
    msg = cv.MechanismMarkers().fill(0, frame)
    assert [len(m.points) for m in msg.markers if m.ns.endswith("_path")] == [0, 0]


# ------------------------------------------------------------------- the node
def _lockstep_plant(ros_context, overrides=()):
    from rclpy.parameter import Parameter

    from pantograph_control.nodes.plant_node import PlantNode

    return PlantNode(parameter_overrides=[Parameter("clock_mode", value="lockstep"), *overrides],
                     context=ros_context)


@pytest.mark.ros
def test_a_payload_change_in_the_node_never_rebuilds_the_trajectory(ros_context, monkeypatch):
    """The start point is computed once at start-up; a change validates without the trajectory."""
    from rclpy.parameter import Parameter

    import pantograph_control.core.trajectories as trajectories_module
    from pantograph_control.nodes.plant_node import PlantNode

    node = PlantNode(parameter_overrides=[Parameter("clock_mode", value="lockstep")], context=ros_context)
    try:
        start = node.config.initial_q_m.copy()

        def refuse(*args, **kwargs):
            raise AssertionError("make_trajectory called on a parameter change")

        monkeypatch.setattr(trajectories_module, "make_trajectory", refuse)
        result = node.set_parameters([Parameter("payload_kg", value=3.0)])[0]
        assert result.successful, result.reason
        assert node.plant.payload_kg == 3.0 and node.config.initial_q_m.tolist() == start.tolist()
    finally:
        node.destroy_node()


@pytest.mark.ros
@pytest.mark.parametrize("rate_hz", [30.0, 0.0])
def test_the_plant_node_publishes_markers_at_the_rate_of_simulated_time(ros_context, rate_hz):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from visualization_msgs.msg import MarkerArray

    from pantograph_control.nodes import conversions as cv
    from pantograph_control.nodes.qos import topic_qos

    qos = topic_qos("lockstep")
    plant = _lockstep_plant(ros_context, [Parameter("visualization.rate_hz", value=rate_hz)])
    peer = rclpy.create_node("peer", namespace="pantograph", context=ros_context)
    markers = []
    peer.create_subscription(MarkerArray, "markers", markers.append, qos.markers)
    commands = peer.create_publisher(cv.JointState, "force_command", qos.force_command)
    states = []
    peer.create_subscription(cv.JointState, "joint_states", states.append, qos.joint_states)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(plant)
    executor.add_node(peer)
    try:
        assert spin_until(executor, lambda: commands.get_subscription_count() > 0 and states, 10.0)
        for _ in range(200):  # 0.2 s of simulated time, holding the robot against gravity
            count = len(states)
            commands.publish(cv.force_command_msg(cv.time_to_ns(states[-1].header.stamp), [-165.0, -198.0, 0.0]))
            assert spin_until(executor, lambda: len(states) > count, 10.0)
        spin_until(executor, lambda: False, 0.2)
    finally:
        plant.destroy_node()
        peer.destroy_node()
    if rate_hz == 0.0:
        assert markers == []
        return
    # Due on a 1/30 s grid of simulated time: the first state on or after each grid point (0 ... 200 ms).
    stamps = [cv.time_to_ns(m.markers[0].header.stamp) for m in markers]
    # (The picture at stamp 0 goes out at construction, before this subscriber is matched.)
    assert [s for s in stamps if s > 0] == [-(-k * 33_333_333 // 1_000_000) * 1_000_000 for k in range(1, 7)]
    assert all(m.markers[0].header.frame_id == "world" for m in markers)
    assert len(markers[-1].markers[3].points) > 10  # the actual path of E so far
