"""Time-stamped setpoint windows and their interpolation (no ROS imports).

The trajectory node streams *windows*: a few hundred slider-space setpoints
``(q, qd, qdd)`` on the control grid, a little ahead of time. The controller
keeps them in a :class:`SetpointBuffer` and asks it for the setpoint of each
tick's own time, so the desired state is never one sample late and the two
nodes' rates cannot alias.

Between two samples the buffer uses the quintic Hermite interpolant of the
samples' positions, velocities and accelerations (exact for polynomials up to
degree 5). A tick that falls on a sample time gets that sample unchanged, so in
lockstep at matching rates the setpoints are bit for bit those of the
in-process loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MAX_SETPOINT_SPACING_PERIODS", "SetpointWindow", "SetpointBuffer", "SetpointBlend", "quintic_hermite"]

#: Widest spacing of two window points the controller interpolates across [control periods]; a wider
#: hole (windows lost) is not covered. The trajectory node's real-time spacing is bounded by it.
MAX_SETPOINT_SPACING_PERIODS = 20


@dataclass(frozen=True)
class SetpointWindow:
    """A window of setpoints at strictly increasing times.

    Attributes
    ----------
    times_ns : numpy.ndarray of int64, shape (n,)
        Sample times [ns] on the node clock (ROS time).
    q, qd, qdd : numpy.ndarray, shape (n, 3)
        Slider positions [m], velocities [m/s], accelerations [m/s^2].
    """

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
        """Time of the first sample [ns]."""
        return int(self.times_ns[0])

    @property
    def end_ns(self) -> int:
        """Time of the last sample [ns]."""
        return int(self.times_ns[-1])


def quintic_hermite(h_s: float, s: float, p0, v0, a0, p1, v1, a1):
    """Quintic Hermite interpolation between two samples.

    Parameters
    ----------
    h_s : float
        Time between the samples [s], > 0.
    s : float
        Normalised time ``(t - t0) / h`` in [0, 1].
    p0, v0, a0, p1, v1, a1 : numpy.ndarray, shape (3,)
        Position [m], velocity [m/s] and acceleration [m/s^2] at both ends.

    Returns
    -------
    tuple of numpy.ndarray
        ``(q, qd, qdd)`` at ``s``; the interpolant matches all six end
        conditions, so any polynomial of degree <= 5 is reproduced exactly.
    """
    h = h_s
    h2 = h * h
    dp = p1 - p0
    c0 = p0
    c1 = h * v0
    c2 = 0.5 * h2 * a0
    c3 = 10.0 * dp - 6.0 * h * v0 - 4.0 * h * v1 - 1.5 * h2 * a0 + 0.5 * h2 * a1
    c4 = -15.0 * dp + 8.0 * h * v0 + 7.0 * h * v1 + 1.5 * h2 * a0 - h2 * a1
    c5 = 6.0 * dp - 3.0 * h * v0 - 3.0 * h * v1 - 0.5 * h2 * a0 + 0.5 * h2 * a1
    q = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
    dq_ds = c1 + s * (2.0 * c2 + s * (3.0 * c3 + s * (4.0 * c4 + s * 5.0 * c5)))
    d2q_ds2 = 2.0 * c2 + s * (6.0 * c3 + s * (12.0 * c4 + s * 20.0 * c5))
    return q, dq_ds / h, d2q_ds2 / h2


class SetpointBuffer:
    """The setpoints received so far, queried by tick time.

    A new window supersedes every buffered sample at or after its start, so a
    restarted or re-planned trajectory takes over cleanly.

    Parameters
    ----------
    max_gap_ns : int
        Two neighbouring samples further apart than this are not
        interpolated: the time between them counts as not covered.
    """

    def __init__(self, max_gap_ns: int):
        self.max_gap_ns = int(max_gap_ns)
        self.clear()

    def clear(self) -> None:
        """Forget every sample."""
        self._t = np.empty(0, dtype=np.int64)
        self._q = np.empty((0, 3))
        self._qd = np.empty((0, 3))
        self._qdd = np.empty((0, 3))

    def __len__(self) -> int:
        return int(self._t.shape[0])

    @property
    def end_ns(self) -> int | None:
        """Time of the last buffered sample [ns], or None when empty."""
        return int(self._t[-1]) if len(self) else None

    def add(self, window: SetpointWindow) -> None:
        """Merge ``window``: it replaces the samples at and after its start."""
        keep = self._t < window.start_ns
        self._t = np.concatenate([self._t[keep], window.times_ns])
        self._q = np.concatenate([self._q[keep], window.q])
        self._qd = np.concatenate([self._qd[keep], window.qd])
        self._qdd = np.concatenate([self._qdd[keep], window.qdd])

    def prune(self, t_ns: int) -> None:
        """Drop samples no longer needed for ticks at or after ``t_ns``."""
        index = int(np.searchsorted(self._t, t_ns, side="right")) - 1
        if index > 0:
            self._t = self._t[index:]
            self._q = self._q[index:]
            self._qd = self._qd[index:]
            self._qdd = self._qdd[index:]

    def covers(self, t_ns: int) -> bool:
        """True if :meth:`sample` has a setpoint for ``t_ns``."""
        return self._locate(t_ns) is not None

    def _locate(self, t_ns: int):
        n = len(self)
        index = int(np.searchsorted(self._t, t_ns, side="right")) - 1
        if index < 0:
            return None
        if self._t[index] == t_ns:
            return index, True
        if index + 1 >= n or self._t[index + 1] - self._t[index] > self.max_gap_ns:
            return None
        return index, False

    def sample(self, t_ns: int):
        """Setpoint ``(q, qd, qdd)`` at ``t_ns``, or None if not covered.

        A sample at exactly ``t_ns`` is returned unchanged (copies); between
        samples the quintic Hermite interpolant is used.
        """
        located = self._locate(t_ns)
        if located is None:
            return None
        i, exact = located
        if exact:
            return self._q[i].copy(), self._qd[i].copy(), self._qdd[i].copy()
        t0 = int(self._t[i])
        h_ns = int(self._t[i + 1]) - t0
        s = (int(t_ns) - t0) / h_ns
        return quintic_hermite(
            h_ns * 1e-9, s,
            self._q[i], self._qd[i], self._qdd[i],
            self._q[i + 1], self._qd[i + 1], self._qdd[i + 1],
        )


class SetpointBlend:
    """An offset from a trajectory that decays to zero along a quintic: rejoining without a jump.

    At ``t0_ns`` the blended setpoint equals ``start = (q, qd, qdd)`` (for example where the
    robot is, or the setpoint issued last); the offset from the trajectory's own setpoint then
    follows the quintic Hermite from ``start - target`` to zero in position, velocity and
    acceleration over ``duration_s``, after which the trajectory is followed unchanged.

    Parameters
    ----------
    t0_ns : int
        Start of the blend [ns].
    start : tuple of three arrays
        Position [m], velocity [m/s], acceleration [m/s^2] to start from.
    target : Setpoint
        The trajectory's setpoint at ``t0_ns``.
    max_time_s, min_time_s : float
        Bounds of the blend duration [s].
    velocity_budget_m : float
        The blend of a velocity difference ``dv`` lasts at most ``velocity_budget_m / |dv|``,
        so that its overshoot stays a fraction of that distance [m].
    """

    def __init__(self, t0_ns: int, start, target, max_time_s: float, min_time_s: float,
                 velocity_budget_m: float):
        self.t0_ns = int(t0_ns)
        self.dq = np.asarray(start[0], dtype=float) - target.q_m
        self.dqd = np.asarray(start[1], dtype=float) - target.qd_m_s
        self.dqdd = np.asarray(start[2], dtype=float) - target.qdd_m_s2
        dv = float(np.max(np.abs(self.dqd)))
        self.duration_s = max_time_s if dv == 0.0 else min(max_time_s, max(min_time_s, velocity_budget_m / dv))

    def finished(self, t_ns: int) -> bool:
        """True once the offset has decayed (from ``t0 + duration`` on)."""
        return (t_ns - self.t0_ns) * 1e-9 >= self.duration_s

    def apply(self, t_ns: int, target):
        """The trajectory's setpoint ``target`` at ``t_ns`` with the decaying offset added."""
        from pantograph_control.core.trajectories import Setpoint

        if self.finished(t_ns):
            return target
        s = max((t_ns - self.t0_ns) * 1e-9 / self.duration_s, 0.0)
        zero = np.zeros(3)
        oq, oqd, oqdd = quintic_hermite(self.duration_s, s, self.dq, self.dqd, self.dqdd, zero, zero, zero)
        return Setpoint(target.q_m + oq, target.qd_m_s + oqd, target.qdd_m_s2 + oqdd)
