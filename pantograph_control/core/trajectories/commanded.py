"""The commanded trajectory (``trajectories.commanded``): holds its start point until a
:class:`~pantograph_control.core.commands.MotionCommander` replaces its plan (docs/ros_interface.md)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.motion_plan import Plan
from pantograph_control.core.schema import Section, param
from pantograph_control.core.trajectories.base import POINT_BOUNDS, Trajectory
from pantograph_control.core.trajectories.registry import register_trajectory

__all__ = ["CommandedSettings", "CommandedTrajectory"]


@dataclass(frozen=True)
class CommandedSettings(Section):
    """Section ``trajectories.commanded``: the end-effector point held until the first command."""

    start_m: tuple[float, float, float] = param(
        (0.855, -0.0145, 0.0), **POINT_BOUNDS,
        description="{owner}: end-effector point E (x, y, z) held at rest until the first command arrives.")
    key: str = field(default="trajectories.commanded", repr=False, compare=False)


@register_trajectory("commanded", CommandedSettings)
class CommandedTrajectory(Trajectory):
    """A trajectory whose slider-space :attr:`plan` is replaced at run time (``duration_s`` 0). Sampling evaluates
    the current plan, so a window built after a replacement holds the new motion."""

    fixed_motion = False  # never sampled into a table: each window evaluates the plan of its time

    def __init__(self, settings: CommandedSettings, kinematics: PantographKinematics, start_time_s=0.0,
                 name="commanded"):
        self.settings = settings
        self._E_hold = np.asarray(settings.start_m, dtype=float)
        super().__init__(name, kinematics, 0.0, start_time_s, settings.key)
        self.plan = Plan.hold(self._E_hold / self._magnification)

    def _motion(self, tau):
        n = np.asarray(tau).size
        return np.tile(self._E_hold, (n, 1)), np.zeros((n, 3)), np.zeros((n, 3))

    def sample_many(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`Trajectory.sample_many`, of the current plan."""
        return self.plan.sample_many(t)

    def sample_ee_many(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`Trajectory.sample_ee_many`, of the current plan."""
        return tuple(x * self._magnification for x in self.plan.sample_many(t))
