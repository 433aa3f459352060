"""What the studies change about a closed-loop run: a loop delay, a payload change, a faster trajectory. Wrappers
around a plant or a trajectory for ``closed_loop.run_closed_loop``; other attributes are the wrapped one's."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from pantograph_control.core.trajectories import Setpoint

__all__ = ["DelayedPlant", "PayloadChange", "SpeedScaledTrajectory"]


class _Wrapper:
    """A plant wrapper: attributes it does not set are the wrapped ``plant``'s."""

    def __getattr__(self, name):
        if name == "plant":  # not set yet (copy, unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.plant, name)


def _delay_of(value) -> int:
    d = int(value)
    if d != value or d < 1 or isinstance(value, bool):
        raise ValueError(f"delay_periods must be an integer >= 1 (1 = lockstep), got {value!r}")
    return d


class DelayedPlant(_Wrapper):
    """A plant in a loop of delay ``d`` (or ``d(k)``) >= 1 [periods] from a state's stamp to the end of the period
    its force acts over (1: lockstep): step ``k`` applies the force of step ``k - (d - 1)`` (before it: the first)."""

    def __init__(self, plant, delay_periods: int | Callable[[int], int]):
        self.plant = plant
        self.delay_periods = delay_periods if callable(delay_periods) else _delay_of(delay_periods)
        self._forces: list = []

    def reset(self, q, qd=None) -> None:
        """Reset the plant and drop the forces in flight."""
        self._forces.clear()
        self.plant.reset(q, qd)

    def step(self, force) -> None:
        """Keep ``force`` [N]; step the plant with the one computed ``d - 1`` steps ago."""
        k = len(self._forces)
        self._forces.append(np.array(force, dtype=float))
        d = _delay_of(self.delay_periods(k)) if callable(self.delay_periods) else self.delay_periods
        self.plant.step(self._forces[max(0, k - (d - 1))])


class PayloadChange(_Wrapper):
    """A plant whose payload becomes ``payload_kg`` [kg] at the start of step ``at_step`` (``set_payload``)."""

    def __init__(self, plant, at_step: int, payload_kg: float):
        self.plant, self.at_step, self.payload_kg, self._steps = plant, int(at_step), float(payload_kg), 0

    def reset(self, q, qd=None) -> None:
        """Reset the plant and the step count."""
        self._steps = 0
        self.plant.reset(q, qd)

    def step(self, force=None) -> None:
        """One control period; the payload changes before step ``at_step``."""
        self._steps += 1
        if self._steps == self.at_step:
            self.plant.set_payload(self.payload_kg)
        self.plant.step(force)


class SpeedScaledTrajectory:
    """A trajectory run ``speed_scale`` (``s > 0``) times faster: the same path, ``q_s(t) = q(t0 + s (t - t0))``.
    ``qd_s = s qd``, ``qdd_s = s^2 qdd``; the path, and so ``base``'s workspace check, is unchanged."""

    def __init__(self, base, speed_scale: float):
        if not (isinstance(speed_scale, (int, float)) and math.isfinite(speed_scale) and speed_scale > 0):
            raise ValueError(f"speed_scale must be a finite number > 0, got {speed_scale!r}")
        self.base = base
        self.speed_scale = float(speed_scale)
        self.name, self.kinematics, self.start_time_s = base.name, base.kinematics, base.start_time_s
        self.duration_s = base.duration_s / self.speed_scale

    @property
    def end_time_s(self) -> float:
        """Time at which the scaled motion ends [s]."""
        return self.start_time_s + self.duration_s

    def sample_many(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Slider position [m], velocity [m/s], acceleration [m/s^2] at times ``t`` [s], shape (n, 3)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        s = self.speed_scale
        q, qd, qdd = self.base.sample_many(self.start_time_s + s * (t - self.start_time_s))
        return q, s * qd, (s * s) * qdd

    def sample(self, t: float) -> Setpoint:
        """Desired slider-space state at time ``t`` [s]."""
        return Setpoint(*(x[0] for x in self.sample_many([t])))
