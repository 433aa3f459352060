"""One perturbed world run by every controller (paired comparison), the study's unit of work: the PyBullet plant
with the world's link masses, payload, noise and delay, the controllers with the file's nominal model; a pure
function of its inputs, bit for bit in any process."""

from __future__ import annotations

import dataclasses
import math
import time
import traceback
from dataclasses import dataclass
from typing import Sequence

from pantograph_control.tools.robustness.sampling import RobustnessSettings, World, draw_world

__all__ = ["StudySpec", "BatchResult", "run_world", "failed_record", "run_batch"]


@dataclass(frozen=True)
class StudySpec:
    """Everything a task needs, shipped whole to the workers (no file is read there); ``controllers`` in
    record order; ``duration_scale``: share of each scaled trajectory run, in (0, 1]."""

    settings: object
    robustness: RobustnessSettings
    seed: int
    controllers: tuple
    duration_scale: float


@dataclass(frozen=True)
class BatchResult:
    """What a task returns: per sample, its records (one per controller); its wall and its thread's
    CPU time [s] (the cost on one core, whatever else loads the machine)."""

    samples: tuple  # ((sample, [record, ...]), ...)
    compute_s: float
    cpu_s: float


def _number(value) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def run_world(spec: StudySpec, world: World, controller_name: str) -> dict:
    """Run ``controller_name`` on ``world``; one record (never raises: an exception is an ``error``)."""
    from pantograph_control.core.composition import build_control_stack
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.mechanism import MechanismSettings
    from pantograph_control.core.perturbations import DelayedPlant, SpeedScaledTrajectory
    from pantograph_control.core.trajectories import make_trajectory
    from pantograph_control.tools.simulate import run_stack

    settings = spec.settings
    rate = settings.rates.control_hz
    try:
        stack = build_control_stack(settings, controller_type=controller_name,
                                    use_estimator=spec.robustness.velocity_source == "kalman", estimator_type="kalman")
        trajectory = SpeedScaledTrajectory(make_trajectory(world.trajectory, settings.trajectories,
                                                           PantographKinematics(settings.geometry)), world.speed_scale)
        links = settings.mechanism or MechanismSettings()
        mechanism = dataclasses.replace(links, **{name: getattr(links, name) * k
                                                  for name, k in world.link_mass_scale.items()})
        # Whole control periods, at least one, of the share of the scaled trajectory that is run.
        duration_s = max(1, round(spec.duration_scale * trajectory.end_time_s * rate)) / rate
        # The world's delay_periods counts the periods after the zero-order hold: a loop delay of d + 1.
        result = run_stack(settings, stack, trajectory, duration_s=duration_s, payload_kg=world.payload_kg,
                           noise_variance_m2=world.noise_variance_m2, noise_seed=world.noise_seed,
                           mechanism=mechanism, wrap=lambda plant: DelayedPlant(plant, world.delay_periods + 1))
    except Exception as exc:  # noqa: BLE001 - one bad world must not lose the others
        reason = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return failed_record(world, controller_name, "workspace_left" if "WorkspaceError" in reason else "error",
                             reason)
    failure, metrics = result.failure, result.metrics
    status = ("workspace_left" if "workspace" in failure.lower() else "diverged") if failure else "ok"
    return failed_record(world, controller_name, status, failure or "") | {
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


def run_batch(spec: StudySpec, samples: Sequence[int]) -> BatchResult:
    """Run every controller of ``spec`` on each world of ``samples`` (a task of the study)."""
    start, cpu_start = time.perf_counter(), time.thread_time()
    out = []
    for k in samples:
        world = draw_world(spec.robustness, spec.seed, int(k))
        out.append((int(k), [run_world(spec, world, name) for name in spec.controllers]))
    return BatchResult(tuple(out), time.perf_counter() - start, time.thread_time() - cpu_start)
