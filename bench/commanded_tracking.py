"""Tracking error of commanded motions on the PyBullet plant, in process (``run_closed_loop``, no nodes).

Two commands to the ``commanded`` trajectory at t = 0, each run by FFOPID, NRIC and IPID with the
package's settings (estimator and gains of config/pantograph.yaml, default ``motion.*`` limits):

* ``waypoints``: a 3-waypoint slider-space JointTrajectory, positions only (the C2 spline), at 0.4, 0.8, 1.2 s;
* ``goal_0.1m``: a 0.1 m end-effector goal (minimum jerk, 0.375 s at 0.5 m/s).

Prints and saves ``bench/results/commanded_tracking.json``: the max and RMS end-effector error [mm] over the
motion plus 0.2 s, the run's thread CPU time, and the thread CPU time of accepting each command (building and
checking its whole path: what the trajectory node's callback spends), each also in the machine-independent unit
of nominal inverse-dynamics calls timed in the same run. Goal: FFOPID max error <= 0.05 mm on the 0.1 m goal.

Run from the repository root: ``python bench/commanded_tracking.py`` (a few seconds at idle).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from pantograph_control.core.closed_loop import run_closed_loop
from pantograph_control.core.commands import MotionCommander
from pantograph_control.core.composition import build_control_stack
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.settings import load_settings
from pantograph_control.core.trajectories import make_trajectory
from pantograph_sim.plant import Plant

RESULTS = Path(__file__).resolve().parent / "results" / "commanded_tracking.json"
NAMES = ("slider_x", "slider_y", "slider_z")
CONTROLLERS = ("ffopid", "nric", "ipid")
TAIL_S = 0.2


def commanded(settings, command: str):
    """The commanded trajectory with ``command`` accepted at t = 0."""
    kinematics = PantographKinematics(settings.geometry)
    trajectory = make_trajectory("commanded", settings.trajectories, kinematics)
    commander = MotionCommander(trajectory, kinematics, settings.motion, NAMES)
    q0 = trajectory.start.q_m
    if command == "waypoints":
        commander.joint_trajectory(0.0, None, NAMES, [0.4, 0.8, 1.2],
                                   [q0 + [0.01, 0.01, 0.0], q0 + [0.015, 0.0, 0.015], q0])
    else:
        E0 = np.asarray(settings.trajectories.commanded.start_m)
        commander.goal(0.0, None, E0 + [0.06, 0.0, 0.08])  # |delta| = 0.1 m
    return trajectory, commander.end_s


def nominal_id_call_s() -> float:
    """Median thread time of one nominal inverse-dynamics call [s], now (the unit of the ID-call figures)."""
    from pantograph_control.core.loop_health import measure_nominal_id_call_ns

    return measure_nominal_id_call_ns(6000) * 1e-9


def acceptance_s(settings, command: str, repeats: int = 21) -> float:
    """Median thread CPU time of building the trajectory and accepting ``command`` [s]."""
    samples = []
    for _ in range(repeats):
        t0 = time.thread_time_ns()
        commanded(settings, command)
        samples.append((time.thread_time_ns() - t0) * 1e-9)
    return float(np.median(samples))


def main() -> dict:
    settings = load_settings()
    id_call_s = nominal_id_call_s()
    acceptance = {command: acceptance_s(settings, command) for command in ("waypoints", "goal_0.1m")}
    for command, cpu_s in acceptance.items():
        print(f"accepting {command}: {cpu_s * 1e3:.3f} ms thread CPU = {cpu_s / id_call_s:.0f} ID calls")
    rows = []
    for command in ("waypoints", "goal_0.1m"):
        for name in CONTROLLERS:
            trajectory, end_s = commanded(settings, command)
            stack = build_control_stack(settings, controller_type=name)
            with Plant(settings) as plant:
                t0 = time.thread_time_ns()
                result = run_closed_loop(stack.controller, trajectory, plant, settings.rates.control_hz,
                                         duration_s=end_s + TAIL_S, estimator=stack.estimator)
                cpu_s = (time.thread_time_ns() - t0) * 1e-9
            m = result.metrics
            rows.append({"command": command, "controller": name, "motion_s": round(end_s, 6),
                         "max_error_mm": m.max_error_m * 1e3, "rms_error_mm": m.rms_error_m * 1e3,
                         "run_thread_cpu_s": cpu_s, "run_id_calls": cpu_s / id_call_s,
                         "failure": result.failure})
            print(f"{command:10s} {name:7s} motion {end_s:.3f} s  max {m.max_error_m * 1e3:.4f} mm  "
                  f"rms {m.rms_error_m * 1e3:.4f} mm  run {cpu_s:.2f} s CPU = {cpu_s / id_call_s:.3g} ID calls")
    report = {"nominal_id_call_us": id_call_s * 1e6,
              "acceptance": {c: {"thread_cpu_ms": v * 1e3, "id_calls": v / id_call_s} for c, v in acceptance.items()},
              "limits": {"max_speed_m_s": settings.motion.max_speed_m_s,
              "max_acceleration_m_s2": settings.motion.max_acceleration_m_s2}, "rows": rows}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    print(f"nominal inverse dynamics {id_call_s * 1e6:.2f} us/call; saved {RESULTS}")
    return report


if __name__ == "__main__":
    main()
