"""The Foxglove live view's cost: its CPU at 30 Hz, and the real-time loop with the view off and on.

``python bench/bench_view.py --duration 10``, in one run (docs/view.md, "Cost"): 1. a scene (built and
encoded) and a series sample, thread CPU in this process and in nominal ID calls; 2. the view node's
input path fed 1 s of serialized 1 kHz states and errors (``ViewNode.offer``); 3. the view process
beside the three lockstep nodes; 4. the view process fed by this process at 1 kHz and 100 Hz
(``--before DIR``: that tree's view too); 5. ``bench_realtime.realtime_system`` (variant ``realtime``)
with the view off, then on: the loop's figures and the view's CPU share (target <= 5 %).
Writes ``bench/results/view.json``.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from _common import (CONFIG, bench_parser, id_call_us, median_thread_cpu_ns, process_cpu_s, ros_node, spin_for,
                     write_result)

TARGET_CPU_SHARE = 0.05


def in_process_costs(repeats: int = 300) -> dict:
    """Scene and series sample against the nominal inverse dynamics, thread CPU [us] and in ID calls."""
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.settings import Geometry
    from pantograph_sim.foxglove_view import SceneBuilder, error_sample
    from pantograph_sim.live_view import MechanismView

    id_us = id_call_us()  # the nominal ID call of this run [us]
    kinematics = PantographKinematics(Geometry())
    view = MechanismView(kinematics, 30.0)
    q = np.array([0.1487, 0.0031, 0.01])
    frames = []
    for k in range(20_000):  # 20 s of a moving E at 1 kHz: scenes at 30 Hz with 2 s trails sliding along
        E = kinematics.points(q + [0.0, 0.02 * np.sin(k * 1e-3), 0.0]).E
        view.add_desired(k * 1_000_000, E + 1e-4)
        frame = view.observe(k * 1_000_000, q + [0.0, 0.02 * np.sin(k * 1e-3), 0.0], E)
        if frame is not None and k >= 2000:  # trails full
            frames.append((k * 1_000_000, frame))
    builder = SceneBuilder()
    scenes = iter(frames * 100)  # in order, as the view draws them (the trails' shared points are reused)
    scene_us = median_thread_cpu_ns(lambda: builder.scene(*next(scenes), 1.0).encode(), repeats, 10) * 1e-3
    sample_us = median_thread_cpu_ns(lambda: json.dumps(error_sample(0, (0.001, 0.002, 0.003))), repeats, 10) * 1e-3
    last = frames[-1][1]
    return {"nominal_inverse_dynamics_us": round(id_us, 2), "scene_build_and_encode_us": round(scene_us, 1),
            "scene_in_id_calls": round(scene_us / id_us, 1), "series_sample_json_us": round(sample_us, 2),
            "series_sample_in_id_calls": round(sample_us / id_us, 2),
            "scene_points": len(last.segments) + len(last.actual_path) + len(last.desired_path)}


class CpuSampler:
    """CPU time of one process (user + system, ``/proc/<pid>/stat``) sampled every ``period_s`` on a thread."""

    def __init__(self, pid: int, period_s: float = 1.0):
        self.pid, self.period_s = pid, period_s
        self.samples: list[tuple[float, float]] = []  # (monotonic s, CPU s)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            with contextlib.suppress(OSError):  # the process has gone
                self.samples.append((time.monotonic(), process_cpu_s(self.pid)))
            self._stop.wait(self.period_s)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()

    def used(self) -> tuple[float, float]:
        """``(CPU s, wall s)`` between the first and the last sample."""
        (t0, c0), (t1, c1) = self.samples[0], self.samples[-1]
        return c1 - c0, t1 - t0

    def shares(self, start: float, end: float) -> list[float]:
        """CPU share of one core in each sample window between ``start`` and ``end`` (monotonic s)."""
        inside = [(t, c) for t, c in self.samples if start <= t <= end]
        return [(c1 - c0) / (t1 - t0) for (t0, c0), (t1, c1) in zip(inside, inside[1:]) if t1 > t0]


def _view_command(command=None, config=None) -> list[str]:
    """The view's command line (default: this tree's ``pantograph_view``) on a free port."""
    from pantograph_control.tools.launcher import view_command

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return [*(command or view_command(config)), "-p", f"view.port:={port}"]


def _node_group(prefix: str):
    from ros_harness import NodeProcesses, domain_id

    return NodeProcesses(domain_id(), Path(tempfile.mkdtemp(prefix=prefix)))


def view_callbacks(id_us: float, seconds: float = 1.0) -> dict:
    """Thread CPU of the view node's callbacks for ``seconds`` of 1 kHz states and errors, in this process."""
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message

    from pantograph_control.nodes import conversions as cv
    from pantograph_control.nodes.view_node import ViewNode

    with ros_node(make=ViewNode, parameter_overrides=[Parameter("view.port", value=0)]) as (node, _):
        q = np.array([0.1487, 0.0031, 0.01])
        n = int(seconds * 1000)
        states = [serialize_message(cv.joint_state_msg(k * 1_000_000, q + [0.0, 1e-5 * k, 0.0], np.zeros(3),
                                                       np.ones(3))) for k in range(n)]
        errors = [serialize_message(cv.vector_msg(k * 1_000_000, (1e-4, 2e-4, 0.0))) for k in range(n)]
        (_, error_grid, on_error), (_, state_grid, on_state) = node._fast
        start = time.thread_time_ns()
        for state, error in zip(states, errors):  # as the view's thread hands them on (take_inputs)
            node.offer(error, error_grid, on_error)
            node.offer(state, state_grid, on_state)
        cpu_s = (time.thread_time_ns() - start) * 1e-9
        scenes = node.counters["scenes"]
    return {"cpu_share_of_a_core_per_simulated_second": round(cpu_s / seconds, 4), "scenes": scenes,
            "per_state_us": round(cpu_s / n * 1e6, 2), "per_state_in_id_calls": round(cpu_s / n * 1e6 / id_us, 2)}


def lockstep_view_cpu(wall_s: float, trajectory: str) -> dict:
    """The view process's CPU per simulated second beside the three lockstep nodes."""
    from diagnostic_msgs.msg import DiagnosticArray

    sim_time = {}

    def on_diagnostics(msg):
        for status in msg.status:
            if status.name.endswith("plant_node"):
                sim_time["now"] = float({kv.key: kv.value for kv in status.values}["sim_time_s"])

    group = _node_group("bench_view_")
    with ros_node("bench_view_probe") as (probe, executor):
        probe.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
        try:
            common = {"clock_mode": "lockstep", "trajectory.name": trajectory, "diagnostics_period_s": 0.2}
            for name in ("plant", "controller", "trajectory"):
                group.start(name, None, common | ({} if name == "plant" else {"use_sim_time": True}))
            sampler = CpuSampler(group.start_command("view", _view_command()).pid, period_s=0.2)
            spin_for(executor, 60.0, lambda: sim_time.get("now", 0.0) >= 0.2
                     and "Foxglove live view on" in group.output("view"))  # past every start-up, the view's too
            spin_for(executor, 1.0)
            with sampler:
                first = (time.monotonic(), sim_time["now"])
                spin_for(executor, wall_s)
                last = (time.monotonic(), sim_time["now"])
        finally:
            codes = group.stop()
    cpu, _ = sampler.used()
    simulated = last[1] - first[1]
    return {"simulated_s": round(simulated, 3), "wall_s": round(last[0] - first[0], 3), "view_cpu_s": round(cpu, 3),
            "cpu_share_of_a_core_per_simulated_second": round(cpu / simulated, 4) if simulated > 0 else None,
            "cpu_share_of_a_core_per_wall_second": round(cpu / (last[0] - first[0]), 4),
            "exit_codes": codes}


def fed_view_cpu(seconds: float, rate_hz: float = 1000.0, error_every: int = 1, state_topic: str = "answered_state",
                 command: list | None = None) -> dict:
    """The view process's CPU share while this process publishes ``state_topic`` (``answered_state``, or
    ``joint_states`` for a view that reads the plant's) at ``rate_hz`` and ``tracking_error`` at
    ``rate_hz / error_every``; ``command``: the view's command line (default: this tree's)."""
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState

    from pantograph_control.nodes import conversions as cv

    q = np.array([0.1487, 0.0031, 0.01])
    sent = [0]
    writer = cv.JointStateWriter()
    period_ns = int(round(1e9 / rate_hz))
    t0_ns = time.monotonic_ns()

    def publish():
        # Stamped on the control grid at wall time, as the real-time nodes stamp: a period the timer
        # misses on a loaded machine is skipped, never delayed, so stamp time keeps the wall's pace.
        k = (time.monotonic_ns() - t0_ns) // period_ns
        stamp_ns = k * period_ns
        if k % error_every == 0:
            pub_error.publish(cv.vector_msg(stamp_ns, (1e-4, 2e-4, 0.0)))
        q_k = q + [0.0, 1e-5 * (k % 1000), 0.0]
        pub_state.publish(writer.answered(stamp_ns, q_k, np.ones(3)) if state_topic == "answered_state"
                          else writer.state(stamp_ns, q_k, np.zeros(3), np.ones(3)))
        sent[0] += 1

    group = _node_group("bench_view_fed_")
    with ros_node("bench_view_feeder", namespace="pantograph", executor="events") as (feeder, executor):
        pub_state = feeder.create_publisher(JointState, state_topic, 10)
        pub_error = feeder.create_publisher(Vector3Stamped, "tracking_error", 10)
        try:
            view = group.start_command("view", _view_command(command))
            spin_for(executor, 60.0, lambda: "Foxglove live view on" in group.output("view"))
            feeder.create_timer(period_ns * 1e-9, publish)
            spin_for(executor, 1.0)  # discovery
            with CpuSampler(view.pid, period_s=0.5) as sampler:
                first_sent, start = sent[0], time.monotonic()
                spin_for(executor, seconds)
                rate = (sent[0] - first_sent) / (time.monotonic() - start)
        finally:
            codes = group.stop()
    cpu, wall = sampler.used()
    return {"state_topic": state_topic, "rate_hz": rate_hz, "error_rate_hz": rate_hz / error_every,
            "published_states_per_s": round(rate, 1), "view_cpu_share_of_a_core": round(cpu / wall, 4),
            "exit_codes": codes}


def loop_figures(run: dict) -> dict:
    """The loop's figures of one ``realtime_system`` run."""
    period = run["controller_period_from_command_stamps"]
    latency = run["state_to_command_latency_here"]
    return {"period_median_ms": period.get("median_ms"), "period_p99_ms": period.get("p99_ms"),
            "unanswered_fraction": period.get("missed_fraction"),
            "state_to_command_median_ms": latency.get("median_ms"), "state_to_command_p99_ms": latency.get("p99_ms"),
            "plant_latency_p50_ms": run["plant_latency_p50_ms"],
            "max_abs_tracking_error_m": run["max_abs_tracking_error_m"], "plant": run["plant_message"]}


def main(argv=None) -> int:
    parser = bench_parser(__doc__, "view.json")
    parser.add_argument("--duration", type=float, default=10.0, help="measurement of each node run [s]")
    parser.add_argument("--lockstep-s", type=float, default=10.0, help="wall time of the lockstep run [s]")
    parser.add_argument("--fed-s", type=float, default=10.0, help="wall time of the view fed at 1 kHz [s]")
    parser.add_argument("--skip-realtime", action="store_true", help="leave out the real-time runs (step 5)")
    parser.add_argument("--before", type=Path, default=None,
                        help="also feed the view of this source tree (e.g. `git archive 6af8c7d | tar -x -C DIR`) "
                             "as the real-time nodes fed it there: joint_states at 1 kHz, tracking_error at 100 Hz")
    parser.add_argument("--trajectory", default="sine_2")
    parser.add_argument("--controller", default="ffopid")
    args = parser.parse_args(argv)

    from bench_realtime import VARIANTS, realtime_system
    from ros_harness import domain_id

    # This process's probes and the node processes share one domain, localhost only (as the tests do).
    os.environ["ROS_DOMAIN_ID"] = str(domain_id())
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    result = {"load_average_start": os.getloadavg(), "cpus": os.cpu_count(), "duration_s": args.duration,
              "note": "shared machine: the loop's figures vary between runs by more than the view's share"}

    def step(key: str, label: str, figures: dict) -> None:
        result[key] = figures
        print(f"{label}:", figures, flush=True)

    step("in_process", "in process", in_process_costs())
    step("view_callbacks", "view callbacks", view_callbacks(result["in_process"]["nominal_inverse_dynamics_us"]))
    step("lockstep_view_process", "lockstep view process", lockstep_view_cpu(args.lockstep_s, args.trajectory))
    step("fed_view_process", "view process fed at 1 kHz", fed_view_cpu(args.fed_s))
    step("fed_view_process_100hz", "view process fed at 100 Hz (as the real-time nodes feed it)",
         fed_view_cpu(args.fed_s, 100.0))
    if args.before is not None:
        # The file as a script: with ``python -m`` the working directory (this tree) would come first on the path.
        tree = args.before.resolve()
        command = ["env", f"PYTHONPATH={tree}", sys.executable, str(tree / "pantograph_control/nodes/view_node.py"),
                   "--ros-args"]
        step("fed_before_as_realtime", f"the view of {args.before} fed as the real-time nodes fed it",
             fed_view_cpu(args.fed_s, 1000.0, 10, "joint_states", command) | {"tree": str(args.before)})
    if not args.skip_realtime:
        def realtime() -> dict:
            return loop_figures(realtime_system(args.duration, CONFIG, args.trajectory, args.controller,
                                                VARIANTS["realtime"]))

        step("view_off", "view off", realtime())
        group = _node_group("bench_view_on_")
        view = group.start_command("view", _view_command(config=CONFIG))
        try:
            time.sleep(2.0)  # the view's start-up (imports, server) is not its running cost
            with CpuSampler(view.pid) as sampler:
                start = time.monotonic()
                result["view_on"] = realtime()
                end = time.monotonic()
        finally:
            codes = group.stop()
        shares = sampler.shares(start, end)
        running = shares[len(shares) // 4: -1] or shares  # past the nodes' start-up, before their stop
        median = round(float(np.median(running)), 4) if running else None
        result["view_process"] = {
            "cpu_share_of_a_core_median": median,
            "cpu_share_of_a_core_max": round(float(np.max(running)), 4) if running else None,
            "cpu_share_whole_run": round(sampler.used()[0] / sampler.used()[1], 4) if len(sampler.samples) > 1
            else None,
            "target": TARGET_CPU_SHARE, "exit_code": codes.get("view"),
            "log_tail": group.output("view").splitlines()[-3:],
            "met": None if median is None else median <= TARGET_CPU_SHARE}
        print("view on:", result["view_on"], flush=True)
        print("view process:", result["view_process"], flush=True)
    result["load_average_end"] = os.getloadavg()
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
