"""Time-stamped setpoint windows, their quintic Hermite interpolation (a sample unchanged on its own time: lockstep
equals the in-process loop bit for bit), workspace screen and rejoin blend (docs/reliability.md)."""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.node_settings import MAX_SETPOINT_SPACING_PERIODS
from pantograph_control.core.motion_plan import MIN_JERK_PEAK_SPEED
from pantograph_control.core.trajectories import Setpoint

__all__ = ["MAX_SETPOINT_SPACING_PERIODS", "REJOIN_TIME_S", "SetpointWindow", "SetpointBuffer", "SetpointBlend",
           "SetpointRefused", "ScreenedWindow", "Rejoin", "control_period_ns", "quintic_hermite", "window_violation"]

#: Rejoin: longest blend set by the velocity difference [s] (a large position offset takes longer).
REJOIN_TIME_S = 0.5
#: Rejoin: a position disagreement above this [m] (per axis, well above sensor noise) triggers it.
REJOIN_THRESHOLD_M = 1.0e-3
#: Rejoin: a velocity difference dv blends over at most this / |dv| [m] (an overshoot < ~20 % of it).
REJOIN_VELOCITY_BUDGET_M = 0.01
#: Rejoin: shortest blend [s].
REJOIN_MIN_TIME_S = 0.02
#: Rejoin: the position offset is blended out no faster than this peak speed [m/s] (sine_2's own speed).
REJOIN_SPEED_M_S = 0.05


def control_period_ns(control_hz: float) -> int:
    """Control period in whole nanoseconds; refuses rates that do not divide 1 s exactly."""
    period = 1e9 / control_hz
    if abs(period - round(period)) > 1e-6:
        raise ConfigError(f"rates.control_hz = {control_hz} Hz gives a period of {period} ns; the nodes need a "
                          "whole number of nanoseconds (e.g. 500, 1000, 2000 Hz)")
    return int(round(period))


class SetpointRefused(ValueError):
    """A setpoint window the controller must not follow (the reason is the message)."""


@dataclass(frozen=True)
class SetpointWindow:
    """A window of setpoints: ``q, qd, qdd`` (n, 3) [m, m/s, m/s^2] at strictly increasing ``times_ns`` [ns]."""

    times_ns: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray

    def __post_init__(self):
        times = np.asarray(self.times_ns, dtype=np.int64)
        n = times.shape[0] if times.ndim == 1 else -1
        if n < 1:
            raise ValueError("a setpoint window needs at least one sample")
        for name in ("q", "qd", "qdd"):
            array = np.asarray(getattr(self, name), dtype=float)
            if array.shape != (n, 3):
                raise ValueError(f"{name} must have shape ({n}, 3), got {array.shape}")
            object.__setattr__(self, name, array)
        if n > 1 and np.any(np.diff(times) <= 0):
            raise ValueError("sample times must be strictly increasing")
        object.__setattr__(self, "times_ns", times)

    @property
    def start_ns(self) -> int:
        return int(self.times_ns[0])

    @cached_property
    def lists(self) -> tuple[list, list, list, list]:
        """``(times_ns, q, qd, qdd)`` as Python lists, what a buffer merges (converted once)."""
        return self.times_ns.tolist(), self.q.tolist(), self.qd.tolist(), self.qdd.tolist()


def window_violation(kinematics, window: SetpointWindow) -> str | None:
    """Why ``window`` has a point outside the workspace of ``kinematics``, or None."""
    found = kinematics.first_violation(window.q)
    if found is None:
        return None
    k, reason = found
    return f"setpoint {k} of the window (t = {int(window.times_ns[k])} ns, q = {window.q[k].tolist()} m): {reason}"


@dataclass(frozen=True)
class ScreenedWindow:
    """A window whose workspace check is done, ready to merge; ``refusal`` is why it is refused, or None."""

    window: SetpointWindow
    refusal: str | None


def _hermite_weights(h: float, s: float) -> tuple:
    """Weights (3 rows of 6 floats) of ``[p0, p1, v0, v1, a0, a1]`` giving ``(q, qd, qdd)`` at ``s`` (scalar maths)."""
    s2 = s * s
    s3 = s2 * s
    s4 = s3 * s
    s5 = s4 * s
    h2 = h * h
    # Values of the six basis functions, then their first and second derivatives in s.
    p1 = 10.0 * s3 - 15.0 * s4 + 6.0 * s5
    v0 = s - 6.0 * s3 + 8.0 * s4 - 3.0 * s5
    v1 = -4.0 * s3 + 7.0 * s4 - 3.0 * s5
    a0 = 0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5
    a1 = 0.5 * s3 - s4 + 0.5 * s5
    dp1 = 30.0 * s2 - 60.0 * s3 + 30.0 * s4
    dv0 = 1.0 - 18.0 * s2 + 32.0 * s3 - 15.0 * s4
    dv1 = -12.0 * s2 + 28.0 * s3 - 15.0 * s4
    da0 = s - 4.5 * s2 + 6.0 * s3 - 2.5 * s4
    da1 = 1.5 * s2 - 4.0 * s3 + 2.5 * s4
    ddp1 = 60.0 * s - 180.0 * s2 + 120.0 * s3
    ddv0 = -36.0 * s + 96.0 * s2 - 60.0 * s3
    ddv1 = -24.0 * s + 84.0 * s2 - 60.0 * s3
    dda0 = 1.0 - 9.0 * s + 18.0 * s2 - 10.0 * s3
    dda1 = 3.0 * s - 12.0 * s2 + 10.0 * s3
    return (
        (1.0 - p1, p1, h * v0, h * v1, h2 * a0, h2 * a1),
        (-dp1 / h, dp1 / h, dv0, dv1, h * da0, h * da1),
        (-ddp1 / h2, ddp1 / h2, ddv0 / h, ddv1 / h, dda0, dda1),
    )


def quintic_hermite(h_s: float, s: float, p0, v0, a0, p1, v1, a1):
    """``(q, qd, qdd)`` at ``s = (t - t0) / h_s`` in [0, 1] of the quintic through both ends' ``p, v, a``."""
    q, qd, qdd = np.array(_hermite_weights(float(h_s), float(s))) @ np.array([p0, p1, v0, v1, a0, a1], dtype=float)
    return q, qd, qdd


class SetpointBuffer:
    """The setpoints received so far (Python lists), queried by tick time. A window supersedes the samples at and
    after its start; two samples more than ``max_gap_ns`` [ns] apart are not interpolated (not covered)."""

    def __init__(self, max_gap_ns: int):
        self.max_gap_ns = int(max_gap_ns)
        self._t, self._q, self._qd, self._qdd = [], [], [], []  # times [ns]; rows of 3 floats

    def __len__(self) -> int:
        return len(self._t)

    @property
    def end_ns(self) -> int | None:
        """Time of the last sample [ns], or None when empty."""
        return self._t[-1] if self._t else None

    def add(self, window: SetpointWindow) -> None:
        """Merge ``window``: it replaces the samples at and after its start."""
        keep = bisect.bisect_left(self._t, window.start_ns)
        for mine, theirs in zip((self._t, self._q, self._qd, self._qdd), window.lists):
            del mine[keep:]
            mine.extend(theirs)

    def prune(self, t_ns: int) -> None:
        """Drop samples no longer needed for ticks at or after ``t_ns``."""
        index = bisect.bisect_right(self._t, t_ns) - 1
        if index > 0:
            for rows in (self._t, self._q, self._qd, self._qdd):
                del rows[:index]

    def sample(self, t_ns: int):
        """Setpoint ``(q, qd, qdd)`` at ``t_ns`` as three arrays, or None if not covered."""
        found = self.sample_floats(t_ns)
        return None if found is None else tuple(np.array(rows) for rows in found)

    def sample_floats(self, t_ns: int):
        """:meth:`sample` as three lists of 3 floats (new lists), or None: the tick's query."""
        times = self._t
        i = bisect.bisect_right(times, t_ns) - 1
        if i < 0:
            return None
        if times[i] == t_ns:
            return self._q[i][:], self._qd[i][:], self._qdd[i][:]
        if i + 1 >= len(times) or times[i + 1] - times[i] > self.max_gap_ns:
            return None
        t0 = times[i]
        h_ns = self._t[i + 1] - t0
        weights = _hermite_weights(h_ns * 1e-9, (int(t_ns) - t0) / h_ns)  # rows q, qd, qdd; columns as `ends`
        ends = tuple(zip(self._q[i], self._q[i + 1], self._qd[i], self._qd[i + 1], self._qdd[i], self._qdd[i + 1]))
        return tuple([w0 * p0 + w1 * p1 + w2 * v0 + w3 * v1 + w4 * a0 + w5 * a1 for p0, p1, v0, v1, a0, a1 in ends]
                     for w0, w1, w2, w3, w4, w5 in weights)


class SetpointBlend:
    """An offset from a trajectory decaying to zero along a quintic: rejoining without a jump. The offset of
    ``start = (q, qd, qdd)`` [m, m/s, m/s^2] at ``t0_ns`` from ``target`` (the trajectory's setpoint then) decays
    over ``duration_s``: a velocity difference ``dv`` over ``velocity_budget_m / |dv|`` within
    ``[min_time_s, max_time_s]``, the position offset over at least ``15/8 |dq| / speed_limit_m_s`` [m/s, > 0]."""

    def __init__(self, t0_ns: int, start, target, max_time_s: float, min_time_s: float,
                 velocity_budget_m: float, speed_limit_m_s: float = np.inf):
        if not speed_limit_m_s > 0.0:  # also NaN
            raise ValueError(f"speed_limit_m_s must be > 0 [m/s], got {speed_limit_m_s!r}")
        self.t0_ns = int(t0_ns)
        self.dq = np.asarray(start[0], dtype=float) - target.q_m
        self.dqd = np.asarray(start[1], dtype=float) - target.qd_m_s
        self.dqdd = np.asarray(start[2], dtype=float) - target.qdd_m_s2
        dv = float(np.max(np.abs(self.dqd)))
        # [s]: the velocity and acceleration differences' decay; the whole blend, at least as long.
        self.velocity_duration_s = (max_time_s if dv == 0.0 else
                                    min(max_time_s, max(min_time_s, velocity_budget_m / dv)))
        by_offset = MIN_JERK_PEAK_SPEED * float(np.max(np.abs(self.dq))) / speed_limit_m_s
        self.duration_s = max(self.velocity_duration_s, by_offset)

    def finished(self, t_ns: int) -> bool:
        """True once the offset has decayed (from ``t0 + duration`` on)."""
        return (t_ns - self.t0_ns) * 1e-9 >= self.duration_s

    def apply(self, t_ns: int, target):
        """The trajectory's setpoint ``target`` at ``t_ns`` with the decaying offset added."""
        if self.finished(t_ns):
            return target
        elapsed_s = max((t_ns - self.t0_ns) * 1e-9, 0.0)
        zero = np.zeros(3)
        # The quintic is linear in its end data: the position offset over the whole blend, plus the
        # velocity and acceleration differences over their own (shorter or equal) time.
        oq, oqd, oqdd = quintic_hermite(self.duration_s, elapsed_s / self.duration_s,
                                        self.dq, zero, zero, zero, zero, zero)
        if elapsed_s < self.velocity_duration_s:
            vq, vqd, vqdd = quintic_hermite(self.velocity_duration_s, elapsed_s / self.velocity_duration_s,
                                            zero, self.dqd, self.dqdd, zero, zero, zero)
            oq, oqd, oqdd = oq + vq, oqd + vqd, oqdd + vqdd
        return Setpoint(target.q_m + oq, target.qd_m_s + oqd, target.qdd_m_s2 + oqdd)


class Rejoin:
    """When the setpoint rejoins the trajectory, and the blend that does it (the ``REJOIN_*`` rules): at a cold
    start away from it (from the robot's state), at a new window that does not continue the setpoints issued, and
    when they run out mid-motion (to rest, not counted). ``count``: rejoins; ``blend``: the one decaying, or None."""

    def __init__(self):
        self.count = 0
        self.blend: SetpointBlend | None = None
        self._pending = False  # a new window does not continue the setpoints issued so far
        self._was_holding = False  # the last tick held the end of the setpoints at rest

    def check_window(self, buffer: SetpointBuffer, window: SetpointWindow) -> None:
        """Before ``window`` is merged into ``buffer``: note whether it departs from what the buffer held."""
        before = buffer.sample_floats(window.start_ns)
        end = buffer.end_ns
        if before is None and end is not None and window.start_ns > end:
            before = buffer.sample_floats(end)  # after the buffer's end: its last point is held
        if before is not None:
            first = window.lists[1][0]
            if max(abs(first[k] - before[0][k]) for k in range(3)) > REJOIN_THRESHOLD_M:
                self._pending = True

    def _start(self, t_ns: int, start, target, count: bool) -> None:
        self.count += count
        self.blend = SetpointBlend(t_ns, start, target, REJOIN_TIME_S, REJOIN_MIN_TIME_S, REJOIN_VELOCITY_BUDGET_M,
                                   REJOIN_SPEED_M_S)

    def cold_start(self, t_ns: int, q, qd, desired, holding: bool, count: bool = True):
        """A cold start at the robot's ``q`` [m], ``qd`` [m/s]: the setpoint at ``t_ns`` [ns], blended if away;
        ``count`` False (after a braked tick): a blend the brake interrupted is not a new rejoin."""
        self._pending = False
        had_blend, self.blend = self.blend is not None, None
        if np.max(np.abs(np.asarray(q, dtype=float) - desired.q_m)) > REJOIN_THRESHOLD_M:
            self._start(t_ns, (q, qd, np.zeros(3)), desired, count=count or not had_blend)
        return self._apply(t_ns, desired, holding)

    def running(self, t_ns: int, desired, holding: bool, last):
        """A running tick's setpoint at ``t_ns`` [ns], blended from ``last`` (the setpoint issued last, or None)."""
        if last is not None and (self._pending or (holding and not self._was_holding)):
            # A new trajectory (counted), or the setpoints ran out mid-motion (a dead trajectory
            # node): come to rest along a blend, not with a step of the velocity (a force spike).
            self._start(t_ns, (last.q_m, last.qd_m_s, last.qdd_m_s2), desired, count=self._pending)
            self._pending = False
        elif self.blend is None:  # the common tick, without a call more
            self._was_holding = holding
            return desired
        return self._apply(t_ns, desired, holding)

    def _apply(self, t_ns: int, desired, holding: bool):
        self._was_holding = holding
        if self.blend is not None and self.blend.finished(t_ns):
            self.blend = None
        return desired if self.blend is None else self.blend.apply(t_ns, desired)
