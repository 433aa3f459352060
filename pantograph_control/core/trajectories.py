"""Reference trajectories of the paper's simulation study (section 7).

Every trajectory is defined in end-effector space ``E = (qx, qy, qz)`` [m]
with exact, analytic velocity and acceleration (no finite differences), and
mapped to slider space ``q = p = (xa, ya, za)`` [m] through the decoupled
linear kinematics of eq. (9)-(10), ``p = E / (1 + b/a, -b/a, -b/a)``.
Because that map is linear and constant, velocities and accelerations map
with the same factors.

The five trajectories (names accepted by :func:`make_trajectory`):

``quintic``
    Rest-to-rest point-to-point move in 0.5 s with the quintic polynomial of
    eq. (46), whose jerk (eq. 47) is continuous inside the move.
``sine_2``, ``sine_6``, ``sine_20``
    Per axis, a sum of three sinusoids whose highest frequency is 2, 6 or
    20 rad/s, multiplied by a smooth quintic ramp envelope so that the motion
    starts and ends at rest with zero acceleration.
``pick_and_place``
    The standard 25 x 305 mm cycle in the yz plane in 0.5 s: 25 mm up
    (+y), 305 mm across (+z), 25 mm down, with overlapping quintic blends.

Time convention: ``sample(t)`` takes the global time ``t`` [s]. The motion
runs over ``[start_time_s, start_time_s + duration_s]``; before it the start
point is held at rest, after it the end point is held at rest. All five
trajectories are rest-to-rest, so holding is twice continuously
differentiable. ``repetitions`` strokes of the point-to-point trajectories
run back and forth (odd strokes go forward, even strokes retrace the path).

Every trajectory is checked against the workspace at construction (sampled
every millisecond) and refused with a :class:`~pantograph_control.core.kinematics.WorkspaceError`
naming the first time and the limit crossed.

See ``docs/trajectories.md`` for the chosen points, amplitudes and shapes.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, Mapping

import numpy as np

from pantograph_control.core.config import (
    ConfigError,
    require_positive,
)
from pantograph_control.core.kinematics import PantographKinematics, WorkspaceError
from pantograph_control.core.schema import check_fields, param, section

__all__ = [
    "Setpoint",
    "EndEffectorSetpoint",
    "QuinticSettings",
    "MultiSineSettings",
    "PickAndPlaceSettings",
    "TrajectorySettings",
    "Trajectory",
    "QuinticTrajectory",
    "MultiSineTrajectory",
    "PickAndPlaceTrajectory",
    "TRAJECTORY_NAMES",
    "make_trajectory",
    "quintic_blend",
]

#: Sampling step of the construction-time workspace check [s].
WORKSPACE_CHECK_STEP_S = 1e-3


# ------------------------------------------------------------------ setpoints
def _frozen_vector3(value, name: str) -> np.ndarray:
    vector = np.array(value, dtype=float)  # a copy, so the caller cannot mutate it afterwards
    if vector.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {vector.shape}")
    vector.setflags(write=False)
    return vector


@dataclass(frozen=True, eq=False)
class Setpoint:
    """Desired slider-space state at one instant.

    Attributes
    ----------
    q_m : numpy.ndarray, shape (3,)
        Slider positions ``(xa, ya, za)`` [m].
    qd_m_s : numpy.ndarray, shape (3,)
        Slider velocities [m/s].
    qdd_m_s2 : numpy.ndarray, shape (3,)
        Slider accelerations [m/s^2].

    The arrays are read-only copies.
    """

    q_m: np.ndarray
    qd_m_s: np.ndarray
    qdd_m_s2: np.ndarray

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, _frozen_vector3(getattr(self, f.name), f.name))


@dataclass(frozen=True, eq=False)
class EndEffectorSetpoint:
    """Desired end-effector state at one instant.

    Attributes
    ----------
    E_m : numpy.ndarray, shape (3,)
        End-effector position ``(qx, qy, qz)`` [m].
    Ed_m_s : numpy.ndarray, shape (3,)
        End-effector velocity [m/s].
    Edd_m_s2 : numpy.ndarray, shape (3,)
        End-effector acceleration [m/s^2].
    """

    E_m: np.ndarray
    Ed_m_s: np.ndarray
    Edd_m_s2: np.ndarray

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, _frozen_vector3(getattr(self, f.name), f.name))


# ------------------------------------------------------------- time laws
def quintic_blend(u):
    """Quintic rest-to-rest time law ``s(u) = 10u^3 - 15u^4 + 6u^5`` and its derivatives.

    This is eq. (46) with its six coefficients fixed by ``s(0) = 0``,
    ``s(1) = 1`` and zero first and second derivatives at both ends; its
    third derivative (eq. 47) is the quadratic ``60 - 360u + 360u^2``.

    Parameters
    ----------
    u : float or numpy.ndarray
        Normalised time [-]; values outside ``[0, 1]`` are clipped, so the
        law holds 0 before and 1 after the blend (at rest).

    Returns
    -------
    s, ds_du, d2s_du2 : numpy.ndarray
        Position [-] and its first and second derivatives with respect to
        ``u``. Divide by the blend time ``T`` (``T^2``) for time derivatives.
    """
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    u2 = u * u
    s = u2 * u * (10.0 + u * (-15.0 + 6.0 * u))
    ds = 30.0 * u2 * (1.0 - u) ** 2
    d2s = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return s, ds, d2s


def _blend_in_time(t, t0: float, T: float):
    """Quintic blend from 0 to 1 over ``[t0, t0 + T]`` with time derivatives [1, 1/s, 1/s^2]."""
    s, ds, d2s = quintic_blend((np.asarray(t, dtype=float) - t0) / T)
    return s, ds / T, d2s / (T * T)


# ------------------------------------------------------------------ settings
def _build_section(default, mapping: Mapping | None, key: str):
    """Dataclass ``default`` with the entries of ``mapping`` replaced; unknown keys are an error.

    Missing keys keep the values of ``default`` (the preset of that named
    trajectory), and ``key`` (the dotted YAML path) is used in error messages.
    """
    if mapping is None:
        mapping = {}
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"section '{key}' must be a mapping, got {type(mapping).__name__}")
    known = {f.name for f in fields(default) if f.name != "key"}
    unknown = sorted(set(mapping) - known)
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in section '{key}'; expected some of {sorted(known)}")
    return replace(default, key=key, **dict(mapping))


#: Bounds shared by the trajectory keys: end-effector points [m], times [s], strokes [-].
_POINT = dict(unit="m", ge=-2.0, le=2.0)
_TIME = dict(unit="s", gt=0.0, le=3600.0)
_REPETITIONS = dict(unit="-", ge=1, le=1000000,
                    description="{owner}: number of strokes; they alternate forward and back (even strokes "
                                "retrace the path to the start).")


@dataclass(frozen=True)
class QuinticSettings:
    """Quintic point-to-point move (eq. 46-47), section ``trajectories.quintic``.

    Attributes
    ----------
    start_m, goal_m : tuple of 3 float
        End-effector start and goal points (x, y, z) [m].
    duration_s : float
        Duration of one stroke [s] (the paper: 0.5 s).
    repetitions : int
        Number of strokes; they alternate start->goal, goal->start, ...
    """

    start_m: tuple[float, float, float] = param(
        (0.855, -0.0145, 0.0), **_POINT, description="{owner}: end-effector start point E (x, y, z)."
    )
    goal_m: tuple[float, float, float] = param(
        (0.95, -0.11, 0.1), **_POINT, description="{owner}: end-effector goal point E (x, y, z)."
    )
    duration_s: float = param(0.5, **_TIME, description="{owner}: duration of one stroke (eq. 46-47).")
    repetitions: int = param(1, **_REPETITIONS)
    key: str = field(default="trajectories.quintic", repr=False, compare=False)

    def __post_init__(self):
        check_fields(self, self.key)


@dataclass(frozen=True)
class MultiSineSettings:
    """Sum of three sinusoids per axis under a quintic ramp envelope.

    Per axis ``i``: ``E_i(t) = c_i + w(t) * sum_k A_ik sin(omega_k t)`` with
    ``omega_k = max_frequency_rad_s * frequency_ratios[k]``.

    Attributes
    ----------
    max_frequency_rad_s : float
        Highest frequency of the three components [rad/s] (2, 6 or 20).
    frequency_ratios : tuple of 3 float
        ``omega_k / omega_max`` [-]; all in ``(0, 1]`` and the largest exactly 1.
    center_m : tuple of 3 float
        End-effector center point (x, y, z) [m]; start and end point.
    amplitude_x_m, amplitude_y_m, amplitude_z_m : tuple of 3 float
        End-effector amplitudes of the three components on each axis [m]
        (flat per-axis lists, as ROS parameters cannot nest lists).
    ramp_s : float
        Duration of the quintic envelope ramps up (at the start) and down
        (at the end) [s].
    duration_s : float
        Total duration including both ramps [s]; at least ``2 * ramp_s``.
    """

    max_frequency_rad_s: float = param(
        20.0, unit="rad/s", gt=0.0, le=10000.0, description="{owner}: highest frequency omega of the three components."
    )
    frequency_ratios: tuple[float, float, float] = param(
        (1.0, 0.5, 0.25), unit="-", gt=0.0, le=1.0, constraints="the largest equal to 1",
        description="{owner}: component frequencies omega_k / omega.",
    )
    center_m: tuple[float, float, float] = param(
        (0.855, -0.0145, 0.0), **_POINT, description="{owner}: end-effector center point E (x, y, z), start and end."
    )
    amplitude_x_m: tuple[float, float, float] = param(
        (0.03, 0.03, 0.02), unit="m", ge=-1.0, le=1.0,
        description="{owner}: end-effector x amplitudes of the three components.",
    )
    amplitude_y_m: tuple[float, float, float] = param(
        (0.03, 0.03, 0.02), unit="m", ge=-1.0, le=1.0,
        description="{owner}: end-effector y amplitudes of the three components.",
    )
    amplitude_z_m: tuple[float, float, float] = param(
        (0.04, 0.04, 0.03), unit="m", ge=-1.0, le=1.0,
        description="{owner}: end-effector z amplitudes of the three components.",
    )
    ramp_s: float = param(
        0.25, **_TIME, description="{owner}: quintic envelope ramp, up at the start and down at the end."
    )
    duration_s: float = param(
        2.0, **_TIME, constraints=">= 2 ramp_s", description="{owner}: total duration including both ramps."
    )
    key: str = field(default="trajectories.sine", repr=False, compare=False)

    def __post_init__(self):
        check_fields(self, self.key)
        k = self.key
        if max(self.frequency_ratios) != 1.0:
            raise ConfigError(
                f"{k}.frequency_ratios must lie in (0, 1] with the largest equal to 1.0 (so that "
                f"max_frequency_rad_s is the highest frequency), got {list(self.frequency_ratios)}"
            )
        ramp, duration = self.ramp_s, self.duration_s
        if duration < 2.0 * ramp:
            raise ConfigError(
                f"{k}.duration_s = {duration} s must be >= 2 * ramp_s = {2.0 * ramp} s "
                "(one ramp up and one ramp down)"
            )

    @property
    def frequencies_rad_s(self) -> np.ndarray:
        """The three component frequencies ``omega_k`` [rad/s]."""
        return self.max_frequency_rad_s * np.asarray(self.frequency_ratios)

    @property
    def amplitudes_m(self) -> np.ndarray:
        """Amplitude matrix ``A[i, k]`` [m]: axis ``i`` (x, y, z), component ``k``."""
        return np.array([self.amplitude_x_m, self.amplitude_y_m, self.amplitude_z_m])


@dataclass(frozen=True)
class PickAndPlaceSettings:
    """Standard pick-and-place cycle in the yz plane, section ``trajectories.pick_and_place``.

    One stroke: lift ``lift_m`` along +y, move ``stroke_m`` along z, lower
    ``lift_m`` back, in ``duration_s``. The lift is a quintic blend over
    ``[0, vertical_time_s]``, the lowering one over
    ``[duration_s - vertical_time_s, duration_s]``, and the horizontal move
    a quintic blend over ``[horizontal_start_s, duration_s - horizontal_start_s]``.
    With ``horizontal_start_s < vertical_time_s`` they overlap, which rounds
    the two corners.

    Attributes
    ----------
    start_m : tuple of 3 float
        End-effector pick point (x, y, z) [m].
    lift_m : float
        Height of the lift along +y [m] (standard cycle: 0.025).
    stroke_m : float
        Signed horizontal travel along z [m] (standard cycle: 0.305).
    duration_s : float
        Duration of one stroke [s] (the paper: 0.5).
    vertical_time_s : float
        Duration of the lift and of the lowering [s], <= duration_s / 2.
    horizontal_start_s : float
        Time after the stroke start at which the horizontal move begins [s],
        in ``[0, duration_s / 2)``.
    repetitions : int
        Number of strokes; even strokes retrace the path back to the start.
    """

    start_m: tuple[float, float, float] = param(
        (0.855, -0.0145, -0.1525), **_POINT, description="{owner}: end-effector pick point E (x, y, z)."
    )
    lift_m: float = param(0.025, unit="m", gt=0.0, le=1.0, description="{owner}: height of the lift along +y.")
    stroke_m: float = param(
        0.305, unit="m", ge=-2.0, le=2.0, constraints="nonzero",
        description="{owner}: signed horizontal travel along z.",
    )
    duration_s: float = param(0.5, **_TIME, description="{owner}: duration of one stroke.")
    vertical_time_s: float = param(
        0.15, **_TIME, constraints="<= duration_s / 2",
        description="{owner}: duration of the quintic lift and of the lowering.",
    )
    horizontal_start_s: float = param(
        0.05, unit="s", ge=0.0, le=3600.0, constraints="< duration_s / 2",
        description="{owner}: start of the quintic move across after the stroke start (overlap rounds the corners).",
    )
    repetitions: int = param(1, **_REPETITIONS)
    key: str = field(default="trajectories.pick_and_place", repr=False, compare=False)

    def __post_init__(self):
        check_fields(self, self.key)
        k = self.key
        if self.stroke_m == 0.0:
            raise ConfigError(f"{k}.stroke_m must be nonzero, got {self.stroke_m!r}")
        duration, vertical, h_start = self.duration_s, self.vertical_time_s, self.horizontal_start_s
        if vertical > 0.5 * duration:
            raise ConfigError(
                f"{k}.vertical_time_s must be <= duration_s / 2 = {0.5 * duration} s, got {vertical}"
            )
        if h_start >= 0.5 * duration:
            raise ConfigError(
                f"{k}.horizontal_start_s must be < duration_s / 2 = {0.5 * duration} s, got {h_start}"
            )


def _default_sine(omega: float, duration: float, ramp: float, key: str) -> MultiSineSettings:
    return MultiSineSettings(max_frequency_rad_s=omega, duration_s=duration, ramp_s=ramp, key=key)


@dataclass(frozen=True)
class TrajectorySettings:
    """YAML section ``trajectories``: one subsection per named trajectory.

    Attributes
    ----------
    start_time_s : float
        Global time at which every trajectory's motion begins [s]; the start
        point is held at rest before it.
    quintic : QuinticSettings
    sine_2, sine_6, sine_20 : MultiSineSettings
        Presets with highest frequency 2, 6 and 20 rad/s.
    pick_and_place : PickAndPlaceSettings
    """

    start_time_s: float = param(
        0.0, unit="s", ge=0.0, le=1.0e6,
        description="Global time at which the motion begins; the start point is held at rest before it.",
    )
    quintic: QuinticSettings = section(QuinticSettings)
    sine_2: MultiSineSettings = section(lambda: _default_sine(2.0, 4.5, 0.5, "trajectories.sine_2"))
    sine_6: MultiSineSettings = section(lambda: _default_sine(6.0, 3.0, 0.5, "trajectories.sine_6"))
    sine_20: MultiSineSettings = section(lambda: _default_sine(20.0, 2.0, 0.25, "trajectories.sine_20"))
    pick_and_place: PickAndPlaceSettings = section(PickAndPlaceSettings)

    def __post_init__(self):
        check_fields(self, "trajectories")
        expected = {
            "quintic": QuinticSettings,
            "sine_2": MultiSineSettings,
            "sine_6": MultiSineSettings,
            "sine_20": MultiSineSettings,
            "pick_and_place": PickAndPlaceSettings,
        }
        for name, cls in expected.items():
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(
                    f"trajectories.{name} must be a {cls.__name__}, got {type(getattr(self, name)).__name__}"
                )

    @classmethod
    def from_mapping(cls, mapping: Mapping | None) -> "TrajectorySettings":
        """Build from the ``trajectories`` YAML mapping; unknown keys are an error.

        A missing subsection or key keeps the preset of that trajectory.
        """
        if mapping is None:
            mapping = {}
        if not isinstance(mapping, Mapping):
            raise ConfigError(f"section 'trajectories' must be a mapping, got {type(mapping).__name__}")
        defaults = cls()
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(mapping) - known)
        if unknown:
            raise ConfigError(
                f"unknown key(s) {unknown} in section 'trajectories'; expected some of {sorted(known)}"
            )
        values: dict[str, Any] = {"start_time_s": mapping.get("start_time_s", defaults.start_time_s)}
        for name in TRAJECTORY_NAMES:
            values[name] = _build_section(getattr(defaults, name), mapping.get(name), f"trajectories.{name}")
        return cls(**values)


# ---------------------------------------------------------------- trajectories
class Trajectory(abc.ABC):
    """A reference trajectory in end-effector space, sampled in slider space.

    Subclasses implement :meth:`_motion`, the end-effector motion over local
    time ``tau`` in ``[0, duration_s]``, and call ``super().__init__`` last:
    it checks the whole trajectory against the workspace.

    Parameters
    ----------
    name : str
        Trajectory name (e.g. ``"sine_20"``).
    kinematics : PantographKinematics
        Maps end-effector to slider space and checks the workspace.
    duration_s : float
        Duration of the motion [s].
    start_time_s : float, optional
        Global time at which the motion begins [s].
    settings_key : str, optional
        YAML key named in workspace errors.

    Raises
    ------
    WorkspaceError
        If any sample (every 1 ms, plus both ends) leaves the workspace.
    """

    def __init__(
        self,
        name: str,
        kinematics: PantographKinematics,
        duration_s: float,
        start_time_s: float = 0.0,
        settings_key: str | None = None,
    ):
        self.name = name
        self.kinematics = kinematics
        self.duration_s = float(duration_s)
        self.start_time_s = float(start_time_s)
        self._magnification = np.asarray(kinematics.magnification, dtype=float)
        self._check_workspace(settings_key or f"trajectories.{name}")
        E0, _, _ = self._motion(np.array([0.0]))
        E1, _, _ = self._motion(np.array([self.duration_s]))
        self._E_start = E0[0].copy()
        self._E_end = E1[0].copy()

    # -- to implement
    @abc.abstractmethod
    def _motion(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """End-effector ``(E, Ed, Edd)``, each of shape (n, 3), at local times ``tau`` in [0, duration_s]."""

    # -- public API
    @property
    def end_time_s(self) -> float:
        """Global time at which the motion ends [s]."""
        return self.start_time_s + self.duration_s

    @property
    def start_ee(self) -> EndEffectorSetpoint:
        """The start point in end-effector space, at rest."""
        return EndEffectorSetpoint(self._E_start, np.zeros(3), np.zeros(3))

    @property
    def start(self) -> Setpoint:
        """The start point in slider space, at rest (where a run begins)."""
        return Setpoint(self._E_start / self._magnification, np.zeros(3), np.zeros(3))

    def sample_ee_many(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """End-effector position [m], velocity [m/s], acceleration [m/s^2] at global times ``t``.

        Parameters
        ----------
        t : array_like, shape (n,)
            Global times [s].

        Returns
        -------
        E, Ed, Edd : numpy.ndarray, shape (n, 3)
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        tau = t - self.start_time_s
        inside = (tau >= 0.0) & (tau <= self.duration_s)
        E = np.empty((t.size, 3))
        Ed = np.zeros((t.size, 3))
        Edd = np.zeros((t.size, 3))
        # Outside the motion the trajectory rests at its start or end point; both are rest states.
        E[tau < 0.0] = self._E_start
        E[tau > self.duration_s] = self._E_end
        if np.any(inside):
            E[inside], Ed[inside], Edd[inside] = self._motion(tau[inside])
        return E, Ed, Edd

    def sample_many(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Slider position [m], velocity [m/s], acceleration [m/s^2] at global times ``t``, shape (n, 3) each."""
        E, Ed, Edd = self.sample_ee_many(t)
        m = self._magnification
        return E / m, Ed / m, Edd / m

    def sample_ee(self, t: float) -> EndEffectorSetpoint:
        """Desired end-effector state at global time ``t`` [s]."""
        E, Ed, Edd = self.sample_ee_many([t])
        return EndEffectorSetpoint(E[0], Ed[0], Edd[0])

    def sample(self, t: float) -> Setpoint:
        """Desired slider-space state at global time ``t`` [s] (``p = inverse(E)``, eq. 9-10)."""
        E, Ed, Edd = self.sample_ee_many([t])
        m = self._magnification
        return Setpoint(E[0] / m, Ed[0] / m, Edd[0] / m)

    # -- internals
    def _check_workspace(self, key: str) -> None:
        n = int(math.ceil(self.duration_s / WORKSPACE_CHECK_STEP_S))
        tau = np.linspace(0.0, self.duration_s, n + 1)
        E, _, _ = self._motion(tau)
        p = E / self._magnification
        found = self.kinematics.first_violation(p)
        if found is not None:
            k, reason = found
            raise WorkspaceError(
                f"trajectory '{self.name}' leaves the workspace at t = {tau[k] + self.start_time_s:.3f} s "
                f"(E = {np.round(E[k], 6).tolist()} m, slider p = {np.round(p[k], 6).tolist()} m): "
                f"{reason}; change the points or amplitudes in '{key}'"
            )

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, duration_s={self.duration_s}, start_time_s={self.start_time_s})"


class _BackAndForthTrajectory(Trajectory):
    """Repeated rest-to-rest strokes; even-numbered strokes retrace the path backwards in time.

    Subclasses implement :meth:`_stroke` for one forward stroke of length
    ``stroke_s``. The backward stroke is ``E(T - tau)`` with velocity
    ``-Ed(T - tau)`` and acceleration ``Edd(T - tau)``.
    """

    def __init__(self, name, kinematics, stroke_s, repetitions, start_time_s, settings_key):
        self.stroke_s = float(stroke_s)
        self.repetitions = int(repetitions)
        super().__init__(name, kinematics, self.stroke_s * self.repetitions, start_time_s, settings_key)

    @abc.abstractmethod
    def _stroke(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One forward stroke: ``(E, Ed, Edd)`` of shape (n, 3) at ``tau`` in [0, stroke_s]."""

    def _motion(self, tau):
        T = self.stroke_s
        index = np.minimum(np.floor(tau / T), self.repetitions - 1)
        local = tau - index * T
        backward = (index % 2) == 1
        local = np.where(backward, T - local, local)
        E, Ed, Edd = self._stroke(local)
        Ed = np.where(backward[:, None], -Ed, Ed)
        return E, Ed, Edd


class QuinticTrajectory(_BackAndForthTrajectory):
    """Rest-to-rest quintic move between two end-effector points (eq. 46-47).

    ``E(tau) = E0 + (E1 - E0) s(tau / T)`` with the quintic law of
    :func:`quintic_blend`: zero velocity and acceleration at both ends, and
    a peak speed of ``1.875 |E1 - E0| / T`` at mid-stroke.
    """

    def __init__(self, settings: QuinticSettings, kinematics: PantographKinematics, start_time_s=0.0, name="quintic"):
        self.settings = settings
        self._E0 = np.asarray(settings.start_m, dtype=float)
        self._delta = np.asarray(settings.goal_m, dtype=float) - self._E0
        super().__init__(name, kinematics, settings.duration_s, settings.repetitions, start_time_s, settings.key)

    def _stroke(self, tau):
        s, sd, sdd = _blend_in_time(tau, 0.0, self.stroke_s)
        d = self._delta
        return self._E0 + s[:, None] * d, sd[:, None] * d, sdd[:, None] * d


class MultiSineTrajectory(Trajectory):
    """Three sinusoids per axis under a smooth ramp envelope.

    ``E(t) = c + w(t) S(t)`` with ``S_i(t) = sum_k A_ik sin(omega_k t)`` and
    the envelope ``w(t) = s(t / T_r) - s((t - T + T_r) / T_r)`` (quintic ramp
    up over ``[0, T_r]``, ramp down over ``[T - T_r, T]``). The derivatives
    follow from the product rule: ``Ed = w' S + w S'`` and
    ``Edd = w'' S + 2 w' S' + w S''``. Since ``w = w' = w'' = 0`` at both ends
    (and ``S(0) = 0``), the motion starts and ends at the center at rest
    with zero acceleration; between the ramps it is the pure sum of sines.
    """

    def __init__(self, settings: MultiSineSettings, kinematics: PantographKinematics, start_time_s=0.0, name="sine"):
        self.settings = settings
        self._center = np.asarray(settings.center_m, dtype=float)
        self._omega = settings.frequencies_rad_s
        self._A = settings.amplitudes_m  # (3 axes, 3 components)
        super().__init__(name, kinematics, settings.duration_s, start_time_s, settings.key)

    def _envelope(self, tau):
        T, Tr = self.settings.duration_s, self.settings.ramp_s
        up, upd, updd = _blend_in_time(tau, 0.0, Tr)
        down, downd, downdd = _blend_in_time(tau, T - Tr, Tr)
        return up - down, upd - downd, updd - downdd

    def _motion(self, tau):
        phase = np.outer(tau, self._omega)  # (n, k)
        sin, cos = np.sin(phase), np.cos(phase)
        S = sin @ self._A.T  # (n, axes)
        Sd = (cos * self._omega) @ self._A.T
        Sdd = -(sin * self._omega**2) @ self._A.T
        w, wd, wdd = (x[:, None] for x in self._envelope(tau))
        E = self._center + w * S
        Ed = wd * S + w * Sd
        Edd = wdd * S + 2.0 * wd * Sd + w * Sdd
        return E, Ed, Edd


class PickAndPlaceTrajectory(_BackAndForthTrajectory):
    """Standard pick-and-place stroke in the yz plane with overlapping quintic blends.

    Relative to the pick point ``E0`` (x is constant):

    ``y(tau) = h [s(tau / T_v) - s((tau - T + T_v) / T_v)]`` (lift, hold, lower) and
    ``z(tau) = L s((tau - t_h) / (T - 2 t_h))`` (across),

    with ``h = lift_m``, ``L = stroke_m``, ``T_v = vertical_time_s``,
    ``t_h = horizontal_start_s`` and the quintic law ``s`` of
    :func:`quintic_blend`. Each component is a chain of rest-to-rest
    quintics, so velocity and acceleration are continuous everywhere; with
    ``t_h < T_v`` the horizontal move begins during the lift and ends during
    the lowering, rounding the corners of the 25 x 305 mm rectangle.
    """

    def __init__(
        self, settings: PickAndPlaceSettings, kinematics: PantographKinematics, start_time_s=0.0, name="pick_and_place"
    ):
        self.settings = settings
        self._E0 = np.asarray(settings.start_m, dtype=float)
        super().__init__(name, kinematics, settings.duration_s, settings.repetitions, start_time_s, settings.key)

    def _stroke(self, tau):
        st = self.settings
        T, Tv, th = st.duration_s, st.vertical_time_s, st.horizontal_start_s
        up, upd, updd = _blend_in_time(tau, 0.0, Tv)
        down, downd, downdd = _blend_in_time(tau, T - Tv, Tv)
        across, acrossd, acrossdd = _blend_in_time(tau, th, T - 2.0 * th)
        n = tau.size
        E = np.tile(self._E0, (n, 1))
        Ed = np.zeros((n, 3))
        Edd = np.zeros((n, 3))
        E[:, 1] += st.lift_m * (up - down)
        Ed[:, 1] = st.lift_m * (upd - downd)
        Edd[:, 1] = st.lift_m * (updd - downdd)
        E[:, 2] += st.stroke_m * across
        Ed[:, 2] = st.stroke_m * acrossd
        Edd[:, 2] = st.stroke_m * acrossdd
        return E, Ed, Edd


TRAJECTORY_NAMES = ("quintic", "sine_2", "sine_6", "sine_20", "pick_and_place")


def make_trajectory(
    name: str,
    trajectory_settings: TrajectorySettings,
    kinematics: PantographKinematics,
    start_time_s: float | None = None,
) -> Trajectory:
    """Build one of the paper's trajectories from its settings.

    Parameters
    ----------
    name : str
        One of :data:`TRAJECTORY_NAMES`.
    trajectory_settings : TrajectorySettings
        The validated ``trajectories`` section.
    kinematics : PantographKinematics
        For the slider map and the workspace check.
    start_time_s : float, optional
        Overrides ``trajectory_settings.start_time_s`` [s].

    Raises
    ------
    ConfigError
        For an unknown name (the message lists the valid ones).
    WorkspaceError
        If the trajectory leaves the workspace.
    """
    if name not in TRAJECTORY_NAMES:
        raise ConfigError(f"unknown trajectory {name!r}; expected one of {list(TRAJECTORY_NAMES)}")
    start = trajectory_settings.start_time_s if start_time_s is None else start_time_s
    start = require_positive("start_time_s", start, allow_zero=True)
    settings = getattr(trajectory_settings, name)
    if name == "quintic":
        return QuinticTrajectory(settings, kinematics, start, name)
    if name == "pick_and_place":
        return PickAndPlaceTrajectory(settings, kinematics, start, name)
    return MultiSineTrajectory(settings, kinematics, start, name)
