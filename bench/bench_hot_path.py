"""The loop thread's work per tick and its side jobs, in microseconds and in nominal inverse-dynamics calls.

``python bench/bench_hot_path.py [--duration 5] [--ticks 4000] [--no-ros]``:

1. Without ROS (thread CPU): ``ControlLoop.step`` per controller and velocity source (the
   composed real-time configuration, sine_2), and the composed process's 20 Hz side jobs
   (``SetpointStream.window``, ``ControlLoop.screen``, ``ControlLoop.add_window``).
2. With ROS: :func:`hot_path_profile`, each hop of the composed process (``bench_realtime.py --profile`` too).

The unit is the nominal ID call timed in this run (issue 17's budgets: 35 calls a tick, 0.2 ms
for any side job). Writes ``bench/results/hot_path.json``.
"""

from __future__ import annotations

import contextlib
import gc
import os
import sys
import time
from dataclasses import replace
from pathlib import Path
from unittest import mock

import numpy as np

from _common import (CONFIG, ROOT, bench_parser, bench_settings, command_line, ros_domain, spin_for, summary,
                     write_result)


class _Hops:
    """Wall and thread-CPU samples per hop [ns], and the wrappers that take them."""

    def __init__(self):
        self.samples: dict[str, list[int]] = {}
        self.cpu_samples: dict[str, list[int]] = {}  # the same hops in the calling thread's CPU time
        self._gc_start: list[tuple[int, int]] = []

    def timed(self, hop, function):
        """``function`` wrapped to record its wall and thread CPU time as ``hop``."""
        samples, cpu_samples = self.samples, self.cpu_samples
        clock, thread_clock = time.perf_counter_ns, time.thread_time_ns

        def wrapper(*args, **kwargs):
            start, start_cpu = clock(), thread_clock()
            try:
                return function(*args, **kwargs)
            finally:
                cpu_samples.setdefault(hop, []).append(thread_clock() - start_cpu)
                samples.setdefault(hop, []).append(clock() - start)
        return wrapper

    def on_gc(self, phase, info):
        """A ``gc.callbacks`` entry: each collection is a side job of the loop's thread."""
        if phase == "start":
            self._gc_start.append((time.perf_counter_ns(), time.thread_time_ns()))
        elif self._gc_start:
            wall, cpu_ns = self._gc_start.pop()
            hop = f"side job: garbage collection (generation {info['generation']})"
            self.samples.setdefault(hop, []).append(time.perf_counter_ns() - wall)
            self.cpu_samples.setdefault(hop, []).append(time.thread_time_ns() - cpu_ns)


def _patch(hops: _Hops, id_on_loop_thread: list, patches: contextlib.ExitStack) -> None:
    """Wrap the loop's methods in timers until ``patches`` closes."""
    import pantograph_control.nodes.conversions as cv
    from pantograph_control.core.settings import TABLE1_MASSES
    from pantograph_control.core.control_loop import ControlLoop
    from pantograph_control.core.dynamics import NominalModel
    from pantograph_control.nodes.controller_node import ControllerNode
    from pantograph_control.nodes.plant_node import PlantNode
    from pantograph_control.nodes.trajectory_node import TrajectoryNode
    from pantograph_sim.plant import Plant
    from pantograph_sim.plant_loop import PlantLoop

    patched = {
        (PlantLoop, "tick"): "plant loop tick (catch-up steps, state)",
        (PlantLoop, "advance"): "plant advance (step with the answer)",
        (ControllerNode, "on_plant_state"): "controller (state handed over -> command out)",
        (ControlLoop, "step"): "controller tick (ControlLoop.step)",
        (Plant, "step"): "plant step (one control period of physics)",
        (cv.JointStateWriter, "state"): "state message build",
        (cv.JointStateWriter, "command"): "command message build",
        (PlantNode, "apply_command"): "command apply (in process)",
        # Not on the loop's path, but on its thread in one process: a window every 1 / publish_hz.
        (TrajectoryNode, "_on_timer"): "trajectory window build and hand-over (20 Hz)",
        (ControllerNode, "on_window"): "trajectory window handed to the controller (20 Hz)",
    }
    # Side jobs of the executor thread (the loop's GIL): diagnostics, and the collector's passes.
    for node_class in (ControllerNode, PlantNode, TrajectoryNode):
        patched[(node_class, "_publish_diagnostics")] = f"side job: {node_class.__name__} diagnostics"
    on_tick = PlantNode._on_tick
    id_model = NominalModel(TABLE1_MASSES, payload=4.0)
    id_args = ([0.1, 0.02, 0.01], [0.1, 0.2, -0.1], [1.0, 2.0, 3.0], np.empty(3))
    ticks = [0]

    def tick_with_lateness(node):
        now = time.monotonic_ns()
        hops.samples.setdefault("timer lateness (deadline -> plant tick)", []).append(node.loop.lateness_ns(now))
        try:
            return on_tick(node)
        finally:
            ticks[0] += 1
            if ticks[0] % 50 == 0:  # the unit, as the ticks see it
                start = time.thread_time_ns()
                for _ in range(10):
                    id_model.inverse_dynamics(*id_args[:3], out=id_args[3])
                id_on_loop_thread.append((time.thread_time_ns() - start) / 10)

    patches.enter_context(mock.patch.object(PlantNode, "_on_tick", hops.timed(
        "plant tick (timer callback, all of it)", tick_with_lateness)))
    for (owner, name), hop in patched.items():
        patches.enter_context(mock.patch.object(owner, name, hops.timed(hop, getattr(owner, name))))


def _run_composed(hops: _Hops, config: Path, duration_s: float, trajectory: str) -> float:
    """The three nodes in this process in real time for ``duration_s``, then the parameter builds; CPU [s]."""
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor

    from pantograph_control.nodes.composed import close_loop_in_process
    from pantograph_control.nodes.controller_node import ControllerNode
    from pantograph_control.nodes.plant_node import PlantNode
    from pantograph_control.nodes.runtime import prepare_realtime_process
    from pantograph_control.nodes.trajectory_node import TrajectoryNode

    context = Context()
    args = ["--ros-args", "--params-file", str(config), "--params-file", str(ROOT / "config" / "realtime.yaml"),
            "-p", "clock_mode:=realtime", "-p", f"trajectory.name:={trajectory}"]
    rclpy.init(context=context, args=args)
    nodes = []
    try:
        nodes = [factory(context=context, namespace="bench_profile")
                 for factory in (ControllerNode, TrajectoryNode, PlantNode)]
        controller, _, plant = nodes
        close_loop_in_process(nodes)  # as pantograph_composed
        prepare_realtime_process()  # as run_nodes: GIL switch interval, start-up objects frozen
        gc.callbacks.append(hops.on_gc)
        plant.pub_state.publish = hops.timed("state publish", plant.pub_state.publish)
        plant.pub_ee.publish = hops.timed("end-effector publish", plant.pub_ee.publish)
        controller.pub_force.publish = hops.timed("command publish", controller.pub_force.publish)
        executor = EventsExecutor(context=context)
        for node in nodes:
            executor.add_node(node)
        end = time.monotonic() + 1.0 + duration_s  # the trajectory starts start_delay_s (1 s) in
        spin_for(executor, 1.5)
        hops.samples.clear()  # the start-up's
        spin_for(executor, end - time.monotonic())
        cpu = os.times()
        gc.callbacks.remove(hops.on_gc)
        executor.shutdown(timeout_sec=1.0)
        # What a parameter change builds on the executor thread (the callbacks' validation and stacks).
        for what, node in (("controller stack", controller), ("trajectory configuration", nodes[1])):
            for _ in range(5):
                hops.timed(f"side job: parameter change, {what} build", node.params.build)()
    finally:
        for node in reversed(nodes):  # the plant (its clock thread) first, as pantograph_composed
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    return cpu.user + cpu.system


def hot_path_profile(config: Path, duration_s: float = 5.0, trajectory: str = "sine_2") -> dict:
    """Each hop of the real-time loop per tick, median, p99 and max [us] and in nominal ID calls.

    The three nodes in this process on one EventsExecutor in real time (config + config/realtime.yaml),
    the loop closed in the process as ``pantograph_composed`` does, each hop in a timing wrapper (about
    1 us). The sum of the medians is the loop's own cost.
    """
    from pantograph_control.core.loop_health import measure_nominal_id_call_ns

    hops = _Hops()
    id_on_loop_thread: list[float] = []  # [ns per call] on the loop's thread, between its ticks
    with contextlib.ExitStack() as patches:
        _patch(hops, id_on_loop_thread, patches)
        id_before = measure_nominal_id_call_ns(8000, time.perf_counter_ns)  # wall time, as the hops
        cpu_s = _run_composed(hops, config, duration_s, trajectory)
    id_quiet_ns = float(np.median([id_before, measure_nominal_id_call_ns(8000, time.perf_counter_ns)]))
    # The unit: the ID call timed on the loop's thread during the run (the machine state of the hops).
    id_ns = float(np.median(id_on_loop_thread)) if id_on_loop_thread else id_quiet_ns
    rows = {}
    for hop, v in hops.samples.items():
        if not v:
            continue
        row = summary(v, "us", 1e-3, 1)
        if hops.cpu_samples.get(hop):
            row |= summary(hops.cpu_samples[hop], "us", 1e-3, 1, prefix="cpu_")
        row |= {f"{key[:-3]}_id_calls": round(row[key] * 1e3 / id_ns, 1) for key in list(row) if key.endswith("_us")}
        rows[hop] = row
    return {"duration_s": duration_s, "trajectory": trajectory, "nominal_id_call_us": round(id_ns * 1e-3, 2),
            "nominal_id_call_quiet_us": round(id_quiet_ns * 1e-3, 2), "hops": rows, "process_cpu_s": round(cpu_s, 2)}


def print_hot_path(profile: dict) -> None:
    """The hops (per tick) and side jobs of :func:`hot_path_profile`, in us and in nominal ID calls."""
    id_us = profile["nominal_id_call_us"]
    print(f"hot path, composed process ({profile['duration_s']} s; nominal ID call {id_us} us on the loop's thread "
          f"in this run, {profile.get('nominal_id_call_quiet_us')} us before/after it; wall / thread CPU):")
    print(f"  {'hop':58s} {'n':>6s} {'median us':>10s} {'p99 us':>9s} {'max us':>9s} {'cpu med':>8s} "
          f"{'median ID':>9s} {'p99 ID':>8s} {'max ID':>8s}")
    for hop, row in sorted(profile["hops"].items(), key=lambda item: item[0].startswith("side job")):
        print(f"  {hop[:58]:58s} {row['n']:6d} {row['median_us']:10.1f} {row['p99_us']:9.1f} {row['max_us']:9.1f} "
              f"{row.get('cpu_median_us', float('nan')):8.1f} {row['median_id_calls']:9.1f} "
              f"{row['p99_id_calls']:8.1f} {row['max_id_calls']:8.1f}")
    side = {hop: row["max_us"] for hop, row in profile["hops"].items()
            if hop.startswith("side job") or "(20 Hz)" in hop}
    if side:
        worst = max(side, key=side.get)
        print(f"  longest side job: {worst}, {side[worst]} us ({side[worst] / id_us:.1f} ID calls)")


CASES = (("ffopid", "measured"), ("ipid", "measured"), ("nric", "measured"), ("ffopid", "kalman"),
         ("ffopid", "kalman_disturbance"))


def _settings(controller: str, estimator: str):
    """config/pantograph.yaml + config/realtime_composed.yaml, as the composed process layers them."""
    s = bench_settings("config/realtime_composed.yaml")
    return replace(s, controller=replace(s.controller, type=controller), estimator=replace(s.estimator, type=estimator),
                   clock_mode="realtime", trajectory=replace(s.trajectory, name="sine_2"))


def _stats(ns, id_ns: float) -> dict:
    row = summary(ns, "us", 1e-3)
    row |= {f"{key[:-3]}_id_calls": row[key] * 1e3 / id_ns for key in list(row) if key.endswith("_us")}
    return {key: round(value, 2) if isinstance(value, float) else value for key, value in row.items()}


def controller_side(ticks: int) -> dict:
    """``ControlLoop.step`` and the window side jobs along sine_2 in real time, per case (thread CPU).

    The nominal ID call is timed between the ticks (a batch of 20 every 10 ticks), so that the
    unit sees the same machine state as the figures it divides, on a shared machine too.
    """
    from pantograph_control.core.control_loop import ControlLoop, build_controller_config
    from pantograph_control.core.loop_health import measure_nominal_id_call_ns
    from pantograph_control.core.setpoint_stream import SetpointStream, build_trajectory_config

    clock = time.thread_time_ns
    out = {}
    for controller, estimator in CASES:
        settings = _settings(controller, estimator)
        loop = ControlLoop(build_controller_config(settings), hold_when_uncovered=True)
        trajectory = build_trajectory_config(settings)
        stream = SetpointStream(trajectory, lockstep=False)
        stream.epoch_ns = 0
        every = int(round(1000.0 / trajectory.publish_hz))
        times = {"ControlLoop.step": [], "side job: window build (SetpointStream.window)": [],
                 "side job: window screen (ControlLoop.screen, outside the lock)": [],
                 "side job: window merge (ControlLoop.add_window, under the lock)": []}
        rng = np.random.default_rng(1)
        q = qd = None
        start_tick = int(1.0 / (trajectory.period_ns * 1e-9))  # 1 s in: the motion is under way
        id_calls = []
        for k in range(start_tick, start_tick + ticks):
            if k % 10 == 0:
                id_calls.append(measure_nominal_id_call_ns(20, clock))
            if k % every == 0 or q is None:
                t0 = clock()
                window = stream.window(k)
                t1 = clock()
                screened = loop.screen(window)
                t2 = clock()
                loop.add_window(screened)
                t3 = clock()
                for name, value in zip(list(times)[1:], (t1 - t0, t2 - t1, t3 - t2)):
                    times[name].append(value)
            if q is None:
                q, qd = np.array(window.q[0]), np.array(window.qd[0])
            t0 = clock()
            step = loop.step(k * trajectory.period_ns, q, qd)
            times["ControlLoop.step"].append(clock() - t0)
            # The robot a little off the setpoint, as measured (the tick's cost does not depend on it).
            q = step.desired.q_m + rng.normal(0.0, 1e-6, 3)
            qd = np.array(step.desired.qd_m_s)
        id_ns = float(np.median(id_calls))
        out[f"{controller} + {estimator}"] = {"nominal_id_call_us": round(id_ns * 1e-3, 3),
                                              **{name: _stats(v[len(v) // 10:], id_ns) for name, v in times.items()}}
    return out


def main(argv=None) -> int:
    parser = bench_parser(__doc__, "hot_path.json")
    parser.add_argument("--ticks", type=int, default=4000, help="control ticks per case without ROS")
    parser.add_argument("--duration", type=float, default=5.0, help="seconds of the composed ROS profile")
    parser.add_argument("--no-ros", action="store_true", help="only the part without ROS")
    args = parser.parse_args(argv)
    ros_domain()
    result = {"command": command_line("bench_hot_path.py", argv),
              "cpu_count": os.cpu_count(), "load_average_before": os.getloadavg()}
    result["controller_side"] = controller_side(args.ticks)
    print("controller side without ROS (thread CPU; median / p99 / max, us and nominal ID calls):")
    for case, rows in result["controller_side"].items():
        print(f"  {case} (ID call {rows['nominal_id_call_us']} us)")
        for name, row in rows.items():
            if isinstance(row, dict):
                print(f"    {name:62s} {row['median_us']:7.1f} {row['p99_us']:7.1f} {row['max_us']:7.1f} us   "
                      f"{row['median_id_calls']:5.1f} {row['p99_id_calls']:5.1f} {row['max_id_calls']:5.1f} ID")
    if not args.no_ros:
        result["hot_path_profile"] = hot_path_profile(CONFIG, args.duration)
        print_hot_path(result["hot_path_profile"])
    result["load_average_after"] = os.getloadavg()
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
