"""In-process check of the delay's gain schedule: a loop delay that grows mid-run, with and without it.

The controller node's own path without the middleware: :class:`~pantograph_control.core.control_loop.ControlLoop`
with the package's configuration, a :class:`~pantograph_control.core.perturbations.DelayedPlant` whose
delay ``d(t)`` changes, and (with the schedule) a
:class:`~pantograph_control.core.gain_schedule.DelayGainSchedule` fed ``n = d(t) - 1`` whose switches go
through ``ControlLoop.reconfigure``. ``bench/bench_gain_schedule.py`` prints the figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

__all__ = ["ScheduleRun", "step_delay", "run_scheduled"]


def step_delay(before: int, after: int, at_period: int) -> Callable[[int], int]:
    """A delay of ``before`` periods until period ``at_period``, ``after`` from then on."""
    return lambda k: before if k < at_period else after


@dataclass(frozen=True)
class ScheduleRun:
    """One run: max end-effector error after the start [m] (inf if it diverged) and the switches ``(t [s], d)``."""

    max_error_m: float
    switches: list = field(default_factory=list)
    failure: str = ""


def run_scheduled(settings, delay: Callable[[int], int], duration_s: float, *, schedule: bool = True,
                  design_delay: int | None = None, trajectory: str = "sine_6", hold_s: float = 5.0,
                  substeps: int = 2, skip_s: float = 0.05, plant: str = "nominal") -> ScheduleRun:
    """Track ``trajectory`` on the nominal (or PyBullet) plant of ``settings`` with the loop delay ``delay(k)``.

    ``delay(k)`` [control periods] at period ``k``; ``schedule``: run the gain schedule of
    ``config/delay_schedule.yaml``; else ``design_delay`` runs that design's gains all along (default:
    the file's). ``hold_s``: ``realtime.gain_schedule_hold_s``; ``substeps``: RK4 steps per period
    of the nominal plant; ``skip_s`` [s]: the cold start left out of the max error; ``plant``:
    ``"nominal"`` or ``"pybullet"``.
    """
    from pantograph_control.core.closed_loop import NominalSimulatedPlant
    from pantograph_control.core.control_loop import ControlLoop, build_controller_config
    from pantograph_control.core.dynamics import NominalModel
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.gain_schedule import DelayGainSchedule, load_delay_schedule, scheduled_settings
    from pantograph_control.core.setpoints import SetpointWindow
    from pantograph_control.core.trajectories import make_trajectory

    settings = replace(settings, trajectory=replace(settings.trajectory, name=trajectory))
    gains = load_delay_schedule()
    if design_delay is not None and not schedule:
        settings = scheduled_settings(settings, gains[design_delay])
    config = build_controller_config(settings)
    T_ns = config.period_ns
    path = make_trajectory(trajectory, settings.trajectories, PantographKinematics(settings.geometry))
    n = int(round(duration_s * 1e9 / T_ns))
    times_ns = np.arange(n + 1, dtype=np.int64) * T_ns
    q_d, qd_d, qdd_d = path.sample_many(times_ns * 1e-9)
    loop = ControlLoop(config, hold_when_uncovered=True)
    loop.add_window(SetpointWindow(times_ns, q_d, qd_d, qdd_d))
    scheduled = (DelayGainSchedule(build_controller_config, settings, gains, settings.realtime.design_delay_periods,
                                   hold_s, T_ns) if schedule else None)
    if plant == "pybullet":
        from pantograph_sim.plant import Plant

        with Plant(settings) as bullet:
            bullet.reset(q_d[0], np.zeros(3))
            return _run(loop, bullet, delay, scheduled, times_ns, n, int(round(skip_s * 1e9 / T_ns)))
    if plant != "nominal":
        raise ValueError(f"plant must be 'nominal' or 'pybullet', got {plant!r}")
    nominal = NominalSimulatedPlant(NominalModel.from_settings(settings), settings.rates.control_hz, substeps)
    nominal.reset(q_d[0])
    return _run(loop, nominal, delay, scheduled, times_ns, n, int(round(skip_s * 1e9 / T_ns)))


def _run(loop, plant, delay, scheduled, times_ns, n: int, skip: int) -> ScheduleRun:
    """The ticks of :func:`run_scheduled`: measure, step the loop, feed the schedule, step the delayed plant."""
    from pantograph_control.core.perturbations import DelayedPlant

    T_ns = int(times_ns[1] - times_ns[0])
    delayed = DelayedPlant(plant, delay)
    worst, switches = 0.0, []
    for k in range(n):
        q, qd = plant.measure()
        try:
            out = loop.step(int(times_ns[k]), q, qd)
            if scheduled is not None:
                switch = scheduled.answer(int(times_ns[k]), int(delay(k)) - 1)
                if switch is not None:
                    switches.append((round(k * T_ns * 1e-9, 3), switch[0]))
                    loop.reconfigure(switch[1])
            if k >= skip:
                worst = max(worst, float(np.linalg.norm(out.error_m)))
            delayed.step(out.force_N)
        except (ValueError, FloatingPointError) as exc:  # WorkspaceError: the loop ran away
            return ScheduleRun(math.inf, switches, f"t = {k * T_ns * 1e-9:.3f} s: {type(exc).__name__}: {exc}"[:160])
    return ScheduleRun(worst, switches)
