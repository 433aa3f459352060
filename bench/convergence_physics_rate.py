"""Convergence of the PyBullet plant with the physics rate (docs/real_plant.md).

A PD on slider positions with the lumped model as feed-forward tracks a 20 rad/s three-sine slider
trajectory at 1 kHz, the physics at 1, 2, 4, 8, 16 steps per period (``--controller``: a project
controller on sine_20 instead). Printed: max tracking error and RMS force per axis, the closure error,
wall time, the relative change when the physics rate doubles, the nominal ID call of the run. Writes
bench/results/convergence_physics_rate[_CONTROLLER][_uncorrected].json.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from _common import RESULTS, bench_parser, bench_settings, bench_trajectory, id_call_us, write_result
from pantograph_control.core.mechanism import PlantSettings
from pantograph_control.core.settings import Rates
from pantograph_sim.plant import Plant

#: Slider-space reference: centre [m] (the trajectories' home), amplitudes [m] per
#: component, components at 20, 10, 5 rad/s (the paper's "max frequency 20 rad/s").
CENTER_M = np.array([0.1487, 0.0031, 0.0])
AMPLITUDES_M = np.array([[0.006, 0.004, 0.003], [0.008, 0.006, 0.004], [0.012, 0.008, 0.004]])
OMEGAS_RAD_S = np.array([20.0, 10.0, 5.0])
RAMP_S = 0.25
DURATION_S = 1.5

KP_N_M = np.array([3.0e5, 3.0e5, 3.0e5])
KD_N_S_M = np.array([6.0e3, 6.0e3, 6.0e3])


def reference(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Desired slider position [m], velocity [m/s], acceleration [m/s^2] at t [s].

    ``q = c + w(t) A sin(omega t)`` with a quintic ramp ``w`` from 0 to 1 over RAMP_S.
    """
    s = min(1.0, t / RAMP_S)
    w = s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
    dw = (30.0 * s * s - 60.0 * s**3 + 30.0 * s**4) / RAMP_S if t < RAMP_S else 0.0
    ddw = (60.0 * s - 180.0 * s * s + 120.0 * s**3) / RAMP_S**2 if t < RAMP_S else 0.0
    sine = AMPLITUDES_M @ np.sin(OMEGAS_RAD_S * t)
    dsine = AMPLITUDES_M @ (OMEGAS_RAD_S * np.cos(OMEGAS_RAD_S * t))
    ddsine = AMPLITUDES_M @ (-OMEGAS_RAD_S**2 * np.sin(OMEGAS_RAD_S * t))
    return CENTER_M + w * sine, w * dsine + dw * sine, w * ddsine + 2.0 * dw * dsine + ddw * sine


def run(substeps: int, payload_kg: float, plant_settings: PlantSettings | None = None,
        feedforward: bool = True) -> dict:
    """One tracking run; ``feedforward`` adds the nominal inverse dynamics along the reference (as FFOPID does)."""
    from pantograph_control.core.dynamics import NominalModel
    from pantograph_control.core.mechanism import lump_masses

    settings = bench_settings()
    geometry, mechanism = settings.geometry, settings.mechanism
    nominal = NominalModel(lump_masses(mechanism, geometry), payload=payload_kg)
    rates = Rates(control_hz=1000.0, physics_hz=1000.0 * substeps)
    with Plant(geometry=geometry, mechanism=mechanism, rates=rates, plant=plant_settings,
               payload_kg=payload_kg) as plant:
        plant.reset(CENTER_M)
        steps = int(round(DURATION_S * 1000.0))
        errors = np.zeros((steps, 3))
        forces = np.zeros((steps, 3))
        closure = 0.0
        start = time.perf_counter()
        for k in range(steps):
            q, qd = plant.measure()
            q_des, qd_des, qdd_des = reference(k * 1e-3)
            model = nominal.inverse_dynamics(q_des, qd_des, qdd_des) if feedforward else nominal.gravity(q)
            forces[k] = model + KP_N_M * (q_des - q) + KD_N_S_M * (qd_des - qd)
            plant.step(forces[k])
            errors[k] = q_des - q
            closure = max(closure, plant.closure_error_m())
        wall = time.perf_counter() - start
    return {"substeps": substeps, "physics_hz": 1000.0 * substeps, "max_error_m": np.abs(errors).max(axis=0).tolist(),
            "rms_force_N": np.sqrt((forces**2).mean(axis=0)).tolist(), "max_closure_error_m": closure,
            "wall_per_sim_s": wall / DURATION_S}


def run_controller(substeps: int, payload_kg: float, controller: str = "ffopid", trajectory: str = "sine_20",
                   correction: bool = True) -> dict:
    """A closed-loop run of a project controller (``build_control_stack``, no estimator) on the PyBullet plant.

    The controller's nominal model assumes the payload of the config file (0 kg), as in the paper.
    """
    from dataclasses import replace

    from pantograph_control.core.closed_loop import run_closed_loop
    from pantograph_control.core.composition import build_control_stack

    settings = bench_settings()
    rate = settings.rates.control_hz
    settings = replace(settings, rates=Rates(control_hz=rate, physics_hz=rate * substeps),
                       plant=replace(settings.plant or PlantSettings(), staggered_correction=correction))
    stack = build_control_stack(settings, controller_type=controller, use_estimator=False)
    start = time.perf_counter()
    with Plant(settings, payload_kg=payload_kg) as plant:
        result = run_closed_loop(stack.controller, bench_trajectory(trajectory, settings), plant, rate)
    wall = time.perf_counter() - start
    if result.failure:
        raise RuntimeError(result.failure)
    m = result.metrics
    return {"substeps": substeps, "physics_hz": rate * substeps, "max_error_m": list(map(float, m.max_error_axis_m)),
            "max_ee_error_m": float(m.max_error_m), "rms_force_N": np.sqrt((result.f**2).mean(axis=0)).tolist(),
            "peak_force_N": list(map(float, m.peak_force_N)), "max_closure_error_m": float("nan"),
            "wall_per_sim_s": wall / float(result.t[-1] - result.t[0])}


def main(argv=None) -> int:
    parser = bench_parser(__doc__)
    parser.add_argument("--out", type=Path, default=None, help="result file (default: "
                        "bench/results/convergence_physics_rate[_CONTROLLER][_uncorrected].json)")
    parser.add_argument("--payload", type=float, nargs="+", default=[0.0, 4.0])
    parser.add_argument("--substeps", type=int, nargs="+", default=[1, 2, 4, 8, 16])
    parser.add_argument("--no-feedforward", action="store_true", help="PD + gravity only")
    parser.add_argument("--no-correction", action="store_true",
                        help="plant.staggered_correction off (PyBullet's raw first-order hold)")
    parser.add_argument("--controller", default=None, help="use a project controller (ffopid, ipid, nric) on the "
                        "config's sine_20 trajectory instead of the built-in PD; errors are end-effector errors")
    args = parser.parse_args(argv)
    id_us = id_call_us()
    print(f"nominal ID call {id_us:.2f} us")
    results = []
    for payload in args.payload:
        if args.controller:
            rows = [run_controller(n, payload, args.controller, correction=not args.no_correction)
                    for n in args.substeps]
            label = f"{args.controller} (config gains, sine_20, E errors)"
        else:
            plant_settings = PlantSettings(staggered_correction=not args.no_correction)
            rows = [run(n, payload, plant_settings, feedforward=not args.no_feedforward) for n in args.substeps]
            label = "PD + gravity" if args.no_feedforward else "nominal feed-forward + PD"
        print(f"\npayload {payload} kg: {label} tracking of a 20 rad/s three-sine slider trajectory, 1 kHz control")
        print(f"{'steps/ms':>8} {'max|e| x,y,z [um]':>28} {'RMS f x,y,z [N]':>26} {'closure [m]':>12} "
              f"{'wall/sim s':>10} {'max rel change vs 2x':>20}")
        for row, nxt in zip(rows, rows[1:] + [None]):
            change = ""
            if nxt is not None:
                rel_e = max(abs(a - b) / abs(b) for a, b in zip(row["max_error_m"], nxt["max_error_m"]))
                rel_f = max(abs(a - b) / max(abs(b), 1.0) for a, b in zip(row["rms_force_N"], nxt["rms_force_N"]))
                row |= {"rel_change_error_vs_double": rel_e, "rel_change_force_vs_double": rel_f}
                change = f"e {100 * rel_e:5.2f}% f {100 * rel_f:5.2f}%"
            e = " ".join(f"{1e6 * v:8.2f}" for v in row["max_error_m"])
            f = " ".join(f"{v:8.2f}" for v in row["rms_force_N"])
            print(f"{row['substeps']:>8} {e:>28} {f:>26} {row['max_closure_error_m']:12.2e} "
                  f"{row['wall_per_sim_s']:10.3f} {change:>20}")
            row["payload_kg"] = payload
            results.append(row)
    suffix = (f"_{args.controller}" if args.controller else "") + ("_uncorrected" if args.no_correction else "")
    write_result(args.out or RESULTS / f"convergence_physics_rate{suffix}.json",
                 {"reference": {"omegas_rad_s": OMEGAS_RAD_S.tolist(), "amplitudes_m": AMPLITUDES_M.tolist(),
                                "kp_N_m": KP_N_M.tolist(), "kd_N_s_m": KD_N_S_M.tolist()},
                  "nominal_id_call_us": id_us, "runs": results})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
