"""Which setpoint window the trajectory node publishes, and when (no ROS imports).

Each window holds slider-space points on the control grid (``rates.control_hz``),
with positions, velocities and accelerations, covering ``trajectory.window_s``
ahead: every grid point in lockstep, every ``trajectory.realtime_point_spacing_periods``-th
in real time (the controller interpolates between them, exact to degree 5; a
window of 41 points instead of 201 is what keeps its publishing and parsing,
~1 ms each at 201 points, out of the 1 kHz loop's way). Grid point ``k`` is at the trajectory's global time ``t = k T``
(``T = 1/control_hz``), exactly the ``t_k`` of ``closed_loop.run_closed_loop``,
and is stamped ``epoch + k T``:

* real time: the epoch (``t = 0``) is fixed once a controller subscribes, at
  ``trajectory.start_delay_s`` later on a whole control period, so slow discovery
  cannot make a controller join a trajectory already moving; a window starting at
  the grid point at or before now is published at ``trajectory.publish_hz``;
* lockstep: the epoch is simulated time 0; a window is published at start-up and
  whenever ``/clock`` passes the middle of the previous one.

Before ``trajectories.start_time_s`` and after the motion the trajectory holds its
start and end point at rest, so the stream never ends. Every window is checked
against the workspace before it is handed out (:class:`SetpointStream.window`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from pantograph_control.core.config import Rates
from pantograph_control.core.control_loop import SetpointRefused, control_period_ns, window_violation
from pantograph_control.core.setpoints import SetpointWindow

__all__ = ["TrajectoryConfig", "build_trajectory_config", "window_at", "SetpointStream"]


@dataclass(frozen=True)
class TrajectoryConfig:
    """Validated configuration of the trajectory node.

    Attributes
    ----------
    trajectory : Trajectory
        The core trajectory (checked against the workspace when built).
    rates : Rates
    period_ns : int
        Control period ``T`` [ns].
    window_points : int
        Points per window [-].
    publish_hz : float
        Real time: windows per second [Hz].
    start_delay_s : float
        Real time: ``t = 0`` this long after a controller subscribed [s].
    kinematics : PantographKinematics, optional
        Workspace check of every window.
    point_spacing : int
        Control periods between two window points (1 in lockstep) [-].
    """

    trajectory: Any
    rates: Rates
    period_ns: int
    window_points: int
    publish_hz: float
    start_delay_s: float
    kinematics: Any = None
    point_spacing: int = 1


def build_trajectory_config(document: Mapping[str, Any]) -> TrajectoryConfig:
    """Build the trajectory (the core checks the workspace) and the window layout.

    Real time: a point every ``trajectory.realtime_point_spacing_periods`` control
    periods; lockstep (``clock_mode``): every period, the in-process loop's grid.

    Raises
    ------
    ConfigError, WorkspaceError
        With the core's reason.
    """
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.settings import Settings
    from pantograph_control.core.trajectories import make_trajectory

    s = Settings.from_document(document, source="trajectory_node parameters")
    kinematics = PantographKinematics(s.geometry)
    trajectory = make_trajectory(s.trajectory.name, s.trajectories, kinematics)
    period_ns = control_period_ns(s.rates.control_hz)
    spacing = 1 if s.clock_mode == "lockstep" else s.trajectory.realtime_point_spacing_periods
    intervals = int(round(s.trajectory.window_s * s.rates.control_hz / spacing))
    return TrajectoryConfig(trajectory, s.rates, period_ns, intervals + 1, s.trajectory.publish_hz,
                            s.trajectory.start_delay_s, kinematics, spacing)


def window_at(config: TrajectoryConfig, first_index: int, epoch_ns: int) -> SetpointWindow:
    """The window from grid point ``first_index`` (``t_k = k T``), a point every ``point_spacing`` ticks.

    Sampled with the core's vectorised ``sample_many`` at ``t_k = k * (1 / control_hz)``,
    the same floats as the in-process loop.
    """
    k = first_index + config.point_spacing * np.arange(config.window_points)
    t = k * (1.0 / config.rates.control_hz)
    q, qd, qdd = config.trajectory.sample_many(t)
    return SetpointWindow(epoch_ns + k * config.period_ns, q, qd, qdd)


class SetpointStream:
    """The trajectory node's epoch and window rules.

    Parameters
    ----------
    config : TrajectoryConfig
    lockstep : bool
        Epoch at simulated time 0 (lockstep) or fixed by :meth:`start` (real time).

    Attributes
    ----------
    epoch_ns : int or None
        Stamp of ``t = 0`` [ns]; None until a controller subscribed (real time).
    windows, refused_windows : int
        Windows handed out and refused (outside the workspace).
    last_refusal : str
        Reason of the last refusal.
    """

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
        """The window from grid point ``first_index``, counted as published.

        Raises
        ------
        SetpointRefused
            A point is outside the workspace (counted, with the reason); nothing is handed out.
        """
        window = window_at(self.config, first_index, self.epoch_ns)
        if self.config.kinematics is not None:
            reason = window_violation(self.config.kinematics, window)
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
