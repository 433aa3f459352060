"""Commands for the arm: goals and waypoint trajectories checked and spliced into the streamed plan, with
joint_trajectory_controller's semantics (docs/ros_interface.md, "Commanding the arm")."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from pantograph_control.core.kinematics import PantographKinematics, WorkspaceError
from pantograph_control.core.motion_plan import minimum_jerk_duration, quintic_coefficients, segments_through
from pantograph_control.core.schema import Section, param
from pantograph_control.core.trajectories.base import WORKSPACE_CHECK_STEP_S
from pantograph_control.core.trajectories.commanded import CommandedTrajectory

__all__ = ["MotionSettings", "CommandRefused", "MotionCommander"]

#: A stamp at most this much older than now counts as now [s]; an older one is refused.
PAST_STAMP_TOLERANCE_S = 0.1
#: A stamp further ahead than this is refused (a client on another clock, e.g. wall time against simulated) [s].
FUTURE_STAMP_LIMIT_S = 60.0
#: How far (end-effector distance) a first point at ``time_from_start`` 0 may be from the plan [m].
START_TOLERANCE_M = 1e-3
#: Relative slack of the limit checks (a minimum-jerk move at the limit peaks exactly at it).
_LIMIT_SLACK = 1e-6
#: Goal and stop from a moving state: each try lengthens the move by this factor, at most this often.
_STRETCH, _STRETCH_TRIES = 1.25, 40
#: Shortest braking or goal move [s].
_MIN_MOVE_S = 0.01
#: Most points a waypoint command may have, and its longest motion [s].
MAX_POINTS, MAX_MOTION_S = 10000, 3600.0
#: Samples checked at once (bounds the memory of a long motion's check).
_CHECK_CHUNK = 65536


@dataclass(frozen=True)
class MotionSettings(Section):
    """The ``motion:`` section: limits of commanded motions (end-effector space)."""

    key = "motion"

    max_speed_m_s: float = param(
        0.5, unit="m/s", gt=0.0, le=10.0,
        description="Commanded motions: end-effector speed limit |Ed|. A goal's minimum-jerk duration is the "
                    "shortest within this and motion.max_acceleration_m_s2; waypoints faster are refused.")
    max_acceleration_m_s2: float = param(
        5.0, unit="m/s^2", gt=0.0, le=1000.0,
        description="Commanded motions: end-effector acceleration limit |Edd| (goals, waypoints, braking).")
    path_tolerance_m: float = param(
        0.0, unit="m", ge=0.0, le=1.0,
        description="follow_joint_trajectory goals: default path tolerance |q_des - q| of every slider until the "
                    "last point (JTC constraints.<joint>.trajectory); 0: not checked.")
    goal_tolerance_m: float = param(
        0.0, unit="m", ge=0.0, le=1.0,
        description="follow_joint_trajectory goals: default goal tolerance |q_des - q| of every slider from the "
                    "last point on (JTC constraints.<joint>.goal); 0: not checked.")
    stopped_velocity_tolerance_m_s: float = param(
        0.01, unit="m/s", ge=0.0, le=10.0,
        description="follow_joint_trajectory goals: default goal tolerance on each slider's velocity error "
                    "(JTC constraints.stopped_velocity_tolerance); 0: not checked.")
    goal_time_s: float = param(
        0.0, unit="s", ge=0.0, le=3600.0,
        description="follow_joint_trajectory goals: default time after the last point within which the goal "
                    "tolerance must be met (JTC constraints.goal_time); 0: wait without limit.")


class CommandRefused(ValueError):
    """A command was not accepted (the message says why); the motion in progress continues. ``kind`` (for a
    result code): ``joints`` (unknown, missing or repeated names), ``old_stamp`` (in the past) or ``invalid``."""

    def __init__(self, message: str, kind: str = "invalid"):
        super().__init__(message)
        self.kind = kind


def _counted(command):
    """A :class:`MotionCommander` command whose refusal is counted (:meth:`MotionCommander.refuse`)."""
    @functools.wraps(command)
    def counted(self, *args, **kwargs):
        try:
            return command(self, *args, **kwargs)
        except CommandRefused as exc:
            raise self.refuse(str(exc), exc.kind) from None
    return counted


def _vector_rows(rows, what: str, n: int) -> np.ndarray | None:
    """``rows`` (one sequence per point, all of length 3 or all empty) as an (n, 3) array, or None if none."""
    if rows is None:
        return None
    rows = [list(r) for r in rows]
    if len(rows) != n:
        raise CommandRefused(f"{len(rows)} rows of values for {n} points")
    lengths = {len(r) for r in rows}
    if lengths <= {0}:
        return None
    if lengths != {3}:
        raise CommandRefused(f"{what}: every point needs 3 values or none (JTC: all or no points), "
                             f"got lengths {sorted(lengths)}")
    values = np.asarray(rows, dtype=float).reshape(n, 3)
    bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if bad.size:
        raise CommandRefused(f"{what} of point {int(bad[0])} not finite: {values[bad[0]].tolist()}")
    return values


class MotionCommander:
    """Validates commands and splices them into the plan of ``trajectory`` (if a :class:`CommandedTrajectory`);
    ``joint_names``: the sliders in the plan's order. Counts ``accepted``, ``refused`` (``last_refusal``); the
    last accepted command's ``kind`` ("" before the first), ``start_s``, ``end_s`` [s]."""

    def __init__(self, trajectory, kinematics: PantographKinematics, limits: MotionSettings,
                 joint_names: Sequence[str]):
        self.trajectory = trajectory
        self.kinematics = kinematics
        self.limits = limits
        self.joint_names = tuple(joint_names)
        self._m = np.asarray(kinematics.magnification, dtype=float)
        self.accepted = 0
        self.refused = 0
        self.last_refusal = ""
        self.kind = ""
        self.start_s = self.end_s = 0.0

    @property
    def enabled(self) -> bool:
        """True if the streamed trajectory takes commands."""
        return isinstance(self.trajectory, CommandedTrajectory)

    def refuse(self, reason: str, kind: str = "invalid") -> CommandRefused:
        """Count a refusal (also one found while converting a message) and return its exception."""
        self.refused += 1
        self.last_refusal = reason
        return CommandRefused(reason, kind)

    @_counted
    def joint_trajectory(self, now_s: float, stamp_s: float | None, names: Sequence[str], times_s: Sequence[float],
                         positions, velocities=None, accelerations=None) -> str:
        """Follow slider-space waypoints, one sequence per point in the order of ``names`` (any order);
        returns a summary of the accepted motion or raises CommandRefused."""
        n = len(times_s)
        order = self._order(names) if n else [0, 1, 2]  # JTC's stop: no points, no names
        q, qd, qdd = (None if r is None else r[:, order] for r in
                      (_vector_rows(x, what, n) for x, what in
                       ((positions, "positions"), (velocities, "velocities"), (accelerations, "accelerations"))))
        if n and q is None:
            raise CommandRefused("every point needs positions")
        return self._waypoints("joint_trajectory", now_s, stamp_s, times_s, q, qd, qdd)

    @_counted
    def cartesian_trajectory(self, now_s: float, stamp_s: float | None, times_s: Sequence[float], translations,
                             velocities=None, accelerations=None) -> str:
        """Follow end-effector waypoints [m] (velocities [m/s], accelerations [m/s^2] optional)."""
        n = len(times_s)
        E, Ed, Edd = (_vector_rows(x, what, n) for x, what in
                      ((translations, "translations"), (velocities, "linear velocities"),
                       (accelerations, "linear accelerations")))
        if n and E is None:
            raise CommandRefused("every point needs a translation")
        # The Jacobian is constant, so accelerations map to the sliders as velocities do.
        q = None if E is None else self._inverse(E)
        qd = None if Ed is None else self.kinematics.velocity_inverse(Ed)
        qdd = None if Edd is None else self.kinematics.velocity_inverse(Edd)
        return self._waypoints("cartesian_trajectory", now_s, stamp_s, times_s, q, qd, qdd)

    @_counted
    def goal(self, now_s: float, stamp_s: float | None, E_m) -> str:
        """Minimum-jerk move to end-effector point ``E_m`` [m] within the limits; may raise CommandRefused."""
        E = _vector_rows([list(np.asarray(E_m, dtype=float).reshape(-1))], "goal", 1)
        S = self._start(now_s, stamp_s)
        p1 = self._inverse(E, "goal")[0]
        distance = float(np.linalg.norm((p1 - self.trajectory.plan.state(S)[0]) * self._m))
        duration = max(_MIN_MOVE_S, minimum_jerk_duration(distance, self.limits.max_speed_m_s,
                                                          self.limits.max_acceleration_m_s2))
        return self._fit("goal", S, duration, lambda h: p1)

    @_counted
    def stop(self, now_s: float) -> str:
        """Empty command: hold where the plan is at rest, or brake to rest within the limits."""
        return self._stop(self._start(now_s, None))

    def status(self, t_s: float, actual_q=None, actual_t_s: float | None = None) -> dict:
        """The ``motion_state`` topic's values at trajectory time ``t_s`` (docs/ros_interface.md); ``error_m`` with
        the measured sliders ``actual_q`` of time ``actual_t_s``."""
        values = {"accepted": self.accepted, "refused": self.refused, "last_refusal": self.last_refusal}
        if not self.enabled:
            return {"state": self._disabled_reason(), **values}
        plan = self.trajectory.plan
        span = self.end_s - self.start_s
        progress = 1.0 if span <= 0.0 else min(1.0, max(0.0, (t_s - self.start_s) / span))
        state = ("moving" if t_s < plan.end_time_s else "holding") if self.accepted else "waiting for the first command"
        values.update(state=state, command=self.kind, goal_m=(plan.rest * self._m).tolist(),
                      progress=progress, remaining_s=max(0.0, self.end_s - t_s),
                      start_s=self.start_s, end_s=self.end_s)
        if actual_q is not None:
            q_plan = plan.state(t_s if actual_t_s is None else actual_t_s)[0]
            values["error_m"] = float(np.linalg.norm((np.asarray(actual_q, dtype=float) - q_plan) * self._m))
        return values

    def _stop(self, S: float) -> str:
        q0, v0, a0 = self.trajectory.plan.state(S)
        speed = float(np.linalg.norm(v0 * self._m))
        if speed == 0.0 and not np.any(a0):
            return self._accept("stop", S, [S], None)
        duration = max(_MIN_MOVE_S, 2.0 * speed / self.limits.max_acceleration_m_s2)
        return self._fit("stop", S, duration, lambda h: q0 + 0.5 * h * v0)

    def _disabled_reason(self) -> str:
        return (f"trajectory.name is '{self.trajectory.name}': commands are taken only with trajectory.name "
                f"'commanded' (a paper trajectory is never preempted)")

    def _start(self, now_s: float, stamp_s: float | None) -> float:
        if not self.enabled:
            raise CommandRefused(self._disabled_reason())
        if stamp_s is None:
            return float(now_s)
        if not math.isfinite(stamp_s):
            raise CommandRefused(f"header.stamp is not finite: {stamp_s}")
        if stamp_s < now_s - PAST_STAMP_TOLERANCE_S:
            raise CommandRefused(f"header.stamp is {now_s - stamp_s:.3f} s in the past (more than "
                                 f"{PAST_STAMP_TOLERANCE_S} s); use a zero stamp to start now", "old_stamp")
        if stamp_s > now_s + FUTURE_STAMP_LIMIT_S:
            raise CommandRefused(f"header.stamp is {stamp_s - now_s:.3f} s ahead (more than "
                                 f"{FUTURE_STAMP_LIMIT_S:g} s: another clock?); use a zero stamp to start now")
        return max(float(now_s), float(stamp_s))

    def _order(self, names: Sequence[str]) -> list[int]:
        names = list(names)
        unknown = sorted(set(names) - set(self.joint_names))
        if unknown:
            raise CommandRefused(f"unknown joint name(s) {unknown}; expected {list(self.joint_names)} in any order",
                                 "joints")
        if len(names) != len(set(names)):
            raise CommandRefused(f"repeated joint name(s) in {names}", "joints")
        missing = [j for j in self.joint_names if j not in names]
        if missing:
            raise CommandRefused(f"missing joint name(s) {missing}; every one of {list(self.joint_names)} is needed",
                                 "joints")
        return [names.index(j) for j in self.joint_names]

    def _inverse(self, E: np.ndarray, what: str = "point") -> np.ndarray:
        q = np.empty_like(E)
        for i, point in enumerate(E):
            try:
                q[i] = self.kinematics.inverse(point)
            except WorkspaceError as exc:
                raise CommandRefused(f"{what} {i}: {exc}" if what == "point" else f"{what}: {exc}") from None
        return q

    def _waypoints(self, kind, now_s, stamp_s, times_s, q, qd, qdd) -> str:
        times = np.asarray(list(times_s), dtype=float).reshape(-1)
        if not np.isfinite(times).all():
            raise CommandRefused(f"time_from_start not finite: {times.tolist()}")
        S = self._start(now_s, stamp_s)
        if not times.size:
            return self._stop(S)
        if times.size > MAX_POINTS or times[-1] > MAX_MOTION_S:
            raise CommandRefused(f"{times.size} points over {times[-1]:g} s: at most {MAX_POINTS} points and "
                                 f"{MAX_MOTION_S:g} s per command")
        if times[0] < 0.0 or np.any(np.diff(times) <= 0.0):
            raise CommandRefused(f"time_from_start must be >= 0 and strictly increasing, got {times.tolist()}")
        if qdd is not None and qd is None:
            raise CommandRefused("accelerations given without velocities")
        for what, values in (("velocities", qd), ("accelerations", qdd)):
            if values is not None and np.any(values[-1]):
                raise CommandRefused(f"the last point must be at rest; its {what} are {values[-1].tolist()}")
        q0, v0, a0 = self.trajectory.plan.state(S)
        if times[0] == 0.0:
            offset = float(np.linalg.norm((q[0] - q0) * self._m))
            if offset > START_TOLERANCE_M:
                raise CommandRefused(f"the first point, at time_from_start 0, is {offset * 1e3:.3f} mm from where "
                                     f"the arm is commanded to be (more than {START_TOLERANCE_M * 1e3:g} mm)")
            times = times[1:]
            q, qd, qdd = (None if x is None else x[1:] for x in (q, qd, qdd))
            if not times.size:
                return self._stop(S)
        knots = np.concatenate([[S], S + times])
        Q, V, A = (None if x is None else np.vstack([x0, x]) for x0, x in ((q0, q), (v0, qd), (a0, qdd)))
        segments = segments_through(knots, Q, V, A, start_velocity=v0, start_acceleration=a0)
        reason = self._violation(S, knots, segments)
        if reason is not None:
            raise CommandRefused(reason)
        return self._accept(kind, S, knots, segments)

    def _fit(self, kind: str, S: float, duration: float, end) -> str:
        """Accept the quintic from the plan's state at ``S`` to rest at ``end(h)`` over ``[S, S + h]``, lengthening
        ``h`` until it is within the limits."""
        q0, v0, a0 = self.trajectory.plan.state(S)
        zero = np.zeros(3)
        for _ in range(_STRETCH_TRIES):
            knots = np.array([S, S + duration])
            coefficients = quintic_coefficients(q0, v0, a0, end(duration), zero, zero, duration)[None]
            reason = self._violation(S, knots, coefficients)
            if reason is None:
                return self._accept(kind, S, knots, coefficients)
            if "exceeds motion." not in reason:
                break  # the workspace: a longer move does not help
            duration *= _STRETCH
        raise CommandRefused(reason)

    def _violation(self, S: float, knots: np.ndarray, coefficients) -> str | None:
        """Why the plan spliced with these segments breaks the workspace or a limit, or None."""
        plan = self.trajectory.plan.spliced(S, knots, coefficients)
        times = np.union1d(np.arange(S, knots[-1], WORKSPACE_CHECK_STEP_S), knots)
        for first in range(0, times.size, _CHECK_CHUNK):
            t = times[first:first + _CHECK_CHUNK]
            q, qd, qdd = plan.sample_many(t)
            found = self.kinematics.first_violation(q)
            if found is not None:
                k, reason = found
                return (f"the motion leaves the workspace {t[k] - S:.3f} s after its start (E = "
                        f"{np.round(q[k] * self._m, 6).tolist()} m): {reason}")
            for values, limit, name, what, unit in (
                    (qd, self.limits.max_speed_m_s, "max_speed_m_s", "speed", "m/s"),
                    (qdd, self.limits.max_acceleration_m_s2, "max_acceleration_m_s2", "acceleration", "m/s^2")):
                norm = np.linalg.norm(values * self._m, axis=1)
                k = int(np.argmax(norm))
                if norm[k] > limit * (1.0 + _LIMIT_SLACK):
                    return (f"too fast: end-effector {what} {norm[k]:.4g} {unit} {t[k] - S:.3f} s after the start "
                            f"exceeds motion.{name} = {limit:g} {unit}")
        return None

    def _accept(self, kind: str, S: float, knots, coefficients) -> str:
        self.trajectory.plan = self.trajectory.plan.spliced(S, knots, coefficients)
        self.accepted += 1
        self.kind = kind
        self.start_s = S
        self.end_s = max(S, self.trajectory.plan.end_time_s)
        goal = np.round(self.trajectory.plan.rest * self._m, 6).tolist()
        return f"{kind} accepted: from t = {S:.3f} s to {self.end_s:.3f} s, ending at rest at E = {goal} m"
