"""Standard 25 x 305 mm pick-and-place cycle in the yz plane, YAML section ``trajectories.pick_and_place``."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.schema import ConfigError, Section, param
from pantograph_control.core.trajectories.base import (POINT_BOUNDS, REPETITIONS, TIME_BOUNDS, BackAndForthTrajectory,
                                                       blend_in_time, ramp_envelope)
from pantograph_control.core.trajectories.registry import register_trajectory

__all__ = ["PickAndPlaceSettings", "PickAndPlaceTrajectory"]


@dataclass(frozen=True)
class PickAndPlaceSettings(Section):
    """Standard pick-and-place cycle in the yz plane, section ``trajectories.pick_and_place``."""

    start_m: tuple[float, float, float] = param(
        (0.855, -0.0145, -0.1525), **POINT_BOUNDS, description="{owner}: end-effector pick point E (x, y, z).")
    lift_m: float = param(0.025, unit="m", gt=0.0, le=1.0, description="{owner}: height of the lift along +y.")
    stroke_m: float = param(0.305, unit="m", ge=-2.0, le=2.0, constraints="nonzero",
                            description="{owner}: signed horizontal travel along z.")
    duration_s: float = param(0.5, **TIME_BOUNDS, description="{owner}: duration of one stroke.")
    vertical_time_s: float = param(0.15, **TIME_BOUNDS, constraints="<= duration_s / 2",
                                   description="{owner}: duration of the quintic lift and of the lowering.")
    horizontal_start_s: float = param(
        0.05, unit="s", ge=0.0, le=3600.0, constraints="< duration_s / 2",
        description="{owner}: start of the quintic move across after the stroke start (overlap rounds the corners).")
    repetitions: int = param(1, **REPETITIONS)
    key: str = field(default="trajectories.pick_and_place", repr=False, compare=False)

    def __post_init__(self):
        super().__post_init__()
        k = self.key
        if self.stroke_m == 0.0:
            raise ConfigError(f"{k}.stroke_m must be nonzero, got {self.stroke_m!r}")
        duration, vertical, h_start = self.duration_s, self.vertical_time_s, self.horizontal_start_s
        if vertical > 0.5 * duration:
            raise ConfigError(f"{k}.vertical_time_s must be <= duration_s / 2 = {0.5 * duration} s, got {vertical}")
        if h_start >= 0.5 * duration:
            raise ConfigError(f"{k}.horizontal_start_s must be < duration_s / 2 = {0.5 * duration} s, got {h_start}")


@register_trajectory("pick_and_place", PickAndPlaceSettings)
class PickAndPlaceTrajectory(BackAndForthTrajectory):
    """Standard pick-and-place stroke in the yz plane with overlapping quintic blends, relative to the pick point:
    ``y(tau) = h [s(tau / T_v) - s((tau - T + T_v) / T_v)]`` (lift, hold, lower),
    ``z(tau) = L s((tau - t_h) / (T - 2 t_h))`` (across), ``h = lift_m``, ``L = stroke_m``,
    ``T_v = vertical_time_s``, ``t_h = horizontal_start_s``, ``s`` :func:`quintic_blend`; ``t_h < T_v`` overlaps
    them, rounding the corners."""

    def __init__(self, settings: PickAndPlaceSettings, kinematics: PantographKinematics, start_time_s=0.0,
                 name="pick_and_place"):
        self.settings = settings
        self._E0 = np.asarray(settings.start_m, dtype=float)
        super().__init__(name, kinematics, settings.duration_s, settings.repetitions, start_time_s, settings.key)

    def _stroke(self, tau):
        st = self.settings
        T, Tv, th = st.duration_s, st.vertical_time_s, st.horizontal_start_s
        lift = ramp_envelope(tau, T, Tv)
        across = blend_in_time(tau, th, T - 2.0 * th)
        zero = np.zeros(tau.size)
        E, Ed, Edd = (np.column_stack((zero, st.lift_m * y, st.stroke_m * z)) for y, z in zip(lift, across))
        return self._E0 + E, Ed, Edd
