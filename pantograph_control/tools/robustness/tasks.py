"""One perturbed world run by every controller: the unit of work of the robustness study.

A task is a batch of samples (:func:`run_batch`); a sample runs each
controller on the same perturbed world (paired comparison), each run being
:func:`pantograph_control.core.closed_loop.run_closed_loop` on a fresh
PyBullet :class:`pantograph_sim.plant.Plant` whose link masses, payload and
noise are the world's. The controllers keep their nominal model
(:class:`~pantograph_control.core.dynamics.NominalPlant` from the file): the
perturbation is model error they do not know about. Two small wrappers add
what the core loop does not have: :class:`SpeedScaledTrajectory` and the loop
delay :class:`DelayedForcePlant`.

A task is a pure function of its inputs: the same :class:`StudySpec` and
samples give bit for bit the same records in any process, on any host.
"""

from __future__ import annotations

import dataclasses
import math
import time
import traceback
from collections import deque
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from pantograph_control.core.trajectories import Setpoint
from pantograph_control.tools.robustness.sampling import RobustnessSettings, World, draw_world

__all__ = [
    "STATUSES",
    "StudySpec",
    "BatchResult",
    "SpeedScaledTrajectory",
    "DelayedForcePlant",
    "run_world",
    "failed_record",
    "run_batch",
]

#: Status of one run: ``ok``; ``workspace_left`` or ``diverged`` (the plant failed: metrics cover
#: the samples up to then); ``error`` (an exception: no metrics, see ``reason``).
STATUSES = ("ok", "workspace_left", "diverged", "error")


class SpeedScaledTrajectory:
    """A trajectory run ``speed_scale`` times faster: the same path, ``q_s(t) = q(t0 + s (t - t0))``.

    By the chain rule ``qd_s = s qd`` and ``qdd_s = s^2 qdd`` at the scaled
    time; the motion lasts ``duration_s / s``. The path, and so the workspace
    check done when ``base`` was built, is unchanged.

    Parameters
    ----------
    base : Trajectory
        A trajectory of :func:`pantograph_control.core.trajectories.make_trajectory`.
    speed_scale : float
        ``s > 0`` [-]; above 1 faster, below 1 slower.
    """

    def __init__(self, base, speed_scale: float):
        if not (isinstance(speed_scale, (int, float)) and math.isfinite(speed_scale) and speed_scale > 0):
            raise ValueError(f"speed_scale must be a finite number > 0, got {speed_scale!r}")
        self.base = base
        self.speed_scale = float(speed_scale)
        self.name = base.name
        self.kinematics = base.kinematics
        self.start_time_s = base.start_time_s
        self.duration_s = base.duration_s / self.speed_scale

    @property
    def end_time_s(self) -> float:
        """Global time at which the scaled motion ends [s]."""
        return self.start_time_s + self.duration_s

    def sample_many(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Slider position [m], velocity [m/s], acceleration [m/s^2] at global times ``t``, shape (n, 3)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        s = self.speed_scale
        q, qd, qdd = self.base.sample_many(self.start_time_s + s * (t - self.start_time_s))
        return q, s * qd, (s * s) * qdd

    def sample(self, t: float) -> Setpoint:
        """Desired slider-space state at global time ``t`` [s]."""
        q, qd, qdd = self.sample_many([t])
        return Setpoint(q[0], qd[0], qdd[0])


class DelayedForcePlant:
    """A plant whose drives apply each force command ``delay_periods`` control periods late.

    The force computed at ``t_k`` is applied over ``[t_{k+d}, t_{k+d+1})``.
    Until the first command is due the drives hold that first command (the
    plant starts at rest and is never left without drive force). ``d = 0``
    passes every command straight through.

    Parameters
    ----------
    plant : Plant
        The plant to drive (``reset``, ``step``, ``measure``, ``true_state``).
    delay_periods : int
        ``d >= 0`` [control periods].
    """

    def __init__(self, plant, delay_periods: int):
        if isinstance(delay_periods, bool) or not isinstance(delay_periods, int) or delay_periods < 0:
            raise ValueError(f"delay_periods must be an integer >= 0, got {delay_periods!r}")
        self.plant = plant
        self.delay_periods = delay_periods
        self.control_period_s = plant.control_period_s
        self._pending: deque = deque()

    def reset(self, q, qd=None) -> None:
        """Reset the plant and forget every pending command."""
        self.plant.reset(q, qd)
        self._pending.clear()

    def step(self, force) -> None:
        """Queue ``force`` [N] and advance one period with the command that is due."""
        self._pending.append(np.array(force, dtype=float))
        due = self._pending[0] if len(self._pending) <= self.delay_periods else self._pending.popleft()
        self.plant.step(due)

    def measure(self):
        """The plant's measurement (slider positions [m], velocities [m/s])."""
        return self.plant.measure()

    def true_state(self):
        """The plant's true slider positions [m] and velocities [m/s]."""
        return self.plant.true_state()


@dataclass(frozen=True)
class StudySpec:
    """Everything a task needs, shipped whole to the workers (no file is read there).

    Attributes
    ----------
    settings : pantograph_control.core.settings.Settings
        The project settings (nominal model, gains, rates, plant).
    robustness : RobustnessSettings
        The distributions.
    seed : int
        The study's seed.
    controllers : tuple of str
        The controllers every world is run with, in record order.
    duration_scale : float
        Share of each scaled trajectory that is run, in (0, 1].
    """

    settings: object
    robustness: RobustnessSettings
    seed: int
    controllers: tuple
    duration_scale: float


@dataclass(frozen=True)
class BatchResult:
    """What a task returns: per sample, its records (one per controller); its wall and CPU time [s].

    The CPU time is the task thread's own (``time.thread_time``): what the work costs on one
    core, whatever else loads the machine.
    """

    samples: tuple  # ((sample, [record, ...]), ...)
    compute_s: float
    cpu_s: float


def _status_of(failure: str) -> str:
    return "workspace_left" if "workspace" in failure.lower() else "diverged"


def _number(value) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def run_world(spec: StudySpec, world: World, controller_name: str) -> dict:
    """Run ``controller_name`` on ``world``; one record (never raises: an exception is an ``error``)."""
    try:
        metrics, failure, duration_s = _simulate(spec, world, controller_name)
    except Exception as exc:  # noqa: BLE001 - one bad world must not lose the others
        reason = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return failed_record(world, controller_name, "workspace_left" if "WorkspaceError" in reason else "error",
                             reason)
    return {
        "sample": world.sample,
        "controller": controller_name,
        **world.parameters(),
        "status": _status_of(failure) if failure else "ok",
        "reason": failure or "",
        "max_ee_error_m": _number(metrics.max_error_m),
        "rms_ee_error_m": _number(metrics.rms_error_m),
        "peak_force_N": [_number(v) for v in metrics.peak_force_N],
        "saturated_fraction": _number(metrics.saturation_fraction),
        "duration_s": duration_s,
    }


def failed_record(world: World, controller_name: str, status: str, reason: str) -> dict:
    """The record of a run that produced no metrics (``status`` and ``reason`` say why)."""
    return {"sample": world.sample, "controller": controller_name, **world.parameters(), "status": status,
            "reason": reason, "max_ee_error_m": None, "rms_ee_error_m": None, "peak_force_N": None,
            "saturated_fraction": None, "duration_s": None}


def _simulate(spec: StudySpec, world: World, controller_name: str):
    from pantograph_control.core.closed_loop import run_closed_loop
    from pantograph_control.core.controllers import make_controller
    from pantograph_control.core.dynamics import NominalPlant
    from pantograph_control.core.estimation import EstimatorSettings, make_estimator
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.mechanism import MechanismSettings, PlantSettings
    from pantograph_control.core.trajectories import make_trajectory
    from pantograph_sim.plant import Plant

    settings = spec.settings
    rate = settings.rates.control_hz
    limits = settings.actuators.force_limit_N
    kinematics = PantographKinematics(settings.geometry)
    model = NominalPlant.from_settings(settings)  # the file's masses and payload: the model's assumption
    controller = make_controller(controller_name, settings.controller, model, rate, limits)
    trajectory = SpeedScaledTrajectory(make_trajectory(world.trajectory, settings.trajectories, kinematics),
                                       world.speed_scale)
    nominal_links = settings.mechanism or MechanismSettings()
    mechanism = dataclasses.replace(
        nominal_links, **{name: getattr(nominal_links, name) * k for name, k in world.link_mass_scale.items()})
    plant_settings = dataclasses.replace(settings.plant or PlantSettings(),
                                         noise_variance_m2=world.noise_variance_m2, noise_seed=world.noise_seed)
    estimator = None
    if spec.robustness.velocity_source == "kalman":
        est_settings = dataclasses.replace(settings.estimator or EstimatorSettings(), type="kalman")
        estimator = make_estimator(est_settings, rate, model=model)
    # Whole control periods, at least one, of the share of the scaled trajectory that is run.
    duration_s = max(1, round(spec.duration_scale * trajectory.end_time_s * rate)) / rate
    with Plant(settings, mechanism=mechanism, plant=plant_settings, payload_kg=world.payload_kg) as plant:
        result = run_closed_loop(controller, trajectory, DelayedForcePlant(plant, world.delay_periods), rate,
                                 duration_s=duration_s, estimator=estimator, kinematics=kinematics,
                                 force_limit_N=limits)
    return result.metrics, result.failure, duration_s


def run_batch(spec: StudySpec, samples: Sequence[int]) -> BatchResult:
    """Run every controller of ``spec`` on each world of ``samples`` (a task of the study)."""
    start, cpu_start = time.perf_counter(), time.thread_time()
    out = []
    for k in samples:
        world = draw_world(spec.robustness, spec.seed, int(k))
        out.append((int(k), [run_world(spec, world, name) for name in spec.controllers]))
    return BatchResult(tuple(out), time.perf_counter() - start, time.thread_time() - cpu_start)
