"""Commanded motions in the core: the waypoint interpolation, the goal's time law, the refusals (no ROS)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pantograph_control.core.commands import CommandRefused, MotionCommander, MotionSettings
from pantograph_control.core.settings import Geometry
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.motion_plan import (
    MIN_JERK_PEAK_ACCELERATION,
    MIN_JERK_PEAK_SPEED,
    Plan,
    clamped_spline_knots,
    minimum_jerk_duration,
)
from pantograph_control.core.trajectories import TrajectorySettings, make_trajectory, quintic_blend

NAMES = ("slider_x", "slider_y", "slider_z")


@pytest.fixture
def kin():
    return PantographKinematics(Geometry())


def commander(kin, name="commanded", **limits):
    trajectory = make_trajectory(name, TrajectorySettings(), kin)
    return MotionCommander(trajectory, kin, MotionSettings(**limits), NAMES)


def sample_ee(cmd, t):
    return cmd.trajectory.sample_ee_many(np.asarray(t, dtype=float))


def around(cmd, t, h=1e-9):
    """Slider (q, qd, qdd) just before and just after ``t``."""
    return cmd.trajectory.sample_many([t - h]), cmd.trajectory.sample_many([t + h])


def assert_c2_at(cmd, t):
    (q0, v0, a0), (q1, v1, a1) = around(cmd, t)
    np.testing.assert_allclose(q1, q0, atol=1e-10)
    np.testing.assert_allclose(v1, v0, atol=1e-7)
    np.testing.assert_allclose(a1, a0, atol=1e-4)


# ------------------------------------------------------------------- the goal
def test_minimum_jerk_constants_are_the_quintic_law_peaks():
    u = np.linspace(0.0, 1.0, 200001)
    _, ds, d2s = quintic_blend(u)
    assert MIN_JERK_PEAK_SPEED == 15.0 / 8.0
    np.testing.assert_allclose(ds.max(), MIN_JERK_PEAK_SPEED, rtol=1e-9)
    np.testing.assert_allclose(np.abs(d2s).max(), MIN_JERK_PEAK_ACCELERATION, rtol=1e-8)


def test_goal_is_minimum_jerk_at_the_speed_limit(kin):
    cmd = commander(kin)
    E0 = np.array(cmd.trajectory.settings.start_m)
    goal = E0 + [0.06, 0.0, 0.08]  # 0.1 m
    cmd.goal(0.2, None, goal)
    T = 15.0 / 8.0 * 0.1 / 0.5  # speed-limited: sqrt(5.77 * 0.1 / 5) = 0.34 s is shorter
    assert cmd.start_s == 0.2 and cmd.end_s == pytest.approx(0.2 + T, rel=1e-12)
    t = 0.2 + np.linspace(0.0, T, 11)
    E, Ed, Edd = sample_ee(cmd, t)
    s, ds, d2s = quintic_blend(np.linspace(0.0, 1.0, 11))
    np.testing.assert_allclose(E, E0 + np.outer(s, goal - E0), atol=1e-12)
    np.testing.assert_allclose(Ed, np.outer(ds / T, goal - E0), atol=1e-10)
    np.testing.assert_allclose(Edd, np.outer(d2s / T**2, goal - E0), atol=1e-8)
    # Peak speed 15/8 of the mean, exactly the limit, at mid-move.
    assert np.linalg.norm(Ed[5]) == pytest.approx(15.0 / 8.0 * 0.1 / T, rel=1e-12) == pytest.approx(0.5)
    np.testing.assert_allclose(sample_ee(cmd, [0.0, 5.0])[0], [E0, goal], atol=1e-12)  # rests before and after


def test_goal_duration_from_the_acceleration_limit(kin):
    cmd = commander(kin, max_acceleration_m_s2=0.5)
    E0 = np.array(cmd.trajectory.settings.start_m)
    cmd.goal(0.0, None, E0 + [0.0, 0.05, 0.0])
    T = math.sqrt(10.0 / math.sqrt(3.0) * 0.05 / 0.5)
    assert T == minimum_jerk_duration(0.05, 0.5, 0.5) and cmd.end_s == pytest.approx(T, rel=1e-12)
    _, _, Edd = sample_ee(cmd, np.linspace(0.0, T, 20001))
    assert np.linalg.norm(Edd, axis=1).max() == pytest.approx(0.5, rel=1e-6)


def test_a_new_goal_replaces_the_motion_from_its_start_twice_differentiably(kin):
    cmd = commander(kin)
    E0 = np.array(cmd.trajectory.settings.start_m)
    cmd.goal(0.0, None, E0 + [0.1, 0.0, 0.0])
    before = sample_ee(cmd, np.linspace(0.0, 0.1, 50))
    cmd.goal(0.1, None, E0 + [0.0, 0.0, 0.05])
    after = sample_ee(cmd, np.linspace(0.0, 0.1, 50))
    for old, new in zip(before, after):
        np.testing.assert_array_equal(old, new)  # the motion up to the replacement is unchanged
    assert_c2_at(cmd, 0.1)
    E, Ed, Edd = sample_ee(cmd, np.arange(0.1, cmd.end_s, 1e-3))
    assert np.linalg.norm(Ed, axis=1).max() <= 0.5 * (1 + 1e-6)
    assert np.linalg.norm(Edd, axis=1).max() <= 5.0 * (1 + 1e-6)
    np.testing.assert_allclose(sample_ee(cmd, [cmd.end_s + 1.0])[0][0], E0 + [0.0, 0.0, 0.05], atol=1e-12)


# ------------------------------------------------------------------ waypoints
def test_clamped_spline_reproduces_a_cubic():
    t = np.array([0.0, 0.3, 0.7, 1.0, 1.6])
    poly = np.array([0.2, -1.0, 3.0, -1.5])  # c0 + c1 t + c2 t^2 + c3 t^3
    q = np.polyval(poly[::-1], t)[:, None]
    dpoly = np.polyder(poly[::-1])
    v, a = clamped_spline_knots(t, q, [np.polyval(dpoly, 0.0)], [np.polyval(dpoly, 1.6)])
    np.testing.assert_allclose(v[:, 0], np.polyval(dpoly, t), atol=1e-12)
    np.testing.assert_allclose(a[:, 0], np.polyval(np.polyder(dpoly), t), atol=1e-11)


def test_positions_only_waypoints_are_a_c2_spline_that_ends_at_rest(kin):
    cmd = commander(kin)
    q0 = cmd.trajectory.start.q_m
    points = [q0 + [0.005, 0.01, 0.0], q0 + [0.01, 0.0, 0.01], q0 + [0.0, 0.0, 0.0]]
    order = [2, 0, 1]  # any order of joint names
    cmd.joint_trajectory(1.0, None, [NAMES[i] for i in order], [0.3, 0.7, 1.2], [p[order] for p in points])
    q, qd, qdd = cmd.trajectory.sample_many([1.3, 1.7, 2.2])
    np.testing.assert_allclose(q, points, atol=1e-15)
    np.testing.assert_allclose(qd[-1], 0.0, atol=1e-15)
    np.testing.assert_allclose(qdd[-1], 0.0, atol=1e-12)
    for t in (1.0, 1.3, 1.7, 2.2):
        assert_c2_at(cmd, t)
    assert cmd.kind == "joint_trajectory" and cmd.end_s == pytest.approx(2.2)


def test_cubic_hits_the_given_velocities_and_quintic_the_accelerations(kin):
    cmd = commander(kin)
    q0 = cmd.trajectory.start.q_m
    positions = [q0 + [0.005, 0.0, 0.0], q0 + [0.01, 0.0, 0.0]]
    velocities = [[0.02, 0.01, -0.01], [0.0, 0.0, 0.0]]
    cmd.joint_trajectory(0.0, None, NAMES, [0.5, 1.0], positions, velocities)
    q, qd, _ = cmd.trajectory.sample_many([0.5, 1.0])
    np.testing.assert_allclose(q, positions, atol=1e-15)
    np.testing.assert_allclose(qd, velocities, atol=1e-14)
    accelerations = [[0.1, -0.1, 0.05], [0.0, 0.0, 0.0]]
    cmd.joint_trajectory(2.0, None, NAMES, [0.5, 1.0], positions, velocities, accelerations)
    q, qd, qdd = cmd.trajectory.sample_many([2.5, 3.0])
    np.testing.assert_allclose(qd, velocities, atol=1e-13)
    np.testing.assert_allclose(qdd, accelerations, atol=1e-12)
    assert_c2_at(cmd, 2.5)


def test_cartesian_waypoint_from_rest_is_the_minimum_jerk_move(kin):
    cmd = commander(kin)
    E0 = np.array(cmd.trajectory.settings.start_m)
    goal = E0 + [0.0, 0.02, -0.02]
    cmd.cartesian_trajectory(0.5, None, [2.0], [goal])
    s, _, _ = quintic_blend(np.linspace(0.0, 1.0, 9))
    np.testing.assert_allclose(sample_ee(cmd, 0.5 + np.linspace(0.0, 2.0, 9))[0], E0 + np.outer(s, goal - E0),
                               atol=1e-12)


def test_cartesian_velocities_are_end_effector_velocities(kin):
    cmd = commander(kin)
    E0 = np.array(cmd.trajectory.settings.start_m)
    points = [E0 + [0.02, 0.0, 0.0], E0 + [0.03, 0.01, 0.0]]
    velocities = [[0.05, 0.02, 0.0], [0.0, 0.0, 0.0]]
    cmd.cartesian_trajectory(0.0, None, [0.5, 1.0], points, velocities)
    E, Ed, _ = sample_ee(cmd, [0.5, 1.0])
    np.testing.assert_allclose(E, points, atol=1e-15)
    np.testing.assert_allclose(Ed, velocities, atol=1e-14)


def test_a_first_point_at_time_zero_must_be_the_current_one(kin):
    cmd = commander(kin)
    q0 = cmd.trajectory.start.q_m
    cmd.joint_trajectory(0.0, None, NAMES, [0.0, 1.0], [q0 + [1e-5, 0, 0], q0 + [0.01, 0, 0]])
    np.testing.assert_allclose(cmd.trajectory.sample_many([1.0])[0][0], q0 + [0.01, 0, 0], atol=1e-15)
    with pytest.raises(CommandRefused, match="at time_from_start 0, is .* mm from"):
        cmd.joint_trajectory(2.0, None, NAMES, [0.0, 1.0], [q0, q0])


def test_empty_command_holds_at_rest_or_brakes_within_the_limits(kin):
    cmd = commander(kin)
    E0 = np.array(cmd.trajectory.settings.start_m)
    cmd.joint_trajectory(0.0, None, [], [], [])
    assert cmd.kind == "stop" and cmd.trajectory.plan.end_time_s == -math.inf or cmd.end_s == 0.0
    np.testing.assert_allclose(sample_ee(cmd, [3.0])[0][0], E0, atol=1e-15)
    cmd.goal(1.0, None, E0 + [0.1, 0.0, 0.0])
    cmd.stop(1.1)  # moving at ~0.4 m/s
    assert_c2_at(cmd, 1.1)
    E, Ed, Edd = sample_ee(cmd, np.arange(1.1, cmd.end_s + 0.5, 1e-3))
    assert np.linalg.norm(Edd, axis=1).max() <= 5.0 * (1 + 1e-6)
    np.testing.assert_allclose(Ed[-1], 0.0, atol=1e-15)
    assert 0.0 < E[-1][0] - E0[0] < 0.1  # stopped short of the old goal


def test_status_reports_goal_progress_and_error(kin):
    cmd = commander(kin)
    assert cmd.status(0.0)["state"] == "waiting for the first command"
    E0 = np.array(cmd.trajectory.settings.start_m)
    cmd.goal(0.0, None, E0 + [0.1, 0.0, 0.0])
    q_plan = cmd.trajectory.sample_many([0.1875])[0][0]
    status = cmd.status(0.1875, q_plan + [0.001 / 5.75, 0.0, 0.0], 0.1875)
    assert status["state"] == "moving" and status["command"] == "goal"
    assert status["progress"] == pytest.approx(0.5) and status["remaining_s"] == pytest.approx(0.1875)
    np.testing.assert_allclose(status["goal_m"], E0 + [0.1, 0.0, 0.0], atol=1e-12)
    assert status["error_m"] == pytest.approx(0.001, rel=1e-9)
    assert cmd.status(1.0)["state"] == "holding"


# ------------------------------------------------------------------- refusals
def _refusals(q0):
    ok = [q0 + [0.01, 0, 0]]
    return {
        "nan": (NAMES, [1.0], [q0 + [math.nan, 0, 0]], None, "not finite"),
        "non-monotonic": (NAMES, [1.0, 0.5], ok * 2, None, "strictly increasing"),
        "unknown name": (("slider_x", "slider_y", "elbow"), [1.0], ok, None, r"unknown joint name\(s\) \['elbow'\]"),
        "missing name": (("slider_x", "slider_y"), [1.0], [[0.15, 0.0]], None, r"missing joint name\(s\) \['slider_z'\]"),
        "too fast": (NAMES, [0.05], [q0 + [0.02, 0, 0]], None, r"too fast: end-effector speed .* motion.max_speed_m_s"),
        "too hard": (NAMES, [0.2], [q0 + [0.005, 0, 0]], None, r"acceleration .* motion.max_acceleration_m_s2"),
        "not at rest": (NAMES, [1.0], ok, [[0.01, 0, 0]], "the last point must be at rest"),
        "wrong length": (NAMES, [1.0], [[0.15, 0.0]], None, "3 values"),
        "too long": (NAMES, [4000.0], ok, None, "at most 10000 points and 3600 s per command"),
    }


@pytest.mark.parametrize("case", list(_refusals(np.zeros(3))))
def test_refused_waypoints_leave_the_motion_unchanged(kin, case):
    cmd = commander(kin)
    E0 = np.array(cmd.trajectory.settings.start_m)
    cmd.goal(0.0, None, E0 + [0.05, 0.0, 0.0])
    plan = cmd.trajectory.plan
    names, times, positions, velocities, reason = _refusals(cmd.trajectory.start.q_m)[case]
    with pytest.raises(CommandRefused, match=reason):
        cmd.joint_trajectory(0.1, None, names, times, positions, velocities)
    assert cmd.trajectory.plan is plan and cmd.refused == 1 and cmd.accepted == 1
    assert cmd.last_refusal and cmd.kind == "goal"


def test_the_whole_path_is_checked_not_only_the_points(kin):
    from pantograph_control.core.trajectories.commanded import CommandedSettings

    start = kin.magnification * [0.015, 0.003, 0.05]
    settings = TrajectorySettings(commanded=CommandedSettings(start_m=tuple(start)))
    cmd = MotionCommander(make_trajectory("commanded", settings, kin), kin, MotionSettings(), NAMES)
    # Start and end are inside; the straight line between them passes the plane-angle singularity at za = 0.
    with pytest.raises(CommandRefused, match=r"leaves the workspace 0\.8[0-9]+ s after its start .* "
                                             r"plane-angle singularity margin"):
        cmd.joint_trajectory(0.0, None, NAMES, [2.0], [[0.015, 0.003, -0.05]])
    assert kin.in_workspace([0.015, 0.003, -0.05])


def test_other_refusals(kin):
    cmd = commander(kin)
    with pytest.raises(CommandRefused, match=r"goal: .* outside the workspace"):
        cmd.goal(0.0, None, [1.2, 0.0, 0.0])
    with pytest.raises(CommandRefused, match="in the past"):
        cmd.goal(1.0, 0.5, [0.9, 0.0, 0.0])
    with pytest.raises(CommandRefused, match="s ahead .* another clock"):
        cmd.goal(1.0, 1.8e9, [0.9, 0.0, 0.0])  # a wall-clock stamp against simulated time
    with pytest.raises(CommandRefused, match="translations: every point needs 3 values"):
        cmd.cartesian_trajectory(0.0, None, [1.0], [[0.9, 0.0]])
    assert cmd.refused == 4 and cmd.accepted == 0
    cmd.goal(1.0, 1.05, [0.9, 0.0, 0.0])  # a stamp in the future: the move starts then
    assert cmd.start_s == 1.05


def test_a_paper_trajectory_refuses_every_command(kin):
    cmd = commander(kin, "quintic")
    assert not cmd.enabled
    with pytest.raises(CommandRefused, match="trajectory.name is 'quintic': commands are taken only with"):
        cmd.goal(0.0, None, [0.9, 0.0, 0.0])
    with pytest.raises(CommandRefused, match="never preempted"):
        cmd.joint_trajectory(0.0, None, [], [], [])
    assert cmd.refused == 2 and "never preempted" in cmd.status(0.0)["state"]


def test_a_plan_holds_before_and_after_its_segments():
    plan = Plan.hold([1.0, 2.0])
    q, qd, _ = plan.sample_many([-1.0, 5.0])
    np.testing.assert_array_equal(q, [[1.0, 2.0]] * 2)
    assert not qd.any() and plan.end_time_s == -math.inf
    np.testing.assert_array_equal(plan.rest, [1.0, 2.0])


def test_pantograph_goal_says_the_goal_rounded_and_when_it_arrives_from_now():
    from pantograph_control.tools.goal import accepted_text

    state = {"state": "moving", "goal_m": "[0.8499999999999999, -0.0, 0.01999999999999998]",
             "remaining_s": "1.9990000000000006", "end_s": "10.467490751"}
    assert accepted_text(state) == ("accepted: moving, goal [0.85, -0.0, 0.02] m, arrives in 2.00 s "
                                    "(t = 10.467 s on the trajectory clock)")
    assert accepted_text({"state": "holding", "goal_m": "?"}) == "accepted: holding, goal ? m"
