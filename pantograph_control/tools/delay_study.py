"""In-process loop with an artificial delay: every controller's tracking with lockstep and real-time gains.

The real-time loop applies the force computed from the state stamped ``t_k`` over
``[t_{k+d-1}, t_{k+d}]`` (``d``: loop delay [control periods], 1: lockstep);
:class:`~pantograph_control.core.perturbations.DelayedPlant` reproduces that on the PyBullet plant,
without the middleware and the machine's load:

``python -m pantograph_control.tools.delay_study --overlay config/realtime.yaml --out bench/results/delay_study.json``

prints the markdown table of docs/controllers.md ("Real time: delay-aware gains").
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, replace
from itertools import product
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

__all__ = ["DelayRun", "run_delayed", "run_with_unanswered_states", "delay_study", "markdown_table", "main"]


@dataclass(frozen=True)
class DelayRun:
    """One delayed run: its case and its max end-effector error [m] (``nan`` and a reason if it failed)."""

    controller: str
    trajectory: str
    payload_kg: float
    gains: str
    delay_periods: int
    max_ee_error_m: float
    failure: str = ""


def run_delayed(settings, controller: str, trajectory: str, payload_kg: float, delay_periods: int,
                duration_s: float | None = None) -> tuple[float, str]:
    """Max end-effector error [m] of ``controller`` on the PyBullet plant carrying ``payload_kg`` with a loop
    delay ``d``, the plant's velocity fed back; ``(max error, '')`` or ``(nan, reason)`` if the run failed."""
    from pantograph_control.core.composition import build_control_stack
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.perturbations import DelayedPlant
    from pantograph_control.core.trajectories import make_trajectory
    from pantograph_control.tools.simulate import run_stack

    stack = build_control_stack(settings, controller_type=controller, use_estimator=False)
    path = make_trajectory(trajectory, settings.trajectories, PantographKinematics(settings.geometry))
    try:
        result = run_stack(settings, stack, path, duration_s=duration_s, payload_kg=payload_kg,
                                 wrap=lambda plant: DelayedPlant(plant, delay_periods))
    except Exception as exc:  # noqa: BLE001 - a diverging loop leaves the workspace: a result, not a crash
        return math.nan, f"{type(exc).__name__}: {str(exc)[:120]}"
    if result.failure:
        return math.nan, result.failure[:120]
    return float(result.metrics.max_error_m), ""


def run_with_unanswered_states(settings, controller: str, trajectory: str, skip_every: int,
                               duration_s: float | None = None, substeps: int = 2) -> float:
    """Max end-effector error [m] when the controller answers no state at every ``skip_every``-th tick (the
    real-time loop's missed ticks: the nominal plant steps on with the newest force held)."""
    from pantograph_control.core.closed_loop import NominalSimulatedPlant
    from pantograph_control.core.composition import build_control_stack
    from pantograph_control.core.dynamics import NominalModel
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.trajectories import make_trajectory

    if int(skip_every) < 2:
        raise ValueError(f"skip_every must be an integer >= 2 (every n-th state unanswered), got {skip_every!r}")
    kinematics = PantographKinematics(settings.geometry)
    stack = build_control_stack(settings, controller_type=controller, use_estimator=False)
    path = make_trajectory(trajectory, settings.trajectories, kinematics)
    T = settings.rates.control_period_s
    plant = NominalSimulatedPlant(NominalModel.from_settings(settings), settings.rates.control_hz, substeps)
    start = path.sample(0.0)
    plant.reset(start.q_m)
    stack.controller.reset(start.q_m, np.zeros(3))
    n = int(round((path.end_time_s if duration_s is None else duration_s) / T))
    force, worst = np.zeros(3), 0.0
    for k in range(n):
        t = k * T
        desired = path.sample(t)
        q, qd = plant.measure()
        worst = max(worst, float(np.linalg.norm(kinematics.forward(desired.q_m) - kinematics.forward(q))))
        if k % int(skip_every) != skip_every - 1:
            force = stack.controller.update(t, q, qd, desired)
        plant.step(force)
    return worst


def delay_study(settings, gain_sets: dict, controllers: Iterable[str], trajectories: Iterable[str],
                payloads_kg: Iterable[float], delays: Iterable[int], duration_s: float | None = None,
                progress=print) -> list[DelayRun]:
    """Every combination of ``gain_sets`` ({label: ControllerSettings}), controller, trajectory, payload, delay."""
    runs = []
    for label, controller_settings in gain_sets.items():
        s = replace(settings, controller=controller_settings)
        for controller, trajectory, payload, d in product(controllers, trajectories, payloads_kg, delays):
            error, failure = run_delayed(s, controller, trajectory, payload, d, duration_s)
            runs.append(DelayRun(controller, trajectory, float(payload), label, int(d), error, failure))
            if progress is not None:
                progress(f"{label:24s} {controller:6s} {trajectory:8s} {payload:g} kg d={d}: "
                         + (f"{error * 1e3:.4f} mm" if not failure else f"failed ({failure})"))
    return runs


def _cell(run: DelayRun) -> str:
    if run.failure:
        return "diverged" if "workspace" in run.failure.lower() or "unstable" in run.failure.lower() else "failed"
    return f"{run.max_ee_error_m * 1e3:.3g}"


def markdown_table(runs: Sequence[DelayRun]) -> str:
    """Max end-effector error [mm]: one row per controller, trajectory, payload and gains, one column per ``d``."""
    delays = sorted({r.delay_periods for r in runs})
    rows: dict = {}
    for r in runs:
        rows.setdefault((r.controller, r.trajectory, r.payload_kg, r.gains), {})[r.delay_periods] = r
    lines = ["| controller | trajectory | payload | gains | " + " | ".join(f"d = {d}" for d in delays) + " |",
             "|---|---|---|---|" + "---|" * len(delays)]
    for (controller, trajectory, payload, gains), by_d in rows.items():
        cells = [_cell(by_d[d]) if d in by_d else "" for d in delays]
        lines.append(f"| {controller.upper()} | {trajectory} | {payload:g} kg | {gains} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _int_list(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pantograph_control.tools.delay_study [--overlay PATH] [--delays 1,2,3,9] [--out PATH]``."""
    from pantograph_control.core.controllers import CONTROLLERS
    from pantograph_control.core.parameter_file import find_share_file
    from pantograph_control.tools.config_args import add_config_argument, settings_from_args

    parser = argparse.ArgumentParser(prog="python -m pantograph_control.tools.delay_study",
                                     description=__doc__.split("\n")[0])
    add_config_argument(parser, "parameter YAML with the lockstep gains")
    parser.add_argument("--overlay", default=None,
                        help="overlay with the real-time gains (default: the package's config/realtime.yaml)")
    parser.add_argument("--delays", default="1,2,3,9", help="loop delays d [periods], 1 = lockstep (comma list)")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--trajectories", default="sine_2,sine_20")
    parser.add_argument("--payloads", default="0,4", help="payloads the plant carries [kg] (the model assumes 0)")
    parser.add_argument("--tuned-for", default="", metavar="D,...",
                        help="also the gains of the tuning procedure for these design delays (comma list)")
    parser.add_argument("--duration", type=float, default=None, help="simulated time [s] (default: each trajectory's)")
    parser.add_argument("--unanswered-every", type=int, default=None, metavar="N",
                        help="instead: the nominal plant with every N-th state unanswered (no delay), "
                        "payload 0 (run_with_unanswered_states)")
    parser.add_argument("--out", type=Path, default=None, help="write the runs as JSON here")
    args = parser.parse_args(argv)
    delays = _int_list(args.delays)
    if not delays or min(delays) < 1:
        parser.error(f"--delays must be integers >= 1 (1 = lockstep), got {args.delays!r}")
    overlay = args.overlay or find_share_file("config/realtime.yaml")
    settings, layered = settings_from_args(args), settings_from_args(args, overlay)  # lockstep; real-time gains
    if layered.controller == settings.controller:
        parser.error(f"--overlay {overlay} changes no controller gains (expected the real-time gains overlay)")
    design = layered.realtime.design_delay_periods
    gain_sets = {"lockstep (d = 1)": settings.controller, f"real time (d = {design})": layered.controller}
    for d in _int_list(args.tuned_for):
        from pantograph_control.tools.tuning import TuningOptions, tune

        gain_sets[f"tuned for d = {d}"] = tune(settings, TuningOptions(loop_delay_periods=d)).settings
    wall0 = time.perf_counter()
    controllers, trajectories = args.controllers.split(","), args.trajectories.split(",")
    if args.unanswered_every is not None:
        for label, controller_settings in gain_sets.items():
            for trajectory in trajectories:
                row = {c: run_with_unanswered_states(replace(settings, controller=controller_settings), c, trajectory,
                                                     args.unanswered_every, args.duration) for c in controllers}
                print(f"| {label} | {trajectory} | 1 in {args.unanswered_every} unanswered | "
                      + " | ".join(f"{c.upper()} {e * 1e3:.3g} mm" for c, e in row.items()) + " |", flush=True)
        return 0
    runs = delay_study(settings, gain_sets, controllers, trajectories, [float(x) for x in args.payloads.split(",")],
                       delays, args.duration)
    print(markdown_table(runs))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({
            "command": "python -m pantograph_control.tools.delay_study " + " ".join(argv if argv is not None else sys.argv[1:]),
            "overlay": str(overlay), "design_delay_periods": design, "wall_time_s": round(time.perf_counter() - wall0, 1),
            "runs": [r.__dict__ for r in runs]}, indent=2) + "\n")
        print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
