"""follow_joint_trajectory's goal semantics in the core (JTC's tolerances and result codes), hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from pantograph_control.core.commands import CommandRefused, MotionCommander, MotionSettings
from pantograph_control.core.follow_joint_trajectory import (
    GoalMonitor,
    GoalTolerances,
    ResultCode,
    StateTolerance,
    goal_tolerances,
    refusal_code,
    resolve_tolerance,
    within_tolerance,
)
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.settings import load_settings
from pantograph_control.core.trajectories import make_trajectory

NAMES = ("slider_x", "slider_y", "slider_z")
DEFAULTS = GoalTolerances.defaults(MotionSettings(path_tolerance_m=0.002, goal_tolerance_m=0.001,
                                                  stopped_velocity_tolerance_m_s=0.01, goal_time_s=0.5))


def test_result_codes_are_control_msgs():
    assert [(c.name, int(c)) for c in ResultCode] == [
        ("SUCCESSFUL", 0), ("INVALID_GOAL", -1), ("INVALID_JOINTS", -2), ("OLD_HEADER_TIMESTAMP", -3),
        ("PATH_TOLERANCE_VIOLATED", -4), ("GOAL_TOLERANCE_VIOLATED", -5)]


def test_resolve_tolerance_is_jtcs():
    assert resolve_tolerance(0.5, 1.2) == 1.2  # positive: the goal's
    assert resolve_tolerance(0.5, 0.0) == 0.5  # zero: the default
    assert resolve_tolerance(0.5, -1.0) == 0.0  # -1: erased, not checked
    for bad in (-0.5, -2.0, float("nan")):
        with pytest.raises(ValueError, match="illegal|finite"):
            resolve_tolerance(0.5, bad)


def test_defaults_come_from_motion_settings():
    assert DEFAULTS.path == (StateTolerance(0.002),) * 3
    assert DEFAULTS.goal == (StateTolerance(0.001, 0.01),) * 3 and DEFAULTS.goal_time_s == 0.5
    shipped = GoalTolerances.defaults(load_settings().motion)  # JTC's defaults: only the stopped velocity
    assert shipped.path == (StateTolerance(),) * 3 and shipped.goal == (StateTolerance(0.0, 0.01),) * 3
    assert shipped.goal_time_s == 0.0


def test_goal_tolerances_override_per_joint_and_fall_back_on_a_bad_entry():
    tolerances, warning = goal_tolerances(DEFAULTS, NAMES, path_tolerance=[("slider_y", 0.005, 0.0, 0.3)],
                                          goal_tolerance=[("slider_z", -1.0, -1.0, 0.0)], goal_time_tolerance_s=0.0)
    assert warning == ""
    assert tolerances.path == (StateTolerance(0.002), StateTolerance(0.005, 0.0, 0.3), StateTolerance(0.002))
    assert tolerances.goal[:2] == (StateTolerance(0.001, 0.01),) * 2 and tolerances.goal[2] == StateTolerance()
    assert tolerances.goal_time_s == 0.5  # 0: the default
    for kwargs, why in (({"path_tolerance": [("elbow", 0.1, 0, 0)]}, "joint 'elbow' of goal.path_tolerance"),
                        ({"goal_tolerance": [("slider_x", -0.5, 0, 0)]}, "goal.goal_tolerance: tolerance -0.5"),
                        ({"goal_time_tolerance_s": -3.0}, "goal_time_tolerance")):
        tolerances, warning = goal_tolerances(DEFAULTS, NAMES, **kwargs)
        assert tolerances == DEFAULTS and why in warning and "default tolerances" in warning


def test_within_tolerance_checks_only_the_nonzero_bounds():
    assert within_tolerance((0.0019, 5.0, 9.0), StateTolerance(0.002))
    assert not within_tolerance((-0.0021, 0.0, 0.0), StateTolerance(0.002))
    assert not within_tolerance((0.0, 0.02, 0.0), StateTolerance(0.0, 0.01))
    assert not within_tolerance((0.0, 0.0, -0.4), StateTolerance(0.0, 0.0, 0.3))
    assert within_tolerance((1.0, 1.0, 1.0), StateTolerance())
    assert StateTolerance(0.1, 0.2, 0.3).bounds == (0.1, 0.2, 0.3)  # the order of an error sample


def _monitor(**kwargs):
    tolerances, _ = goal_tolerances(DEFAULTS, NAMES, **kwargs)
    return GoalMonitor(tolerances, end_s=2.0, joint_names=NAMES)


def test_path_tolerance_aborts_before_the_last_point():
    monitor = _monitor()
    assert monitor.update(0.5, [0.0019, 0, 0], [1.0, 0, 0]) is None  # velocity not bounded on the path
    outcome = monitor.update(1.0, [0, -0.0025, 0], [0, 0, 0])
    assert outcome.code == ResultCode.PATH_TOLERANCE_VIOLATED
    assert "slider_y position error -0.0025 m > 0.002" in outcome.error_string and "t = 1.000 s" in outcome.error_string


def test_the_first_sample_is_checked_against_the_path_even_after_the_last_point():
    outcome = _monitor().update(2.5, [0.003, 0, 0], [0, 0, 0])
    assert outcome.code == ResultCode.PATH_TOLERANCE_VIOLATED
    # Later samples after the last point: only the goal tolerance (0.003 > 0.001 there: not yet reached).
    monitor = _monitor()
    assert monitor.update(1.9, [0, 0, 0], [0, 0, 0]) is None
    assert monitor.update(2.1, [0.003, 0, 0], [0, 0, 0]) is None


def test_goal_succeeds_within_its_tolerance_and_waits_until_goal_time():
    monitor = _monitor()
    assert monitor.update(1.0, [0, 0, 0], [0, 0, 0]) is None
    assert monitor.update(2.0, [0.0005, 0, 0], [0, 0.02, 0]) is None  # velocity 0.02 > 0.01: not stopped
    assert monitor.update(2.4, [0.0005, 0, 0], [0, 0.02, 0]) is None  # 0.4 s late, within goal_time 0.5 s
    outcome = monitor.update(2.45, [0.0005, 0, 0], [0, 0.005, 0])
    assert outcome.code == ResultCode.SUCCESSFUL and outcome.succeeded
    assert outcome.error_string == "Goal successfully reached!"


def test_goal_tolerance_violated_after_goal_time():
    monitor = _monitor()
    assert monitor.update(2.5, [0.0015, 0, 0], [0, 0, 0]) is None  # 0.5 s late: not more than goal_time
    outcome = monitor.update(2.625, [0.0015, 0, 0], [0, 0, 0])
    assert outcome.code == ResultCode.GOAL_TOLERANCE_VIOLATED and not outcome.succeeded
    assert "exceeding by 0.125000 seconds" in outcome.error_string
    assert "slider_x position error 0.0015 m > 0.001" in outcome.error_string


def test_a_zero_goal_time_waits_without_limit_and_an_erased_goal_tolerance_succeeds_at_once():
    monitor = _monitor(goal_time_tolerance_s=-1.0)  # erased: 0, no limit
    assert monitor.update(1000.0, [0.0015, 0, 0], [0, 0, 0]) is None
    monitor = _monitor(goal_tolerance=[(name, -1.0, -1.0, -1.0) for name in NAMES])
    assert monitor.update(1.5, [0, 0, 0], [0, 0, 0]) is None  # the first sample is checked against the path
    assert monitor.update(2.0, [1.0, 1.0, 1.0], [1.0, 1.0, 1.0]).succeeded


def test_an_unmeasured_acceleration_counts_as_zero():
    monitor = _monitor(path_tolerance=[("slider_x", 0.0, 0.0, 0.1)])
    assert monitor.update(0.1, [0, 0, 0], [0, 0, 0]) is None
    assert monitor.update(0.2, [0, 0, 0], [0, 0, 0], [0.2, 0, 0]).code == ResultCode.PATH_TOLERANCE_VIOLATED


def test_refusals_map_to_result_codes():
    settings = load_settings()
    kinematics = PantographKinematics(settings.geometry)
    commander = MotionCommander(make_trajectory("commanded", settings.trajectories, kinematics), kinematics,
                                settings.motion, NAMES)
    q0 = commander.trajectory.start.q_m
    cases = [((NAMES[:2] + ("elbow",), [1.0], [q0]), ResultCode.INVALID_JOINTS),
             ((NAMES[:2], [1.0], [q0[:2]]), ResultCode.INVALID_JOINTS),
             ((NAMES, [1.0, 0.5], [q0, q0]), ResultCode.INVALID_GOAL),  # time_from_start not increasing
             ((NAMES, [0.01], [q0 + [0.05, 0, 0]]), ResultCode.INVALID_GOAL)]  # too fast
    for (names, times, positions), code in cases:
        with pytest.raises(CommandRefused) as refused:
            commander.joint_trajectory(5.0, None, names, times, positions)
        assert refusal_code(refused.value.kind) == code, refused.value
    with pytest.raises(CommandRefused) as refused:
        commander.joint_trajectory(5.0, 4.0, NAMES, [1.0], [q0])  # stamped 1 s in the past
    assert refusal_code(refused.value.kind) == ResultCode.OLD_HEADER_TIMESTAMP and "in the past" in str(refused.value)
    assert commander.refused == 5 and commander.accepted == 0
    np.testing.assert_array_equal(commander.trajectory.plan.state(6.0)[0], q0)  # the plan is unchanged
