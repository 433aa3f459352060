"""Wall time of the PyBullet plant per simulated second (docs/real_plant.md).

A 1 kHz control loop (a PD on slider positions with constant gravity
feed-forward, standing in for the controller) holds the plant while it tracks
a 20 rad/s slider sine; the physics runs at 1, 2, 4, 8 steps per control
period. Printed per substep count: wall and CPU time per simulated second,
real-time factors, time per control period and per physics step (best of
--repeat runs by CPU time: the machine is shared). Writes bench/results/plant.json.

Usage: python bench/bench_plant.py [--seconds 2.0] [--substeps 1 2 4 8]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pantograph_control.core.config import Rates  # noqa: E402
from pantograph_sim.plant import Plant  # noqa: E402
from pantograph_sim.urdf import load_sections  # noqa: E402

CENTER_M = np.array([0.1487, 0.0031, 0.0])
AMPLITUDE_M = np.array([0.006, 0.008, 0.012])
OMEGA_RAD_S = 20.0
KP_N_M, KD_N_S_M = 3.0e5, 6.0e3
#: Static holding force at CENTER_M [N] (lumped-model gravity; constant feed-forward).
GRAVITY_FF_N = np.array([-164.976, -199.040, 0.0])


def bench(substeps: int, seconds: float, payload_kg: float = 4.0) -> dict:
    geometry, mechanism = load_sections()
    rates = Rates(control_hz=1000.0, physics_hz=1000.0 * substeps)
    with Plant(geometry=geometry, mechanism=mechanism, rates=rates, payload_kg=payload_kg) as plant:
        plant.reset(CENTER_M)
        steps = int(round(seconds * 1000.0))
        start = time.perf_counter()
        cpu_start = time.process_time()
        for k in range(steps):
            t = k * 1e-3
            q, qd = plant.measure()
            q_des = CENTER_M + AMPLITUDE_M * math.sin(OMEGA_RAD_S * t)
            qd_des = AMPLITUDE_M * OMEGA_RAD_S * math.cos(OMEGA_RAD_S * t)
            plant.step(GRAVITY_FF_N + KP_N_M * (q_des - q) + KD_N_S_M * (qd_des - qd))
        wall = time.perf_counter() - start
        cpu = time.process_time() - cpu_start
        closure = plant.closure_error_m()
    per_sim_s = wall / seconds
    return {
        "substeps": substeps,
        "physics_hz": 1000.0 * substeps,
        "wall_s_per_sim_s": per_sim_s,
        "cpu_s_per_sim_s": cpu / seconds,
        "real_time_factor": 1.0 / per_sim_s,
        "real_time_factor_cpu": seconds / cpu,
        "us_per_control_period": 1e6 * wall / steps,
        "us_per_physics_step": 1e6 * wall / (steps * substeps),
        "final_closure_error_m": closure,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per case")
    parser.add_argument("--substeps", type=int, nargs="+", default=[1, 2, 4, 8])
    parser.add_argument("--repeat", type=int, default=3, help="runs per case; the fastest (CPU time) is kept")
    args = parser.parse_args(argv)
    # Best of --repeat runs: the machine is shared, and the least disturbed run is the cost.
    rows = [min((bench(n, args.seconds) for _ in range(args.repeat)), key=lambda r: r["cpu_s_per_sim_s"])
            for n in args.substeps]
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    print(f"load average (1 min): {load:.2f} on {os.cpu_count()} CPUs; best of {args.repeat} by CPU time")
    print(f"{'physics Hz':>10} {'wall/sim s':>10} {'CPU/sim s':>10} {'x real time':>11} {'x (CPU)':>8} {'us/period':>10} {'us/phys step':>12}")
    for r in rows:
        print(f"{r['physics_hz']:10.0f} {r['wall_s_per_sim_s']:10.3f} {r['cpu_s_per_sim_s']:10.3f} {r['real_time_factor']:11.2f} "
              f"{r['real_time_factor_cpu']:8.2f} {r['us_per_control_period']:10.1f} {r['us_per_physics_step']:12.1f}")
    out = ROOT / "bench" / "results" / "plant.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count()},
        "load_average_1min": load, "repeat": args.repeat,
        "control_hz": 1000.0, "payload_kg": 4.0, "seconds": args.seconds, "runs": rows}, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
