"""Cost of the plant node's stepping path, with and without the live view, and of a payload change.

In one process, no DDS peers: a lockstep ``PlantNode`` driven by calling its force-command callback
with the answer to each state (a PD of a few us included), cases interleaved, best of ``--repeat``; a
``set_parameters(payload_kg)`` against the start point rebuilt in the same run; and the real-time plant
node alone on its timer for ``--realtime-seconds`` at 1 and 2 kHz physics (``behind``: 0 or 1 when the
deadline clock holds). Writes bench/results/plant_node.json, with the nominal ID call of the run.
"""

from __future__ import annotations

import os
import time

import numpy as np

from _common import bench_parser, id_call_us, ros_domain, ros_node, spin_for, write_result

HOLD_N = [-164.976, -199.040, 0.0]  # static holding force at the start point [N]
KP_N_M, KD_N_S_M = 3.0e5, 6.0e3


def _node(overrides: dict):
    """``(plant node, executor)`` with the parameter ``overrides`` (lockstep unless they say), as :func:`ros_node`."""
    from rclpy.parameter import Parameter

    from pantograph_control.nodes.plant_node import PlantNode

    params = [Parameter(name, value=value) for name, value in ({"clock_mode": "lockstep"} | overrides).items()]
    return ros_node(make=PlantNode, parameter_overrides=params)


def step_cost(rate_hz: float, steps: int) -> dict:
    """Wall and CPU time per step [us] of the node's command callback, live view at ``rate_hz``."""
    from pantograph_control.nodes import conversions as cv

    with _node({"visualization.rate_hz": rate_hz, "trajectory.name": "sine_20"}) as (node, _):
        hold, target = np.asarray(HOLD_N), node.config.initial_q_m
        per_step = np.empty(steps)
        cpu0, wall0 = time.process_time(), time.perf_counter()
        for k in range(steps):
            q, qd = node.plant.true_state()  # a PD holds the start point (the controller's part)
            force = hold + KP_N_M * (target - q) - KD_N_S_M * qd
            msg = cv.force_command_msg(node.loop.state_stamp_ns, force)
            t0 = time.perf_counter_ns()
            node._on_command(msg)
            per_step[k] = time.perf_counter_ns() - t0
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        assert node.loop.steps == steps and node.loop.failure is None
    return {"visualization_rate_hz": rate_hz, "steps": steps, "cpu_us_per_step": 1e6 * cpu / steps,
            "wall_us_per_step_mean": float(per_step.mean() * 1e-3),
            "wall_us_per_step_p50": float(np.median(per_step) * 1e-3),
            "wall_us_per_step_p99": float(np.percentile(per_step, 99) * 1e-3),
            "wall_us_per_step_max": float(per_step.max() * 1e-3), "loop_wall_s": wall}


def view_cost(steps: int = 6000) -> dict:
    """CPU time [us] of the live view per 1 kHz state: E recorded each state, a picture at 30 Hz with full
    2 s paths (the first 2 s only fill them and are not timed)."""
    with _node({"visualization.rate_hz": 30.0, "trajectory.name": "sine_20"}) as (node, _):
        view, q = node.view, node.config.initial_q_m
        path = np.array([0.855, -0.0145, 0.0]) + 0.03 * np.sin(np.arange(2000 + steps)[:, None] * [0.02, 0.01, 0.005])
        picture_ns, pictures, points = [], 0, 0
        cpu0 = 0.0
        for k in range(2000 + steps):
            if k == 2000:
                cpu0, pictures = time.process_time(), 0
            stamp = k * 1_000_000
            if k % 10 == 0:
                view.add_desired(stamp, path[k])
            t0 = time.perf_counter_ns()
            frame = view.observe(stamp, q, path[k])
            if frame is not None:
                node.pub_markers.publish(node._markers.fill(stamp, frame))
                pictures += 1
                points = len(frame.actual_path) + len(frame.desired_path) + len(frame.segments) + len(frame.sliders)
                if k >= 2000:
                    picture_ns.append(time.perf_counter_ns() - t0)
        cpu = time.process_time() - cpu0
    return {"mean_cpu_us_per_1khz_state": 1e6 * cpu / steps, "pictures": pictures,
            "picture_wall_us_p50": float(np.median(picture_ns) * 1e-3),
            "picture_wall_us_max": float(np.max(picture_ns) * 1e-3), "points_per_picture": points}


def payload_change_cost(trajectory: str, duration_s: float | None, changes: int = 5) -> dict:
    """Time [ms] of a payload change in the node, and of the same validation rebuilding the start point."""
    from rclpy.parameter import Parameter

    from pantograph_control.core.settings import Settings
    from pantograph_control.nodes.plant_node import build_plant_config

    overrides = {"trajectory.name": trajectory, "visualization.rate_hz": 0.0}
    if duration_s is not None:
        overrides[f"trajectories.{trajectory}.duration_s"] = float(duration_s)
    with _node(overrides) as (node, _):
        node_ms, rebuild_ms = [], []
        for k in range(changes):
            t0 = time.perf_counter()
            result = node.set_parameters([Parameter("payload_kg", value=float(1 + k % 3))])[0]
            node_ms.append(1e3 * (time.perf_counter() - t0))
            assert result.successful, result.reason
            document = node.params.document({"payload_kg": 2.0})
            t0 = time.perf_counter()
            build_plant_config(Settings.from_document(document))  # initial_position_m all zeros: trajectory rebuilt
            rebuild_ms.append(1e3 * (time.perf_counter() - t0))
    return {"trajectory": trajectory, "duration_s": duration_s, "set_parameters_ms": min(node_ms),
            "set_parameters_ms_max": max(node_ms), "baseline_rebuilding_start_point_ms": min(rebuild_ms)}


def realtime_clock(physics_hz: float, seconds: float) -> dict:
    """The real-time plant alone (braked: no controller) for ``seconds``: does simulated time keep wall time?"""
    with _node({"clock_mode": "realtime", "rates.physics_hz": physics_hz}) as (node, executor):
        start_ns = node.loop._epoch_ns
        cpu0 = time.process_time()
        spin_for(executor, seconds, timeout_sec=0.01)
        cpu = time.process_time() - cpu0
        elapsed_periods = (time.monotonic_ns() - start_ns) // node.config.period_ns
        counters, steps = dict(node.loop.counters), node.loop.steps
    dropped = counters["dropped_steps"]
    return {"physics_hz": physics_hz, "seconds": seconds, "steps": steps, "elapsed_periods": int(elapsed_periods),
            "behind_periods": int(elapsed_periods - steps - dropped), "late_ticks": counters["late_ticks"],
            "catch_up_steps": counters["catch_up_steps"], "dropped_steps": dropped,
            "backlog_drops": counters["backlog_drops"], "cpu_fraction": cpu / seconds}


def main(argv=None) -> int:
    parser = bench_parser(__doc__, "plant_node.json")
    parser.add_argument("--steps", type=int, default=3000, help="steps per case (1 kHz: simulated ms)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per case; the fastest (CPU time) is kept")
    parser.add_argument("--realtime-seconds", type=float, default=5.0,
                        help="wall time of each real-time clock run (1 and 2 kHz physics; 0: skip)")
    args = parser.parse_args(argv)
    id_us = id_call_us()
    ros_domain()
    runs = {0.0: [], 30.0: []}
    for _ in range(args.repeat):  # interleaved, so that a load change hits both cases alike
        for rate in runs:
            runs[rate].append(step_cost(rate, args.steps))
    steps = [min(rows, key=lambda r: r["cpu_us_per_step"]) for rows in runs.values()]
    payload = [payload_change_cost("sine_20", None), payload_change_cost("sine_6", 300.0)]
    view = min((view_cost() for _ in range(args.repeat)), key=lambda r: r["mean_cpu_us_per_1khz_state"])
    clock = [realtime_clock(hz, args.realtime_seconds) for hz in (1000.0, 2000.0)] if args.realtime_seconds > 0 else []

    load = os.getloadavg()[0]
    print(f"load average (1 min): {load:.2f} on {os.cpu_count()} CPUs; best of {args.repeat} by CPU time; "
          f"nominal ID call {id_us:.2f} us")
    print(f"{'view Hz':>8} {'CPU us/step':>12} {'wall p50':>9} {'wall p99':>9} {'wall max':>9}")
    for r in steps:
        print(f"{r['visualization_rate_hz']:8.0f} {r['cpu_us_per_step']:12.1f} {r['wall_us_per_step_p50']:9.1f} "
              f"{r['wall_us_per_step_p99']:9.1f} {r['wall_us_per_step_max']:9.1f}")
    difference = steps[1]["cpu_us_per_step"] - steps[0]["cpu_us_per_step"]
    print(f"step cost with the view at 30 Hz minus without: {difference:+.1f} us of CPU per step")
    print(f"live view alone: {view['mean_cpu_us_per_1khz_state']:.1f} us of CPU per 1 kHz state on average; one "
          f"picture ({view['points_per_picture']} points) built and published in {view['picture_wall_us_p50']:.0f} us "
          f"(p50), {view['picture_wall_us_max']:.0f} us (max), {view['pictures']} pictures")
    print(f"{'trajectory':>12} {'set payload ms':>15} {'baseline (rebuild) ms':>22}")
    for r in payload:
        name = r["trajectory"] + ("" if r["duration_s"] is None else f" {r['duration_s']:.0f} s")
        print(f"{name:>12} {r['set_parameters_ms']:15.2f} {r['baseline_rebuilding_start_point_ms']:22.2f}")
    if clock:
        print(f"real time, plant alone (braked), {args.realtime_seconds:.0f} s: step k due at epoch + k T")
        print(f"{'physics Hz':>10} {'steps':>6} {'periods':>8} {'behind':>7} {'late ticks':>10} {'catch-up':>9} "
              f"{'dropped':>8} {'CPU':>5}")
        for r in clock:
            print(f"{r['physics_hz']:10.0f} {r['steps']:6d} {r['elapsed_periods']:8d} {r['behind_periods']:7d} "
                  f"{r['late_ticks']:10d} {r['catch_up_steps']:9d} {r['dropped_steps']:8d} {r['cpu_fraction']:5.0%}")
    write_result(args.out, {"load_average_1min": load, "cpus": os.cpu_count(), "repeat": args.repeat,
                            "nominal_id_call_us": id_us, "step_cost": steps,
                            "step_cost_difference_cpu_us": difference, "view_parts": view,
                            "payload_change": payload, "realtime_clock": clock})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
