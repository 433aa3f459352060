"""A ``follow_joint_trajectory`` goal's tolerances and result, decided as JTC (``tolerances.hpp``) does; the action
server converts the messages (docs/ros_interface.md, "The follow_joint_trajectory action")."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Sequence

import numpy as np

__all__ = ["ResultCode", "ERASE", "StateTolerance", "GoalTolerances", "resolve_tolerance", "goal_tolerances",
           "within_tolerance", "GoalOutcome", "GoalMonitor", "refusal_code"]

#: The tolerance value that erases a default (control_msgs/JointTolerance: the joint moves unrestricted).
ERASE = -1.0
#: The quantities of an error sample and a :class:`StateTolerance`, in order, and their units.
_QUANTITIES, _UNITS = ("position", "velocity", "acceleration"), ("m", "m/s", "m/s^2")


class ResultCode(IntEnum):
    """``FollowJointTrajectory.Result.error_code`` (control_msgs)."""

    SUCCESSFUL = 0
    INVALID_GOAL = -1
    INVALID_JOINTS = -2
    OLD_HEADER_TIMESTAMP = -3
    PATH_TOLERANCE_VIOLATED = -4
    GOAL_TOLERANCE_VIOLATED = -5


@dataclass(frozen=True)
class StateTolerance:
    """Bounds on ``|desired - actual|`` of one slider (position [m], velocity [m/s], acceleration [m/s^2]); 0: none."""

    position: float = 0.0
    velocity: float = 0.0
    acceleration: float = 0.0

    @property
    def bounds(self) -> tuple[float, float, float]:
        """``(position, velocity, acceleration)``, in the order of an error sample."""
        return self.position, self.velocity, self.acceleration


@dataclass(frozen=True)
class GoalTolerances:
    """One goal's tolerances, a :class:`StateTolerance` per slider: ``path`` before the last point's time
    (JTC's ``state_tolerance``), ``goal`` from then on (``goal_state_tolerance``); ``goal_time_s`` [s]: how
    long after it the goal may still be missed, 0: no limit."""

    path: tuple
    goal: tuple
    goal_time_s: float = 0.0

    @classmethod
    def defaults(cls, limits) -> "GoalTolerances":
        """The defaults of ``motion.*`` (``commands.MotionSettings``) for the 3 sliders."""
        path = StateTolerance(position=limits.path_tolerance_m)
        goal = StateTolerance(position=limits.goal_tolerance_m, velocity=limits.stopped_velocity_tolerance_m_s)
        return cls((path,) * 3, (goal,) * 3, limits.goal_time_s)


def resolve_tolerance(default: float, requested: float) -> float:
    """A goal's tolerance against the default: > 0 replaces it, 0 keeps it, -1 erases it (0), else ValueError."""
    requested = float(requested)
    if not math.isfinite(requested):
        raise ValueError(f"tolerance {requested} is not finite")
    if requested > 0.0:
        return requested
    if abs(requested - ERASE) < np.finfo(np.float32).eps:
        return 0.0
    if requested < 0.0:
        raise ValueError(f"tolerance {requested:g} is illegal: use > 0, 0 (the default) or -1 (erase)")
    return float(default)


def goal_tolerances(defaults: GoalTolerances, joint_names: Sequence[str], path_tolerance=(), goal_tolerance=(),
                    goal_time_tolerance_s: float = 0.0) -> tuple[GoalTolerances, str]:
    """``defaults`` with a goal's entries ``(name, position, velocity, acceleration)`` (control_msgs/JointTolerance)
    applied as JTC's ``get_segment_tolerances``, and a warning: empty, or why the goal's tolerances were ignored."""
    names = list(joint_names)
    try:
        goal_time_s = resolve_tolerance(defaults.goal_time_s, goal_time_tolerance_s)
    except ValueError as exc:
        return defaults, f"goal_time_tolerance: {exc}; using the default tolerances"
    resolved = {"path_tolerance": list(defaults.path), "goal_tolerance": list(defaults.goal)}
    for field, entries in (("path_tolerance", path_tolerance), ("goal_tolerance", goal_tolerance)):
        for name, *values in entries:
            if name not in names:
                return defaults, (f"joint '{name}' of goal.{field} does not exist (expected one of {names}); "
                                  "using the default tolerances")
            i = names.index(name)
            try:
                resolved[field][i] = StateTolerance(*map(resolve_tolerance, resolved[field][i].bounds, values))
            except ValueError as exc:
                return defaults, f"joint '{name}' of goal.{field}: {exc}; using the default tolerances"
    return GoalTolerances(tuple(resolved["path_tolerance"]), tuple(resolved["goal_tolerance"]), goal_time_s), ""


def _exceeded(error: Sequence[float], tolerance: StateTolerance) -> list[tuple[int, float, float]]:
    """``(k, value, bound)`` of each entry of ``error`` outside its checked (> 0) bound of ``tolerance``."""
    return [(k, value, bound) for k, (value, bound) in enumerate(zip(error, tolerance.bounds))
            if bound > 0.0 and abs(value) > bound]


def within_tolerance(error: Sequence[float], tolerance: StateTolerance) -> bool:
    """Whether one slider's ``(position, velocity, acceleration)`` error is within ``tolerance`` (0: not checked)."""
    return not _exceeded(error, tolerance)


@dataclass(frozen=True)
class GoalOutcome:
    """How a goal ended: ``code`` (:class:`ResultCode`) and ``error_string`` (JTC's wording)."""

    code: ResultCode
    error_string: str

    @property
    def succeeded(self) -> bool:
        return self.code == ResultCode.SUCCESSFUL


class GoalMonitor:
    """Checks an accepted goal's actual state against its plan and decides its result; ``end_s`` [s]: the
    trajectory time of its last point, ``joint_names``: the sliders in the plan's order."""

    def __init__(self, tolerances: GoalTolerances, end_s: float, joint_names: Sequence[str]):
        self.tolerances = tolerances
        self.end_s = float(end_s)
        self.joint_names = tuple(joint_names)
        self._first = True

    def observe(self, t_s: float, desired, q, qd) -> tuple[tuple, tuple, GoalOutcome | None]:
        """``(actual, error = desired - actual, outcome of update)`` of ``q`` [m], ``qd`` [m/s] at ``t_s`` [s]."""
        actual = (np.asarray(q, dtype=float), np.asarray(qd, dtype=float))
        error = (desired[0] - actual[0], desired[1] - actual[1])
        return actual, error, self.update(t_s, *error)

    def update(self, t_s: float, error_q, error_qd, error_qdd=None) -> GoalOutcome | None:
        """The outcome of one sample of ``desired - actual`` ([m], [m/s], [m/s^2]) at ``t_s`` [s], or None (goes on);
        an acceleration error not measured (None) counts as 0, as JTC's empty field."""
        n = len(self.joint_names)
        errors = np.column_stack([np.asarray(e, dtype=float).reshape(n) for e in
                                  (error_q, error_qd, np.zeros(n) if error_qdd is None else error_qdd)])
        before_last = t_s < self.end_s
        first, self._first = self._first, False
        if before_last or first:
            for i, tolerance in enumerate(self.tolerances.path):
                if not within_tolerance(errors[i], tolerance):
                    return GoalOutcome(ResultCode.PATH_TOLERANCE_VIOLATED, "Aborted due to path tolerance violation: "
                                       f"{self._describe(i, errors[i], tolerance)} at t = {t_s:.3f} s")
        if before_last:
            return None
        outside = [i for i, tol in enumerate(self.tolerances.goal) if not within_tolerance(errors[i], tol)]
        if not outside:
            return GoalOutcome(ResultCode.SUCCESSFUL, "Goal successfully reached!")
        late_s = t_s - self.end_s
        if self.tolerances.goal_time_s > 0.0 and late_s > self.tolerances.goal_time_s:
            i = outside[0]
            return GoalOutcome(ResultCode.GOAL_TOLERANCE_VIOLATED,
                               f"Aborted due to goal_time_tolerance exceeding by "
                               f"{late_s - self.tolerances.goal_time_s:.6f} seconds: "
                               f"{self._describe(i, errors[i], self.tolerances.goal[i])}")
        return None

    def _describe(self, i: int, error, tolerance: StateTolerance) -> str:
        parts = [f"{_QUANTITIES[k]} error {value:.6g} {_UNITS[k]} > {bound:g}"
                 for k, value, bound in _exceeded(error, tolerance)]
        return f"{self.joint_names[i]} " + ", ".join(parts)


def refusal_code(kind: str) -> ResultCode:
    """The result code of a refused goal from the refusal's kind (``commands.CommandRefused.kind``)."""
    return {"joints": ResultCode.INVALID_JOINTS, "old_stamp": ResultCode.OLD_HEADER_TIMESTAMP}.get(
        kind, ResultCode.INVALID_GOAL)
