"""Piecewise-polynomial slider-space motion plans through waypoints, as joint_trajectory_controller interpolates:
quintic Hermite with positions, velocities and accelerations; cubic Hermite with positions and velocities; with
positions only the clamped cubic spline, its end segments quintics (from the start acceleration, to 0): C2."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MIN_JERK_PEAK_SPEED", "MIN_JERK_PEAK_ACCELERATION", "Plan", "quintic_coefficients", "cubic_coefficients",
           "clamped_spline_knots", "segments_through", "minimum_jerk_duration"]

#: Peak speed of the minimum-jerk (quintic) rest-to-rest law, in units of the mean speed [-].
MIN_JERK_PEAK_SPEED = 15.0 / 8.0
#: Peak acceleration of that law, in units of ``distance / duration^2`` [-].
MIN_JERK_PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)


def quintic_coefficients(q0, v0, a0, q1, v1, a1, h: float) -> np.ndarray:
    """Coefficients ``c[0..5]`` (6, n) of ``sum c_k tau^k``, ``tau`` in ``[0, h]`` [s]: the quintic through both
    end states."""
    q0, v0, a0, q1, v1, a1 = (np.asarray(x, dtype=float) for x in (q0, v0, a0, q1, v1, a1))
    dq = q1 - q0
    c3 = (20.0 * dq - (8.0 * v1 + 12.0 * v0) * h - (3.0 * a0 - a1) * h * h) / (2.0 * h**3)
    c4 = (-30.0 * dq + (14.0 * v1 + 16.0 * v0) * h + (3.0 * a0 - 2.0 * a1) * h * h) / (2.0 * h**4)
    c5 = (12.0 * dq - 6.0 * (v1 + v0) * h - (a0 - a1) * h * h) / (2.0 * h**5)
    return np.stack([q0, v0, 0.5 * a0, c3, c4, c5])


def cubic_coefficients(q0, v0, q1, v1, h: float) -> np.ndarray:
    """Coefficients (shape (6, n), the top two zero) of the cubic through both ends' positions and velocities."""
    q0, v0, q1, v1 = (np.asarray(x, dtype=float) for x in (q0, v0, q1, v1))
    dq = q1 - q0
    c2 = (3.0 * dq / h - 2.0 * v0 - v1) / h
    c3 = (-2.0 * dq / h + v0 + v1) / (h * h)
    zero = np.zeros_like(q0)
    return np.stack([q0, v0, c2, c3, zero, zero])


def clamped_spline_knots(t, q, v_start, v_end) -> tuple[np.ndarray, np.ndarray]:
    """Knot velocities and (continuous) accelerations (n + 1, d) of the clamped cubic spline through ``(t_i, q_i)``:
    ``t`` (n + 1,) strictly increasing [s], ``q`` (n + 1, d), ``v_start``, ``v_end`` (d,) the end velocities."""
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    n = t.size - 1
    h = np.diff(t)
    v = np.empty_like(q)
    v[0], v[-1] = v_start, v_end
    if n > 1:
        # Second-derivative continuity at inner knot i: h_i v_{i-1} + 2 (h_{i-1} + h_i) v_i + h_{i-1} v_{i+1} = rhs,
        # a diagonally dominant tridiagonal system, solved by the Thomas algorithm in O(n).
        slope = np.diff(q, axis=0) / h[:, None]
        rhs = 3.0 * (h[1:, None] * slope[:-1] + h[:-1, None] * slope[1:])
        rhs[0] -= h[1] * v[0]
        rhs[-1] -= h[n - 2] * v[-1]
        diagonal = 2.0 * (h[:-1] + h[1:])
        lower, upper = h[2:], h[:-2]  # row r: lower h_{r+1} (r >= 1), upper h_r (r <= n - 3)
        c = np.empty(n - 1)
        d = np.empty_like(rhs)
        c[0] = upper[0] / diagonal[0] if n > 2 else 0.0
        d[0] = rhs[0] / diagonal[0]
        for r in range(1, n - 1):
            pivot = diagonal[r] - lower[r - 1] * c[r - 1]
            c[r] = upper[r] / pivot if r < n - 2 else 0.0
            d[r] = (rhs[r] - lower[r - 1] * d[r - 1]) / pivot
        for r in range(n - 3, -1, -1):
            d[r] -= c[r] * d[r + 1]
        v[1:-1] = d
    a = np.empty_like(q)
    dq = np.diff(q, axis=0)
    a[:-1] = (6.0 * dq / h[:, None] - 4.0 * v[:-1] - 2.0 * v[1:]) / h[:, None]
    a[-1] = (-6.0 * dq[-1] / h[-1] + 2.0 * v[-2] + 4.0 * v[-1]) / h[-1]
    return v, a


def segments_through(t, q, v=None, a=None, start_velocity=None, start_acceleration=None) -> np.ndarray:
    """Segment coefficients (n, 6, d) through knots ``0..n``, knot 0 the start state. ``v``, ``a`` (n + 1, d), where
    given, pick the interpolation (module docstring). Positions only: the spline starts with ``start_velocity`` and
    ``start_acceleration`` (default zero) and ends at rest."""
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    h = np.diff(t)
    if v is not None and a is not None:
        return np.stack([quintic_coefficients(q[i], v[i], a[i], q[i + 1], v[i + 1], a[i + 1], h[i])
                         for i in range(h.size)])
    if v is not None:
        return np.stack([cubic_coefficients(q[i], v[i], q[i + 1], v[i + 1], h[i]) for i in range(h.size)])
    zero = np.zeros(q.shape[1])
    vk, ak = clamped_spline_knots(t, q, zero if start_velocity is None else start_velocity, zero)
    ak[0] = 0.0 if start_acceleration is None else start_acceleration
    ak[-1] = 0.0
    out = np.stack([cubic_coefficients(q[i], vk[i], q[i + 1], vk[i + 1], h[i]) for i in range(h.size)])
    for i in {0, h.size - 1}:
        out[i] = quintic_coefficients(q[i], vk[i], ak[i], q[i + 1], vk[i + 1], ak[i + 1], h[i])
    return out


def minimum_jerk_duration(distance_m: float, max_speed_m_s: float, max_acceleration_m_s2: float) -> float:
    """Shortest rest-to-rest minimum-jerk duration [s] over ``distance_m`` within both limits."""
    d = abs(float(distance_m))
    return max(MIN_JERK_PEAK_SPEED * d / max_speed_m_s,
               math.sqrt(MIN_JERK_PEAK_ACCELERATION * d / max_acceleration_m_s2))


class Plan:
    """A piecewise-polynomial motion (degree <= 5): segment ``i`` from ``starts[i]`` for ``durations[i]`` [s]
    (``coefficients`` (n, 6, d) in local time), holding its end at rest after it (before the first: its start);
    ``rest`` (d,) where a plan without segments rests."""

    def __init__(self, starts, durations, coefficients, rest):
        self.starts = np.asarray(starts, dtype=float).reshape(-1)
        self.durations = np.asarray(durations, dtype=float).reshape(-1)
        self._rest = np.asarray(rest, dtype=float).copy()
        self.coefficients = np.asarray(coefficients, dtype=float).reshape(self.starts.size, 6, self._rest.size)

    @classmethod
    def hold(cls, q) -> "Plan":
        """A plan at rest at ``q`` for ever."""
        q = np.asarray(q, dtype=float)
        return cls(np.zeros(0), np.zeros(0), np.zeros((0, 6, q.size)), q)

    @property
    def end_time_s(self) -> float:
        """When the last segment ends [s] (``-inf`` for a plan that only holds)."""
        return float(self.starts[-1] + self.durations[-1]) if self.starts.size else -math.inf

    @property
    def rest(self) -> np.ndarray:
        """The position the plan ends at rest at."""
        return self.sample_many([self.end_time_s])[0][0] if self.starts.size else self._rest.copy()

    def sample_many(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration, shape (m, d) each, at times ``t`` [s]."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        d = self._rest.size
        if not self.starts.size:
            return np.tile(self._rest, (t.size, 1)), np.zeros((t.size, d)), np.zeros((t.size, d))
        k = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, self.starts.size - 1)
        tau = np.clip(t - self.starts[k], 0.0, None)
        after = tau > self.durations[k]
        tau = np.minimum(tau, self.durations[k])[:, None]
        c = self.coefficients[k]
        q = c[:, 0] + tau * (c[:, 1] + tau * (c[:, 2] + tau * (c[:, 3] + tau * (c[:, 4] + tau * c[:, 5]))))
        qd = c[:, 1] + tau * (2.0 * c[:, 2] + tau * (3.0 * c[:, 3] + tau * (4.0 * c[:, 4] + tau * 5.0 * c[:, 5])))
        qdd = 2.0 * c[:, 2] + tau * (6.0 * c[:, 3] + tau * (12.0 * c[:, 4] + tau * 20.0 * c[:, 5]))
        qd[after] = 0.0
        qdd[after] = 0.0
        return q, qd, qdd

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, qd, qdd)`` at one time ``t`` [s], shape (d,) each."""
        q, qd, qdd = self.sample_many([t])
        return q[0], qd[0], qdd[0]

    def spliced(self, t_s: float, knots_t, coefficients, keep_s: float = 1.0) -> "Plan":
        """This plan until ``t_s``, then segments starting at ``knots_t[:-1]``; none: it holds its state at ``t_s``
        (at rest). Segments that ended ``keep_s`` [s] before ``t_s`` go (no window reaches back that far)."""
        knots_t = np.asarray(knots_t, dtype=float)
        ends = self.starts + self.durations
        keep = (self.starts < t_s) & (ends >= t_s - keep_s)
        starts = self.starts[keep]
        durations = np.minimum(self.durations[keep], t_s - starts)
        old = self.coefficients[keep]
        rest = self.state(t_s)[0]
        if coefficients is None or not len(coefficients):
            return Plan(starts, durations, old, rest) if starts.size else Plan.hold(rest)
        return Plan(np.concatenate([starts, knots_t[:-1]]), np.concatenate([durations, np.diff(knots_t)]),
                    np.concatenate([old, np.asarray(coefficients, dtype=float)]), rest)
