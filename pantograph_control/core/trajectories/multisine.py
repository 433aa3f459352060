"""Three sinusoids per axis under a quintic ramp envelope: ``sine_2``, ``sine_6``, ``sine_20``
(one class registered with the paper's three presets; docs/trajectories.md)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.schema import ConfigError, Section, param
from pantograph_control.core.trajectories.base import POINT_BOUNDS, TIME_BOUNDS, Trajectory, ramp_envelope
from pantograph_control.core.trajectories.registry import register_trajectory

__all__ = ["MultiSineSettings", "MultiSineTrajectory"]


@dataclass(frozen=True)
class MultiSineSettings(Section):
    """Three sinusoids per axis under a quintic ramp envelope; amplitudes per axis (ROS cannot nest lists)."""

    max_frequency_rad_s: float = param(
        20.0, unit="rad/s", gt=0.0, le=10000.0, description="{owner}: highest frequency omega of the three components.")
    frequency_ratios: tuple[float, float, float] = param(
        (1.0, 0.5, 0.25), unit="-", gt=0.0, le=1.0, constraints="the largest equal to 1",
        description="{owner}: component frequencies omega_k / omega.")
    center_m: tuple[float, float, float] = param(
        (0.855, -0.0145, 0.0), **POINT_BOUNDS,
        description="{owner}: end-effector center point E (x, y, z), start and end.")
    amplitude_x_m: tuple[float, float, float] = param(
        (0.03, 0.03, 0.02), unit="m", ge=-1.0, le=1.0,
        description="{owner}: end-effector x amplitudes of the three components.")
    amplitude_y_m: tuple[float, float, float] = param(
        (0.03, 0.03, 0.02), unit="m", ge=-1.0, le=1.0,
        description="{owner}: end-effector y amplitudes of the three components.")
    amplitude_z_m: tuple[float, float, float] = param(
        (0.04, 0.04, 0.03), unit="m", ge=-1.0, le=1.0,
        description="{owner}: end-effector z amplitudes of the three components.")
    ramp_s: float = param(
        0.25, **TIME_BOUNDS, description="{owner}: quintic envelope ramp, up at the start and down at the end.")
    duration_s: float = param(
        2.0, **TIME_BOUNDS, constraints=">= 2 ramp_s", description="{owner}: total duration including both ramps.")
    key: str = field(default="trajectories.sine", repr=False, compare=False)

    def __post_init__(self):
        super().__post_init__()
        k = self.key
        if max(self.frequency_ratios) != 1.0:
            raise ConfigError(f"{k}.frequency_ratios must lie in (0, 1] with the largest equal to 1.0 (so that "
                              f"max_frequency_rad_s is the highest frequency), got {list(self.frequency_ratios)}")
        ramp, duration = self.ramp_s, self.duration_s
        if duration < 2.0 * ramp:
            raise ConfigError(f"{k}.duration_s = {duration} s must be >= 2 * ramp_s = {2.0 * ramp} s "
                              "(one ramp up and one ramp down)")

    @property
    def frequencies_rad_s(self) -> np.ndarray:
        """The three component frequencies ``omega_k`` [rad/s]."""
        return self.max_frequency_rad_s * np.asarray(self.frequency_ratios)

    @property
    def amplitudes_m(self) -> np.ndarray:
        """Amplitude matrix ``A[i, k]`` [m]: axis ``i`` (x, y, z), component ``k``."""
        return np.array([self.amplitude_x_m, self.amplitude_y_m, self.amplitude_z_m])


class MultiSineTrajectory(Trajectory):
    """Three sinusoids per axis under a smooth ramp envelope. ``E(t) = c + w(t) S(t)``,
    ``S_i(t) = sum_k A_ik sin(omega_k t)``, with the envelope ``w(t) = s(t / T_r) - s((t - T + T_r) / T_r)``
    (:func:`ramp_envelope`): at rest at the center at both ends."""

    def __init__(self, settings: MultiSineSettings, kinematics: PantographKinematics, start_time_s=0.0, name="sine"):
        self.settings = settings
        self._center = np.asarray(settings.center_m, dtype=float)
        self._omega = settings.frequencies_rad_s
        self._A = settings.amplitudes_m  # (3 axes, 3 components)
        super().__init__(name, kinematics, settings.duration_s, start_time_s, settings.key)

    def _motion(self, tau):
        phase = np.outer(tau, self._omega)  # (n, k)
        sin, cos = np.sin(phase), np.cos(phase)
        S = sin @ self._A.T  # (n, axes)
        Sd = (cos * self._omega) @ self._A.T
        Sdd = -(sin * self._omega**2) @ self._A.T
        w, wd, wdd = (x[:, None] for x in ramp_envelope(tau, self.settings.duration_s, self.settings.ramp_s))
        E = self._center + w * S
        Ed = wd * S + w * Sd
        Edd = wdd * S + 2.0 * wd * Sd + w * Sdd
        return E, Ed, Edd


# The paper's presets: (name, highest frequency [rad/s], duration [s], ramp [s]).
for _name, _omega, _duration, _ramp in (("sine_2", 2.0, 4.5, 0.5), ("sine_6", 6.0, 3.0, 0.5),
                                        ("sine_20", 20.0, 2.0, 0.25)):
    register_trajectory(_name, MultiSineSettings, max_frequency_rad_s=_omega, duration_s=_duration,
                        ramp_s=_ramp)(MultiSineTrajectory)
