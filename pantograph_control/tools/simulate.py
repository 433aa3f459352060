"""``python -m pantograph_control.tools.simulate --controller ffopid --trajectory sine_20 --plant pybullet``: the
closed loop without ROS, on the nominal or PyBullet plant; prints the metrics. :func:`run_stack` is the one
closed-loop run of the tools (this CLI, the study, the robustness and delay studies)."""

from __future__ import annotations

import argparse
import sys
from typing import Callable, Sequence

from pantograph_control.core.closed_loop import NominalSimulatedPlant, run_closed_loop
from pantograph_control.core.schema import ConfigError
from pantograph_control.core.settings import require_payload_kg
from pantograph_control.core.kinematics import PantographKinematics, WorkspaceError
from pantograph_control.tools.arg_types import number
from pantograph_control.tools.config_args import add_config_argument, settings_from_args

__all__ = ["run_stack", "main"]


def run_stack(settings, stack, trajectory, plant=None, *, duration_s: float | None = None,
              payload_kg: float | None = None, noise_variance_m2: float | None = None, noise_seed: int | None = None,
              mechanism=None, wrap: Callable | None = None, settle_s: float = 0.0):
    """``run_closed_loop`` of ``stack`` (a ControlStack) on ``plant`` (default: the PyBullet plant of ``settings``,
    with ``payload_kg`` [kg], ``noise_variance_m2`` [m^2], ``noise_seed`` and ``mechanism`` overriding the file's);
    ``trajectory``: a name or a trajectory; ``wrap(plant)`` puts a perturbation (delay, payload change) around it."""
    from contextlib import nullcontext
    from dataclasses import replace

    from pantograph_control.core.mechanism import PlantSettings
    from pantograph_control.core.trajectories import make_trajectory

    kinematics = PantographKinematics(settings.geometry)
    if isinstance(trajectory, str):
        trajectory = make_trajectory(trajectory, settings.trajectories, kinematics)
    if plant is None:
        from pantograph_sim.plant import Plant

        noise = {k: v for k, v in (("noise_variance_m2", noise_variance_m2), ("noise_seed", noise_seed))
                 if v is not None}
        plant = Plant(settings, mechanism=mechanism, plant=replace(settings.plant or PlantSettings(), **noise),
                      payload_kg=payload_kg)
    with plant if hasattr(plant, "__exit__") else nullcontext(plant):
        return run_closed_loop(stack.controller, trajectory, plant if wrap is None else wrap(plant),
                               settings.rates.control_hz, duration_s, stack.estimator, kinematics, settle_s=settle_s,
                               force_limit_N=settings.actuators.force_limit_N,
                               payload_estimator=stack.payload_estimator)


def _parser() -> argparse.ArgumentParser:
    from pantograph_control.core.controllers import CONTROLLERS
    from pantograph_control.core.trajectories import TRAJECTORIES

    p = argparse.ArgumentParser(prog="python -m pantograph_control.tools.simulate",
                                description="Closed loop without ROS on the nominal or the PyBullet plant; "
                                            "prints the tracking metrics.")
    p.add_argument("--controller", default=None,
                   help=f"{', '.join(CONTROLLERS)} (default: controller.type of the config)")
    p.add_argument("--trajectory", default="sine_20", choices=list(TRAJECTORIES))
    p.add_argument("--payload", type=float, default=None, help="payload of the simulated robot [kg] (default: payload_kg)")
    p.add_argument("--model-payload", type=float, default=None,
                   help="payload assumed by the controller's nominal model [kg] (default: payload_kg of the config)")
    p.add_argument("--plant", default="nominal", choices=["nominal", "pybullet"],
                   help="simulated robot: the nominal lumped-mass model (RK4) or the PyBullet multibody plant")
    add_config_argument(p)
    p.add_argument("--noise-std", type=number(0.0, inclusive=True, unit="m"), default=0.0,
                   help="measured position noise std [m] (paper: 3.16e-5)")
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.add_argument("--estimator", nargs="?", const="config", default=None, metavar="TYPE",
                   help="feed the controller from a velocity estimator: measured, difference, kalman or "
                        "kalman_disturbance (no TYPE: estimator.type of the config)")
    p.add_argument("--settle", type=number(0.0, inclusive=True, unit="s"), default=0.0,
                   help="pre-roll on the start point [s]")
    p.add_argument("--duration", type=number(0.0, unit="s"), default=None,
                   help="simulated time [s] (default: the trajectory's)")
    p.add_argument("--substeps", type=number(1, inclusive=True, kind=int), default=None,
                   help="RK4 steps per control period of the nominal plant (default: rates)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Build everything from the config, run, print the metrics; 0, 1 if the plant failed during the run,
    2 for a configuration error (printed to stderr)."""
    from pantograph_control.core.composition import build_control_stack
    from pantograph_control.core.dynamics import NominalModel

    parser = _parser()
    args = parser.parse_args(argv)
    settings = settings_from_args(args, parser=parser)  # a bad --config exits 2 naming the file
    try:
        rate = settings.rates.control_hz
        # What the controller believes: model, controller and estimator from one builder.
        stack = build_control_stack(settings, controller_type=args.controller,
                                    use_estimator=args.estimator is not None,
                                    estimator_type=None if args.estimator in (None, "config") else args.estimator,
                                    model_payload_kg=None if args.model_payload is None
                                    else require_payload_kg(args.model_payload, "--model-payload"))
        payload = settings.payload_kg if args.payload is None else require_payload_kg(args.payload, "--payload")
        plant, plant_text = None, f"PyBullet plant ({settings.rates.physics_substeps} physics steps per period)"
        if args.plant == "nominal":
            truth = NominalModel.from_settings(settings)  # what the simulated robot carries
            truth.payload = payload
            substeps = settings.rates.physics_substeps if args.substeps is None else args.substeps
            plant = NominalSimulatedPlant(truth, rate, substeps, args.noise_std, seed=args.seed)
            plant_text = f"nominal plant ({substeps} RK4 steps per period)"
        result = run_stack(settings, stack, args.trajectory, plant, duration_s=args.duration, payload_kg=payload,
                           noise_variance_m2=args.noise_std**2, noise_seed=args.seed, settle_s=args.settle)
    except (ConfigError, WorkspaceError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{result.controller} on {result.trajectory}: {plant_text}, payload {payload:g} kg "
          f"(model {stack.model.payload:g} kg), {rate:g} Hz, noise std {args.noise_std:g} m, "
          f"estimator {getattr(stack.estimator, 'name', 'none')}")
    print(result.metrics.summary())
    if result.failure:
        print(f"FAILED: {result.failure}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
