"""What every trajectory shares: setpoints, the quintic time law, the base class. A trajectory is defined in
end-effector space ``E`` [m] with analytic derivatives and sampled in slider space, ``p = E / magnification``
(eq. 9-10); it rests at its start before ``start_time_s`` and at its end after. Construction checks the whole motion
against the workspace (docs/trajectories.md)."""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, fields

import numpy as np

from pantograph_control.core.kinematics import PantographKinematics, WorkspaceError

__all__ = ["Setpoint", "Trajectory", "BackAndForthTrajectory", "quintic_blend", "blend_in_time",
           "ramp_envelope", "POINT_BOUNDS", "TIME_BOUNDS", "REPETITIONS", "WORKSPACE_CHECK_STEP_S"]

#: Sampling step of the construction-time workspace check [s].
WORKSPACE_CHECK_STEP_S = 1e-3


@dataclass(frozen=True, eq=False)
class Setpoint:
    """Desired slider-space state at one instant (read-only arrays, shape (3,)). ``q_m`` positions ``(xa, ya, za)``
    [m], ``qd_m_s`` velocities [m/s], ``qdd_m_s2`` accelerations [m/s^2]."""

    q_m: np.ndarray
    qd_m_s: np.ndarray
    qdd_m_s2: np.ndarray

    def __post_init__(self):
        for f in fields(self):
            vector = np.array(getattr(self, f.name), dtype=float)  # a copy: the caller cannot mutate it
            if vector.shape != (3,):
                raise ValueError(f"{f.name} must have shape (3,), got {vector.shape}")
            vector.setflags(write=False)
            object.__setattr__(self, f.name, vector)

    @classmethod
    def from_floats(cls, q_m, qd_m_s, qdd_m_s2) -> "Setpoint":
        """The setpoint of three sequences of 3 floats, unchecked (the control tick's fast constructor)."""
        rows = np.array((q_m, qd_m_s, qdd_m_s2), dtype=float)
        rows.setflags(write=False)  # its rows are views of it: read-only too
        setpoint = object.__new__(cls)
        object.__setattr__(setpoint, "q_m", rows[0])
        object.__setattr__(setpoint, "qd_m_s", rows[1])
        object.__setattr__(setpoint, "qdd_m_s2", rows[2])
        return setpoint


def quintic_blend(u):
    """Quintic rest-to-rest law ``s(u) = 10u^3 - 15u^4 + 6u^5``, ``ds/du``, ``d2s/du2`` (eq. 46-47), ``u`` in [0, 1]."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    u2 = u * u
    s = u2 * u * (10.0 + u * (-15.0 + 6.0 * u))
    ds = 30.0 * u2 * (1.0 - u) ** 2
    d2s = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return s, ds, d2s


def blend_in_time(t, t0: float, T: float):
    """Quintic blend from 0 to 1 over ``[t0, t0 + T]`` with time derivatives [1, 1/s, 1/s^2]."""
    s, ds, d2s = quintic_blend((np.asarray(t, dtype=float) - t0) / T)
    return s, ds / T, d2s / (T * T)


def ramp_envelope(t, duration: float, ramp: float):
    """Quintic ramp up over ``[0, ramp]`` and down over ``[duration - ramp, duration]``, with time derivatives."""
    return tuple(up - down for up, down in zip(blend_in_time(t, 0.0, ramp), blend_in_time(t, duration - ramp, ramp)))


#: Bounds shared by the trajectory keys: end-effector points [m], times [s], strokes [-].
POINT_BOUNDS = dict(unit="m", ge=-2.0, le=2.0)
TIME_BOUNDS = dict(unit="s", gt=0.0, le=3600.0)
REPETITIONS = dict(unit="-", ge=1, le=1000000,
                   description="{owner}: number of strokes; they alternate forward and back (even strokes "
                               "retrace the path to the start).")


class Trajectory(abc.ABC):
    """A reference trajectory in end-effector space, sampled in slider space, starting at ``start_time_s`` [s].
    Subclasses implement :meth:`_motion` over local time ``tau`` in ``[0, duration_s]`` [s] and call
    ``super().__init__`` last: WorkspaceError, naming ``settings_key``, if a sample (every
    :data:`WORKSPACE_CHECK_STEP_S`, both ends) leaves the workspace."""

    #: The motion is known at construction (a real-time stream may sample it once into a table);
    #: False for one replaced at run time (:class:`~pantograph_control.core.trajectories.commanded.CommandedTrajectory`).
    fixed_motion = True

    def __init__(self, name: str, kinematics: PantographKinematics, duration_s: float, start_time_s: float = 0.0,
                 settings_key: str | None = None):
        self.name = name
        self.kinematics = kinematics
        self.duration_s = float(duration_s)
        self.start_time_s = float(start_time_s)
        self._magnification = np.asarray(kinematics.magnification, dtype=float)
        self._check_workspace(settings_key or f"trajectories.{name}")
        self._E_start, self._E_end = (self._motion(np.array([tau]))[0][0].copy() for tau in (0.0, self.duration_s))

    @abc.abstractmethod
    def _motion(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """End-effector ``(E, Ed, Edd)``, each of shape (n, 3), at local times ``tau`` in [0, duration_s]."""

    @property
    def end_time_s(self) -> float:
        """Global time at which the motion ends [s]."""
        return self.start_time_s + self.duration_s

    @property
    def start(self) -> Setpoint:
        """The start point in slider space, at rest (where a run begins)."""
        return Setpoint(self._E_start / self._magnification, np.zeros(3), np.zeros(3))

    def sample_ee_many(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """End-effector position [m], velocity [m/s], acceleration [m/s^2], (n, 3) each, at global times ``t`` [s]."""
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
        return tuple(x / self._magnification for x in self.sample_ee_many(t))

    def sample(self, t: float) -> Setpoint:
        """Desired slider-space state at global time ``t`` [s] (``p = inverse(E)``, eq. 9-10)."""
        return Setpoint(*(x[0] / self._magnification for x in self.sample_ee_many([t])))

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
                f"{reason}; change the points or amplitudes in '{key}'")

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, duration_s={self.duration_s}, start_time_s={self.start_time_s})"


class BackAndForthTrajectory(Trajectory):
    """Repeated rest-to-rest strokes: :meth:`_stroke` forward, then ``E(T - tau)`` back, and so on."""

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
