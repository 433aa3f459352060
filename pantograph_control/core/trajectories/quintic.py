"""Rest-to-rest quintic point-to-point move (paper eq. 46-47), YAML section ``trajectories.quintic``."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.schema import Section, param
from pantograph_control.core.trajectories.base import (POINT_BOUNDS, REPETITIONS, TIME_BOUNDS, BackAndForthTrajectory,
                                                       blend_in_time)
from pantograph_control.core.trajectories.registry import register_trajectory

__all__ = ["QuinticSettings", "QuinticTrajectory"]


@dataclass(frozen=True)
class QuinticSettings(Section):
    """Quintic point-to-point move (eq. 46-47), section ``trajectories.quintic``."""

    start_m: tuple[float, float, float] = param(
        (0.855, -0.0145, 0.0), **POINT_BOUNDS, description="{owner}: end-effector start point E (x, y, z).")
    goal_m: tuple[float, float, float] = param(
        (0.95, -0.11, 0.1), **POINT_BOUNDS, description="{owner}: end-effector goal point E (x, y, z).")
    duration_s: float = param(0.5, **TIME_BOUNDS, description="{owner}: duration of one stroke (eq. 46-47).")
    repetitions: int = param(1, **REPETITIONS)
    key: str = field(default="trajectories.quintic", repr=False, compare=False)


@register_trajectory("quintic", QuinticSettings)
class QuinticTrajectory(BackAndForthTrajectory):
    """Rest-to-rest quintic move between two end-effector points (eq. 46-47). ``E(tau) = E0 + (E1 - E0) s(tau / T)``
    with :func:`quintic_blend`: peak speed ``1.875 |E1 - E0| / T``."""

    def __init__(self, settings: QuinticSettings, kinematics: PantographKinematics, start_time_s=0.0, name="quintic"):
        self.settings = settings
        self._E0 = np.asarray(settings.start_m, dtype=float)
        self._delta = np.asarray(settings.goal_m, dtype=float) - self._E0
        super().__init__(name, kinematics, settings.duration_s, settings.repetitions, start_time_s, settings.key)

    def _stroke(self, tau):
        s, sd, sdd = blend_in_time(tau, 0.0, self.stroke_s)
        d = self._delta
        return self._E0 + s[:, None] * d, sd[:, None] * d, sdd[:, None] * d
