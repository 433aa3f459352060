"""Which setpoint window the trajectory node publishes, and when (docs/ros_interface.md).

A window holds the points of grid points ``k`` (``t = k T``, stamped ``epoch + k T``) over ``trajectory.window_s``
ahead: every point in lockstep (a window at start-up and whenever ``/clock`` passes the middle of the last), every
``realtime_point_spacing_periods``-th in real time (one at ``publish_hz``, sliced from a :class:`GridTable`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pantograph_control.core.settings import Rates
from pantograph_control.core.setpoints import SetpointRefused, SetpointWindow, control_period_ns, window_violation

__all__ = ["GridTable", "TrajectoryConfig", "build_trajectory_config", "window_at", "SetpointStream"]

#: Longest motion sampled into a :class:`GridTable` [grid points] (9 floats each); a longer one is sampled per window.
MAX_TABLE_POINTS = 100_000


@dataclass(frozen=True)
class GridTable:
    """A trajectory sampled on the control grid over its motion: ``q, qd, qdd`` (n, 3) [m, m/s, m/s^2].

    Row ``i`` is grid point ``first_index + i``; the end rows are at rest, so a point outside the table has
    the nearest end row's setpoint. ``inside``: each row inside the workspace, or None unchecked.
    """

    first_index: int
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    inside: Any = None

    @classmethod
    def sample(cls, trajectory, control_hz: float, kinematics=None) -> "GridTable | None":
        """Sample ``trajectory`` at the windows' own times ``k * (1 / control_hz)``; None if its motion is too long."""
        period_s = 1.0 / control_hz
        first = int(np.floor(trajectory.start_time_s / period_s)) - 1  # strictly before the start
        last = int(np.ceil(trajectory.end_time_s / period_s)) + 1  # strictly after the end
        if last - first + 1 > MAX_TABLE_POINTS:
            return None
        k = np.arange(first, last + 1)
        q, qd, qdd = trajectory.sample_many(k * period_s)
        inside = None if kinematics is None else kinematics.inside_many(q)
        for array in (q, qd, qdd, inside):
            if array is not None:
                array.setflags(write=False)  # windows are views of the table
        return cls(first, q, qd, qdd, inside)

    def rows(self, first_index: int, count: int, spacing: int):
        """Rows of grid points ``first_index + spacing * j``, ``j < count``: a slice, or the nearest rows' indices."""
        start = first_index - self.first_index
        if start >= 0 and start + spacing * (count - 1) < len(self.q):
            return slice(start, start + spacing * (count - 1) + 1, spacing)
        return np.clip(start + spacing * np.arange(count), 0, len(self.q) - 1)


@dataclass(frozen=True)
class TrajectoryConfig:
    """The trajectory node's configuration: ``period_ns`` ``T`` [ns], real time's ``publish_hz`` [Hz] and
    ``start_delay_s`` [s], ``point_spacing`` (control periods between window points, 1 in lockstep), the
    ``kinematics`` that check every window, ``table``: the grid sampled in advance, or None."""

    trajectory: Any
    rates: Rates
    period_ns: int
    window_points: int
    publish_hz: float
    start_delay_s: float
    kinematics: Any = None
    point_spacing: int = 1
    table: Any = None


def build_trajectory_config(s) -> TrajectoryConfig:
    """The trajectory and the window layout of validated settings ``s``; ``ConfigError`` or ``WorkspaceError``
    with the core's reason."""
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.trajectories import make_trajectory

    kinematics = PantographKinematics(s.geometry)
    trajectory = make_trajectory(s.trajectory.name, s.trajectories, kinematics)
    period_ns = control_period_ns(s.rates.control_hz)
    spacing = 1 if s.clock_mode == "lockstep" else s.trajectory.realtime_point_spacing_periods
    intervals = int(round(s.trajectory.window_s * s.rates.control_hz / spacing))
    # Real time: windows sliced from the table (a motion replaced at run time is sampled per window).
    sliced = s.clock_mode != "lockstep" and trajectory.fixed_motion
    table = GridTable.sample(trajectory, s.rates.control_hz, kinematics) if sliced else None
    return TrajectoryConfig(trajectory, s.rates, period_ns, intervals + 1, s.trajectory.publish_hz,
                            s.trajectory.start_delay_s, kinematics, spacing, table)


def _table_rows(config: TrajectoryConfig, first_index: int):
    return config.table.rows(first_index, config.window_points, config.point_spacing)


def window_at(config: TrajectoryConfig, first_index: int, epoch_ns: int) -> SetpointWindow:
    """The window from grid point ``first_index``: the table's rows or ``sample_many``, the in-process loop's floats."""
    k = first_index + config.point_spacing * np.arange(config.window_points)
    if config.table is not None:
        rows = _table_rows(config, first_index)
        q, qd, qdd = config.table.q[rows], config.table.qd[rows], config.table.qdd[rows]
    else:
        q, qd, qdd = config.trajectory.sample_many(k * (1.0 / config.rates.control_hz))
    return SetpointWindow(epoch_ns + k * config.period_ns, q, qd, qdd)


class SetpointStream:
    """The trajectory node's epoch (``epoch_ns``, the stamp of ``t = 0`` [ns]: 0 in lockstep, None until
    :meth:`start` in real time) and window rules; counts ``windows`` and ``refused_windows`` (``last_refusal``)."""

    def __init__(self, config: TrajectoryConfig, lockstep: bool):
        self.config = config
        self.epoch_ns: int | None = 0 if lockstep else None
        self.windows = 0
        self.refused_windows = 0
        self.last_refusal = ""
        self._last_first_ns: int | None = None

    def reconfigure(self, config: TrajectoryConfig) -> None:
        """Use ``config`` (built in the parameter callback) from the next window on."""
        self.config = config

    def start(self, now_ns: int) -> None:
        """Real time, a controller subscribed at ``now_ns``: ``t = 0`` is ``start_delay_s`` later, on the grid."""
        delay_ns = int(round(self.config.start_delay_s * 1e9))
        self.epoch_ns = ((now_ns + delay_ns) // self.config.period_ns) * self.config.period_ns

    def realtime_index(self, now_ns: int) -> int:
        """First grid point of the window due at ``now_ns``: the one at or before now (the current tick is covered)."""
        return (now_ns - self.epoch_ns) // self.config.period_ns

    def lockstep_index(self, clock_ns: int) -> int | None:
        """First grid point of the window due at simulated time ``clock_ns``, or None (the last one still covers)."""
        half = (self.config.window_points - 1) * self.config.point_spacing * self.config.period_ns // 2
        if self._last_first_ns is None or clock_ns >= self._last_first_ns + half:
            return clock_ns // self.config.period_ns
        return None

    def window(self, first_index: int) -> SetpointWindow:
        """The window from grid point ``first_index``, counted; ``SetpointRefused`` (counted) if it leaves the
        workspace."""
        config = self.config
        window = window_at(config, first_index, self.epoch_ns)
        inside = None if config.table is None else config.table.inside
        cleared = inside is not None and inside[_table_rows(config, first_index)].all()
        if config.kinematics is not None and not cleared:  # the table's screen cleared it: the check would pass
            reason = window_violation(config.kinematics, window)
            if reason is not None:
                self.refused_windows += 1
                self.last_refusal = reason
                raise SetpointRefused(reason)
        self._last_first_ns = window.start_ns
        self.windows += 1
        return window

    def diagnostics(self) -> tuple[str, str, dict]:
        """``(level, message, values)`` of the stream for ``/diagnostics``."""
        traj = self.config.trajectory
        values = {"trajectory": traj.name, "windows": self.windows, "window_points": self.config.window_points,
                  "epoch_ns": "waiting for a subscriber" if self.epoch_ns is None else self.epoch_ns,
                  "refused_windows": self.refused_windows, "last_refusal": self.last_refusal}
        if self.refused_windows:
            return "ERROR", f"refusing windows: {self.last_refusal}", values
        return "OK", f"streaming {traj.name}", values
