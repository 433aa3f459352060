"""The trajectory node's window and epoch rules without ROS (core/setpoint_stream.py)."""

from __future__ import annotations

import numpy as np
import pytest

from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.setpoint_stream import SetpointStream, TrajectoryConfig, build_trajectory_config
from pantograph_control.core.setpoints import SetpointRefused
from pantograph_control.core.settings import Settings
from pantograph_control.nodes.parameters import load_defaults

MS = 1_000_000  # ns


def _config(clock_mode_lockstep: bool = False, **trajectory) -> TrajectoryConfig:
    document = load_defaults()
    document["trajectory"] = dict(document.get("trajectory", {}), **{"name": "sine_20", **trajectory})
    document["clock_mode"] = "lockstep" if clock_mode_lockstep else "realtime"
    return build_trajectory_config(Settings.from_document(document))


def _geometry():
    from pantograph_control.core.schema import mapping_to_dataclass
    from pantograph_control.core.settings import Geometry

    return mapping_to_dataclass(Geometry, load_defaults().get("geometry", {}), "geometry")


def test_realtime_epoch_is_start_delay_after_the_subscription_on_a_whole_period():
    config = _config(start_delay_s=1.0)
    stream = SetpointStream(config, lockstep=False)
    assert stream.epoch_ns is None
    now = 1_234_567_890_123  # ns, not on the grid
    stream.start(now)
    assert stream.epoch_ns % config.period_ns == 0
    assert now + 1_000_000_000 - config.period_ns < stream.epoch_ns <= now + 1_000_000_000
    # The window due now starts at the grid point at or before now: the current tick is covered.
    first = stream.realtime_index(now)
    window = stream.window(first)
    assert window.start_ns <= now < window.start_ns + config.period_ns
    assert window.times_ns.shape == (config.window_points,)
    # Real time: a point every realtime_point_spacing_periods ticks, over window_s.
    from pantograph_control.core.settings import Settings

    assert config.point_spacing == Settings.from_document({}).trajectory.realtime_point_spacing_periods > 1
    np.testing.assert_array_equal(np.diff(window.times_ns), config.point_spacing * config.period_ns)
    assert window.times_ns[-1] - window.start_ns == round(0.2 * 1e9)
    # Before t = 0 the trajectory holds its start point at rest.
    np.testing.assert_array_equal(window.qd, 0.0)
    assert stream.windows == 1


@pytest.mark.parametrize("name", ["sine_20", "sine_6", "quintic", "pick_and_place"])
def test_realtime_points_interpolated_at_every_tick_equal_the_trajectory_to_a_nanometre(name):
    """The controller's quintic Hermite between real-time points reproduces each tick's setpoint."""
    from pantograph_control.core.setpoints import MAX_SETPOINT_SPACING_PERIODS, SetpointBuffer

    config = _config(name=name)
    stream = SetpointStream(config, lockstep=False)
    stream.start(0)
    buffer = SetpointBuffer(max_gap_ns=MAX_SETPOINT_SPACING_PERIODS * config.period_ns)
    motion_s = config.trajectory.start_time_s + config.trajectory.duration_s
    for first in range(0, int(motion_s * config.rates.control_hz), 50):
        buffer.add(stream.window(first))
    ticks = np.arange(int(motion_s * config.rates.control_hz))
    q, qd, qdd = config.trajectory.sample_many(ticks * (1.0 / config.rates.control_hz))
    got = np.array([buffer.sample(stream.epoch_ns + int(k) * config.period_ns) for k in ticks])
    assert np.max(np.abs(got[:, 0] - q)) < 1e-9  # m
    assert np.max(np.abs(got[:, 1] - qd)) < 1e-6  # m/s
    assert np.max(np.abs(got[:, 2] - qdd)) < 1e-3  # m/s^2


def test_lockstep_window_at_start_and_whenever_the_clock_passes_the_middle_of_the_last():
    config = _config(clock_mode_lockstep=True)
    stream = SetpointStream(config, lockstep=True)
    assert stream.epoch_ns == 0 and stream.lockstep_index(0) == 0
    stream.window(0)
    half = (config.window_points - 1) * config.period_ns // 2
    assert stream.lockstep_index(half - 1) is None
    assert stream.lockstep_index(half) == half // config.period_ns
    window = stream.window(stream.lockstep_index(half))
    assert window.start_ns == half
    # Grid point k is at t_k = k T of the in-process loop: the same floats as sampling it directly.
    q, _, _ = config.trajectory.sample_many(np.arange(window.times_ns.shape[0]) * (1.0 / config.rates.control_hz)
                                            + half * 1e-9)
    np.testing.assert_allclose(window.q, q, rtol=0, atol=1e-15)


def test_window_outside_the_workspace_is_refused_with_its_reason_and_counted():
    good = _config()

    class PastTheSingularity:
        """A faulty trajectory: one point stretches the arms past |AB| = 0.95 * 2a."""

        name = "faulty"

        def sample_many(self, t):
            q = np.tile([0.1487, 0.0031, 0.0], (len(t), 1))
            q[len(t) // 2] = [0.195, 0.0031, 0.0]
            return q, np.zeros_like(q), np.zeros_like(q)

    config = TrajectoryConfig(PastTheSingularity(), good.rates, good.period_ns, good.window_points,
                              good.publish_hz, good.start_delay_s, PantographKinematics(_geometry()))
    stream = SetpointStream(config, lockstep=True)
    with pytest.raises(SetpointRefused, match="stretched-singularity"):
        stream.window(0)
    assert (stream.windows, stream.refused_windows) == (0, 1)
    level, message, values = stream.diagnostics()
    assert level == "ERROR" and "stretched-singularity" in message and values["refused_windows"] == 1


def test_window_must_outlast_two_publishing_periods():
    from pantograph_control.core.schema import ConfigError

    with pytest.raises(ConfigError, match="two publishing periods"):
        _config(window_s=0.1, publish_hz=20.0)


@pytest.mark.parametrize("name", ["sine_2", "sine_20", "quintic", "pick_and_place"])
@pytest.mark.parametrize("lockstep", [True, False])
def test_windows_sliced_from_the_grid_table_equal_the_sampled_ones(name, lockstep):
    import dataclasses

    from pantograph_control.core.setpoint_stream import GridTable, window_at

    sampled = _config(clock_mode_lockstep=lockstep, name=name)
    assert (sampled.table is None) == lockstep  # real time slices its windows from the table
    config = dataclasses.replace(sampled, table=GridTable.sample(sampled.trajectory, sampled.rates.control_hz,
                                                                 sampled.kinematics))
    sampled = dataclasses.replace(sampled, table=None)
    rows = len(config.table.q)
    # Before the motion, across its start and end, and long after it (held at rest).
    for first in (-5000, -7, 0, 3, rows // 2, rows - 12, rows + 40, 10 * rows):
        a, b = window_at(config, first, 123 * MS), window_at(sampled, first, 123 * MS)
        np.testing.assert_array_equal(a.times_ns, b.times_ns)
        for field in ("q", "qd", "qdd"):
            if lockstep:  # the windows of the in-process loop's grid: bit for bit
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=f"{first} {field}")
            else:
                np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=1e-14, atol=1e-15)


def test_the_tables_screen_refuses_exactly_the_windows_the_full_check_refuses():
    import dataclasses

    from pantograph_control.core.setpoints import window_violation
    from pantograph_control.core.setpoint_stream import GridTable, window_at

    good = _config()

    class OnePointPastTheSingularity:
        """A faulty motion over [0, 0.1] s: grid point 50 stretches the arms past |AB| = 0.95 * 2a."""

        name, start_time_s, end_time_s = "faulty", 0.0, 0.1

        def sample_many(self, t):
            q = np.tile([0.1487, 0.0031, 0.0], (len(t), 1))
            q[np.round(np.asarray(t) * 1000.0) == 50] = [0.195, 0.0031, 0.0]
            return q, np.zeros_like(q), np.zeros_like(q)

    kinematics = PantographKinematics(_geometry())
    trajectory = OnePointPastTheSingularity()
    table = GridTable.sample(trajectory, good.rates.control_hz, kinematics)
    assert table.inside.sum() == len(table.inside) - 1
    config = dataclasses.replace(good, trajectory=trajectory, kinematics=kinematics, table=table)
    refused = 0
    for first in range(-int(config.window_points * config.point_spacing) - 2, 60):
        full = window_violation(kinematics, window_at(dataclasses.replace(config, table=None), first, 0))
        stream = SetpointStream(config, lockstep=False)
        stream.epoch_ns = 0
        try:
            stream.window(first)
            screened = None
        except SetpointRefused as exc:
            screened = str(exc)
        assert screened == full, first
        refused += full is not None
    assert refused > 0  # the windows whose points (every point_spacing-th) hit grid point 50


def test_a_commanded_motion_is_never_sliced_from_a_table_so_a_new_plan_reaches_the_windows():
    from pantograph_control.core.motion_plan import Plan
    from pantograph_control.core.setpoint_stream import window_at

    config = _config(name="commanded")  # real time
    assert config.table is None
    held = window_at(config, 1000, 0)
    start = held.q[0]
    trajectory = config.trajectory
    trajectory.plan = Plan.hold(start + np.array([0.0, 0.005, 0.0]))
    moved = window_at(config, 1000, 0)
    np.testing.assert_allclose(moved.q - held.q, np.tile([0.0, 0.005, 0.0], (len(held.q), 1)), atol=1e-12)
