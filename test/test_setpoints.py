"""The rejoin blend: starts exactly at the given state, ends exactly on the trajectory, smoothly."""

from __future__ import annotations

import numpy as np
import pytest

from pantograph_control.core.setpoints import SetpointBlend
from pantograph_control.core.trajectories import Setpoint

MS = 1_000_000  # ns


def _target(t_s: float) -> Setpoint:
    """A moving trajectory (slider space): a ramp with constant velocity."""
    v = np.array([0.01, -0.02, 0.005])
    return Setpoint(np.array([0.14, 0.0, 0.0]) + v * t_s, v, np.zeros(3))


def test_blend_starts_at_the_state_and_ends_on_the_trajectory():
    start = (np.array([0.141, 0.002, -0.001]), np.zeros(3), np.zeros(3))  # robot at rest, 1-2 mm off
    blend = SetpointBlend(0, start, _target(0.0), max_time_s=0.5, min_time_s=0.02, velocity_budget_m=0.01)
    first = blend.apply(0, _target(0.0))
    for got, want in zip((first.q_m, first.qd_m_s, first.qdd_m_s2), start):
        np.testing.assert_allclose(got, want, atol=1e-15)
    # Duration: the velocity difference 0.02 m/s gives 0.01 / 0.02 = 0.5 s (capped at max_time_s).
    assert blend.duration_s == 0.5
    end_ns = int(blend.duration_s * 1e9)
    assert blend.finished(end_ns) and not blend.finished(end_ns - MS)
    at_end = blend.apply(end_ns, _target(0.5))
    np.testing.assert_array_equal(at_end.q_m, _target(0.5).q_m)
    # Continuous: position and velocity change little per 1 ms tick, and the offset shrinks monotonically in norm.
    previous, offsets = first, []
    for k in range(1, 500):
        s = blend.apply(k * MS, _target(k * 1e-3))
        assert np.max(np.abs(s.q_m - previous.q_m)) < 1e-4 and np.max(np.abs(s.qd_m_s - previous.qd_m_s)) < 1e-3
        offsets.append(np.linalg.norm(s.q_m - _target(k * 1e-3).q_m))
        previous = s
    assert offsets[-1] < 1e-6 < offsets[0]


def test_blend_duration_shrinks_with_a_large_velocity_difference():
    start = (np.array([0.14, 0.0, 0.0]), np.array([0.5, 0.0, 0.0]), np.zeros(3))  # moving 0.5 m/s off
    blend = SetpointBlend(0, start, _target(0.0), max_time_s=0.5, min_time_s=0.02, velocity_budget_m=0.01)
    assert blend.duration_s == max(0.02, 0.01 / (0.5 - 0.01))


def test_a_large_offset_is_blended_out_no_faster_than_the_speed_limit():
    """57 mm off a slow trajectory: the velocity rule alone (0.01 m / 0.05 m/s = 0.2 s) would move the
    setpoint at 15/8 x 57 mm / 0.2 s = 0.53 m/s; with the limit the blend lasts 15/8 x 57 mm / 0.05 m/s
    and its offset's peak speed is the limit itself (a rest-to-rest quintic's peak, at mid-time)."""
    v = np.array([0.05, 0.0, 0.0])
    target = lambda t_s: Setpoint(np.array([0.14, 0.0, 0.0]) + v * t_s, v, np.zeros(3))  # noqa: E731
    start = (np.array([0.14, 0.057, 0.0]), v.copy(), np.zeros(3))  # same velocity: only the offset differs
    unlimited = SetpointBlend(0, start, target(0.0), max_time_s=0.5, min_time_s=0.02, velocity_budget_m=0.01)
    assert unlimited.duration_s == 0.5  # no velocity difference: max_time_s
    blend = SetpointBlend(0, start, target(0.0), max_time_s=0.5, min_time_s=0.02, velocity_budget_m=0.01,
                          speed_limit_m_s=0.05)
    assert blend.duration_s == 15.0 / 8.0 * 0.057 / 0.05  # 2.1 s
    for b, peak in ((unlimited, 15.0 / 8.0 * 0.057 / 0.5), (blend, 0.05)):
        n = int(b.duration_s * 1e3)
        offset_speed = [abs(b.apply(k * MS, target(k * 1e-3)).qd_m_s[1]) for k in range(n)]
        assert abs(max(offset_speed) - peak) < 1e-4 * peak, (max(offset_speed), peak)
        np.testing.assert_allclose(b.apply(n * MS + MS, target(n * 1e-3 + 1e-3)).q_m, target(n * 1e-3 + 1e-3).q_m)
    # A small offset keeps the velocity rule's duration (the limit only ever lengthens a blend).
    small = (np.array([0.14, 0.005, 0.0]), v.copy(), np.zeros(3))
    assert SetpointBlend(0, small, target(0.0), 0.5, 0.02, 0.01, speed_limit_m_s=0.05).duration_s == 0.5


def test_a_long_offset_blend_keeps_the_velocity_difference_on_its_own_short_blend():
    """57 mm off, the held setpoint at rest and the trajectory at 0.05 m/s along x: the offset takes 2.1 s
    (speed limit), but the 0.05 m/s velocity difference still decays over budget / |dv| = 0.2 s, so its
    overshoot along x stays the fraction of the budget a 0.2 s quintic gives (~2 mm), as without the limit."""
    v = np.array([0.05, 0.0, 0.0])
    target = lambda t_s: Setpoint(np.array([0.14, 0.0, 0.0]) + v * t_s, v, np.zeros(3))  # noqa: E731
    start = (np.array([0.14, 0.057, 0.0]), np.zeros(3), np.zeros(3))
    short = SetpointBlend(0, start, target(0.0), 0.5, 0.02, 0.01)
    blend = SetpointBlend(0, start, target(0.0), 0.5, 0.02, 0.01, speed_limit_m_s=0.05)
    assert short.duration_s == short.velocity_duration_s == blend.velocity_duration_s == 0.01 / 0.05
    assert blend.duration_s == 15.0 / 8.0 * 0.057 / 0.05
    n = int(blend.duration_s * 1e3) + 2
    x_offset = {b: [b.apply(k * MS, target(k * 1e-3)).q_m[0] - target(k * 1e-3).q_m[0] for k in range(n)]
                for b in (short, blend)}
    overshoot = max(np.abs(x_offset[blend]))
    assert overshoot == pytest.approx(max(np.abs(x_offset[short])), abs=1e-12) and overshoot < 2.5e-3, overshoot
    first = blend.apply(0, target(0.0))  # still starts exactly at the given state
    for got, want in zip((first.q_m, first.qd_m_s, first.qdd_m_s2), start):
        np.testing.assert_allclose(got, want, atol=1e-15)
    y_speed = [abs(blend.apply(k * MS, target(k * 1e-3)).qd_m_s[1]) for k in range(n)]
    assert max(y_speed) <= 0.05 * (1 + 1e-6)


def test_a_speed_limit_that_is_not_a_positive_number_is_refused():
    start = (np.array([0.14, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    for bad in (0.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="speed_limit_m_s must be > 0"):
            SetpointBlend(0, start, _target(0.0), 0.5, 0.02, 0.01, speed_limit_m_s=bad)


def test_the_ticks_float_query_equals_the_array_query_and_merges_converted_windows():
    from pantograph_control.core.setpoints import SetpointBuffer, SetpointWindow

    rng = np.random.default_rng(4)
    n, period = 12, 5_000_000
    window = SetpointWindow(np.arange(n) * period, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)),
                            rng.normal(size=(n, 3)))
    assert window.lists[1] == window.q.tolist() and window.lists[0] == window.times_ns.tolist()
    buffer = SetpointBuffer(max_gap_ns=2 * period)
    buffer.add(window)
    for t_ns in (0, period, 3 * period + 1_234_567, (n - 1) * period, n * period):
        floats, arrays = buffer.sample_floats(t_ns), buffer.sample(t_ns)
        if arrays is None:
            assert floats is None
            continue
        for got, expected in zip(floats, arrays):
            assert isinstance(got[0], float)
            np.testing.assert_array_equal(got, expected)
    exact = buffer.sample_floats(2 * period)
    exact[0][0] = 99.0  # the query hands out copies
    assert buffer.sample_floats(2 * period)[0][0] == window.q[2, 0]
