"""Cost of the PyBullet plant per control period (docs/real_plant.md, "Speed").

A 1 kHz PD with gravity feed-forward holds the plant, carrying 4 kg, on a 20 rad/s slider sine; per
period the plant does what the real-time plant loop asks (``measure``, ``step``, ``end_effector``). Per
physics rate (``--substeps``) and solver setting (``--solver``): thread CPU per period, split into
PyBullet's stepping and the Python around it, in us and in nominal ID calls of the same run, the
closure gap and the largest E difference from the rate's first setting. Best of ``--repeat``
interleaved runs; ``--baseline REV`` also times the plant of git revision REV. Writes bench/results/plant.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import math
import os
import subprocess
import tempfile
import time

import numpy as np

from _common import ROOT, bench_parser, bench_settings, id_call_us, machine, write_result
from pantograph_control.core.settings import Rates
from pantograph_sim import plant as plant_module

CENTER_M = np.array([0.1487, 0.0031, 0.0])
AMPLITUDE_M = np.array([0.006, 0.008, 0.012])
OMEGA_RAD_S = 20.0
KP_N_M, KD_N_S_M = 3.0e5, 6.0e3
#: Static holding force at CENTER_M [N] (lumped-model gravity; constant feed-forward).
GRAVITY_FF_N = np.array([-164.976, -199.040, 0.0])
PAYLOAD_KG = 4.0


def load_revision(rev: str):
    """The ``pantograph_sim.plant`` module of git revision ``rev`` (imported from ``git show``)."""
    source = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:pantograph_sim/plant.py"],
                            check=True, capture_output=True, text=True).stdout
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as handle:
        handle.write(source)
    try:
        spec = importlib.util.spec_from_file_location(f"plant_at_{rev}", handle.name)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        os.unlink(handle.name)
    return module


def parse_solver(text: str) -> tuple[int, int, float]:
    """``ITERATIONS,INNER,THRESHOLD`` -> (solver_iterations, inner_iterations, solver_residual_threshold)."""
    try:
        iterations, inner, threshold = text.split(",")
        return int(iterations), int(inner), float(threshold)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--solver wants ITERATIONS,INNER,THRESHOLD, got {text!r}") from None


def _pd_force(k: int, q, qd) -> np.ndarray:
    t = k * 1e-3
    q_des = CENTER_M + AMPLITUDE_M * math.sin(OMEGA_RAD_S * t)
    qd_des = AMPLITUDE_M * OMEGA_RAD_S * math.cos(OMEGA_RAD_S * t)
    return GRAVITY_FF_N + KP_N_M * (q_des - q) + KD_N_S_M * (qd_des - qd)


def bench(substeps: int, solver: tuple[int, int, float], seconds: float, module=plant_module) -> dict:
    """One run: per-period thread CPU of the plant's calls, its PyBullet share, closure and E trace.

    The loop's thread CPU is read once around the whole run (a read costs microseconds here); the
    loop's own work (the PD, the records) is timed again without the plant and subtracted. The
    Python around PyBullet is the same calls with the same forces once more, ``stepSimulation``
    made a no-op; the physics is the difference.
    """
    iterations, inner, threshold = solver
    settings = dataclasses.replace(module.PlantSettings(), solver_iterations=iterations, inner_iterations=inner,
                                   solver_residual_threshold=threshold)
    rates = Rates(control_hz=1000.0, physics_hz=1000.0 * substeps)
    steps = int(round(seconds * 1000.0))
    measured = np.empty((steps, 2, 3))
    forces = np.empty((steps, 3))
    trace = np.empty((steps, 3))
    with module.Plant(geometry=bench_settings().geometry, mechanism=bench_settings().mechanism, plant=settings,
                      rates=rates, payload_kg=PAYLOAD_KG) as plant:
        plant.reset(CENTER_M)
        start = time.thread_time_ns()
        for k in range(steps):
            q, qd = measured[k] = plant.measure()
            forces[k] = force = _pd_force(k, q, qd)
            plant.step(force)
            trace[k] = plant.end_effector()
        loop_ns = time.thread_time_ns() - start
        closure = plant.closure_error_m()
        plant.reset(CENTER_M)
        plant._p.stepSimulation = lambda: None  # the client's cached attribute: this plant only
        start = time.thread_time_ns()
        for k in range(steps):
            plant.measure()
            plant.step(forces[k])
            plant.end_effector()
        python_ns = time.thread_time_ns() - start
    start = time.thread_time_ns()
    for k in range(steps):  # the first loop without the plant
        q, qd = measured[k] = measured[k]
        forces[k] = _pd_force(k, q, qd)
        trace[k] = trace[k]
    plant_ns = loop_ns - (time.thread_time_ns() - start)
    return {
        "substeps": substeps, "physics_hz": 1000.0 * substeps, "solver_iterations": iterations,
        "inner_iterations": inner, "solver_residual_threshold": threshold,
        "cpu_us_per_period": plant_ns / steps / 1e3, "physics_us_per_period": (plant_ns - python_ns) / steps / 1e3,
        "python_us_per_period": python_ns / steps / 1e3, "final_closure_error_m": closure, "_trace": trace,
    }


def main(argv=None) -> int:
    parser = bench_parser(__doc__, "plant.json")
    parser.add_argument("--seconds", type=float, default=1.5, help="simulated seconds per run")
    parser.add_argument("--substeps", type=int, nargs="+", default=[1, 2], help="physics steps per 1 ms period")
    default = bench_settings().plant
    config_solver = (default.solver_iterations, default.inner_iterations, default.solver_residual_threshold)
    parser.add_argument("--solver", type=parse_solver, nargs="+", default=None,
                        help="ITERATIONS,INNER,THRESHOLD settings; the first is the reference of the E "
                             "difference (default: the config's, the real-time overlays' threshold 1e-7, "
                             "and 20 iterations)")
    parser.add_argument("--repeat", type=int, default=3, help="interleaved runs per case; the fastest is kept")
    parser.add_argument("--baseline", metavar="REV", help="also time the plant of this git revision")
    args = parser.parse_args(argv)
    solvers = args.solver or list(dict.fromkeys([config_solver, (*config_solver[:2], 1e-7), (20, *config_solver[1:])]))
    baseline = load_revision(args.baseline) if args.baseline else None
    cases = [(n, s, plant_module, "") for n in args.substeps for s in solvers]
    if baseline is not None:
        cases = [(n, solvers[0], baseline, args.baseline) for n in args.substeps] + cases
    best: dict[int, dict] = {}
    id_us = []
    for _ in range(args.repeat):  # interleaved: a burst of load spreads over all the cases
        id_us.append(id_call_us(8000))
        for i, (n, solver, module, rev) in enumerate(cases):
            row = bench(n, solver, args.seconds, module)
            if i not in best or row["cpu_us_per_period"] < best[i]["cpu_us_per_period"]:
                best[i] = {**row, "code": rev or "this checkout"}
    id_us.append(id_call_us(8000))
    unit = float(np.median(id_us))
    rows = [best[i] for i in range(len(cases))]
    for row in rows:
        reference = next(r for r in rows if r["substeps"] == row["substeps"] and r["code"] == "this checkout")
        row["max_ee_difference_m"] = float(np.abs(row["_trace"] - reference["_trace"]).max())
        for key in ("cpu", "physics", "python"):
            row[f"{key}_id_calls_per_period"] = row[f"{key}_us_per_period"] / unit
    load = os.getloadavg()[0]
    print(f"nominal inverse-dynamics call: {unit:.2f} us (median of {len(id_us)} timings in this run: "
          f"{', '.join(f'{v:.2f}' for v in id_us)}); load average {load:.2f} on {os.cpu_count()} CPUs; "
          f"best of {args.repeat} by CPU time")
    print(f"{'code':>13} {'phys Hz':>7} {'solver':>12} {'CPU us/period':>13} {'= ID calls':>10} "
          f"{'physics us':>10} {'Python us':>9} {'closure m':>13} {'E diff m':>9}")
    for r in rows:
        solver = f"{r['solver_iterations']},{r['inner_iterations']},{r['solver_residual_threshold']:g}"
        print(f"{r['code']:>13} {r['physics_hz']:7.0f} {solver:>12} {r['cpu_us_per_period']:13.1f} "
              f"{r['cpu_id_calls_per_period']:10.1f} {r['physics_us_per_period']:10.1f} "
              f"{r['python_us_per_period']:9.1f} {r['final_closure_error_m']:13.2e} {r['max_ee_difference_m']:9.1e}")
    write_result(args.out, {
        "benchmark": "bench/bench_plant.py",
        "machine": machine(),
        "load_average_1min": load, "repeat": args.repeat, "id_call_us": unit, "id_call_us_samples": id_us,
        "control_hz": 1000.0, "payload_kg": PAYLOAD_KG, "seconds": args.seconds,
        "runs": [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
