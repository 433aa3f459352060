"""The Foxglove live view's cost: its CPU at 30 Hz, and the real-time loop with the view off and on.

Run (from the repository root, venv active)::

    python bench/bench_view.py --duration 10

All in one run, on one machine load (saved; docs/view.md, "Cost", gives the figures):

1. in this process, thread CPU of a scene (built and protobuf-encoded) and of a series sample, also
   in nominal ``inverse_dynamics(list, out=buf)`` calls timed here;
2. the view node's input path fed 1 s of serialized 1 kHz states and errors (``ViewNode.offer``,
   no DDS): CPU per simulated second and ID calls per state;
3. the view process beside the three lockstep nodes: CPU per simulated and per wall second;
4. the view process fed by this process alone at 1 kHz and at 100 Hz (``--before DIR``: that
   tree's view too, fed as the real-time nodes fed it there);
5. the three real-time nodes (``bench_realtime.realtime_system``, variant ``realtime``) with the
   view off, then on: the loop's figures both times and the view's CPU share (target <= 5 %).

Writes ``bench/results/view.json``.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np

from _common import ROOT, bench_parser, id_call_us, median_thread_cpu_ns, process_cpu_s, spin_for, write_result

TARGET_CPU_SHARE = 0.05


def in_process_costs(repeats: int = 300) -> dict:
    """Scene and series sample against the nominal inverse dynamics, thread CPU [us] and in ID calls."""
    from pantograph_control.core.settings import Geometry
    from pantograph_control.core.kinematics import PantographKinematics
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
    return {"nominal_inverse_dynamics_us": round(id_us, 2),
            "scene_build_and_encode_us": round(scene_us, 1),
            "scene_in_id_calls": round(scene_us / id_us, 1),
            "series_sample_json_us": round(sample_us, 2),
            "series_sample_in_id_calls": round(sample_us / id_us, 2),
            "scene_points": int(len(frames[-1][1].segments) + len(frames[-1][1].actual_path)
                                + len(frames[-1][1].desired_path))}


class CpuSampler:
    """CPU time of one process (user + system, ``/proc/<pid>/stat``) sampled every ``period_s`` on a thread."""

    def __init__(self, pid: int, period_s: float = 1.0):
        self.pid, self.period_s = pid, period_s
        self.samples: list[tuple[float, float]] = []  # (monotonic s, CPU s)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _cpu_s(self) -> float | None:
        try:
            return process_cpu_s(self.pid)
        except OSError:
            return None

    def _run(self) -> None:
        while not self._stop.is_set():
            cpu = self._cpu_s()
            if cpu is not None:
                self.samples.append((time.monotonic(), cpu))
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


def _stop(group, executor, node, context) -> dict:
    """Stop the processes, then this process's node and context; the processes' exit codes."""
    import rclpy

    codes = group.stop()
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    return codes


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def view_callbacks(id_us: float, seconds: float = 1.0) -> dict:
    """Thread CPU of the view node's callbacks for ``seconds`` of 1 kHz states and errors, in this process."""
    import rclpy
    from rclpy.context import Context

    from rclpy.serialization import serialize_message

    from pantograph_control.nodes import conversions as cv
    from pantograph_control.nodes.view_node import ViewNode

    context = Context()
    rclpy.init(context=context)
    node = ViewNode(context=context, parameter_overrides=[rclpy.parameter.Parameter("view.port", value=0)])
    try:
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
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return {"cpu_share_of_a_core_per_simulated_second": round(cpu_s / seconds, 4), "scenes": scenes,
            "per_state_us": round(cpu_s / n * 1e6, 2), "per_state_in_id_calls": round(cpu_s / n * 1e6 / id_us, 2)}


def lockstep_view_cpu(wall_s: float, trajectory: str) -> dict:
    """The view process's CPU per simulated second beside the three lockstep nodes."""
    import tempfile

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context

    from ros_harness import NodeProcesses, domain_id

    from pantograph_control.tools.launcher import view_command

    sim_time = {}
    context = Context()
    rclpy.init(context=context)
    probe = rclpy.create_node("bench_view_probe", context=context)

    def on_diagnostics(msg):
        for status in msg.status:
            if status.name.endswith("plant_node"):
                sim_time["now"] = float({kv.key: kv.value for kv in status.values}["sim_time_s"])

    probe.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    group = NodeProcesses(domain_id(), Path(tempfile.mkdtemp(prefix="bench_view_")))
    try:
        for name in ("plant", "controller", "trajectory"):
            group.start(name, None, {"clock_mode": "lockstep", "trajectory.name": trajectory,
                                     "diagnostics_period_s": 0.2} | ({"use_sim_time": True} if name != "plant" else {}))
        view = group.start_command("view", [*view_command(None), "-p", f"view.port:={_free_port()}"])
        sampler = CpuSampler(view.pid, period_s=0.2)
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and (sim_time.get("now", 0.0) < 0.2
                                               or "Foxglove live view on" not in group.output("view")):
            executor.spin_once(timeout_sec=0.05)  # past every start-up, the view's imports included
        spin_for(executor, 1.0)
        with sampler:
            first = (time.monotonic(), sim_time["now"])
            spin_for(executor, wall_s)
            last = (time.monotonic(), sim_time["now"])
    finally:
        codes = _stop(group, executor, probe, context)
    cpu, _ = sampler.used()
    simulated = last[1] - first[1]
    return {"simulated_s": round(simulated, 3), "wall_s": round(last[0] - first[0], 3),
            "view_cpu_s": round(cpu, 3),
            "cpu_share_of_a_core_per_simulated_second": round(cpu / simulated, 4) if simulated > 0 else None,
            "cpu_share_of_a_core_per_wall_second": round(cpu / (last[0] - first[0]), 4),
            "exit_codes": codes}


def fed_view_cpu(seconds: float, rate_hz: float = 1000.0, error_every: int = 1, state_topic: str = "answered_state",
                 command: list | None = None) -> dict:
    """The view process's CPU share while this process publishes its inputs for ``seconds``.

    ``state_topic`` (``answered_state``; ``joint_states`` for a view that reads the plant's) at
    ``rate_hz``, ``tracking_error`` at ``rate_hz / error_every``; ``command``: the view's command line
    (default: this tree's ``pantograph_view``).
    """
    import tempfile

    import rclpy
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState

    from ros_harness import NodeProcesses, domain_id

    from pantograph_control.nodes import conversions as cv
    from pantograph_control.tools.launcher import view_command

    context = Context()
    rclpy.init(context=context)
    feeder = rclpy.create_node("bench_view_feeder", namespace="pantograph", context=context)
    pub_state = feeder.create_publisher(JointState, state_topic, 10)
    pub_error = feeder.create_publisher(Vector3Stamped, "tracking_error", 10)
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

    executor = EventsExecutor(context=context)
    executor.add_node(feeder)
    group = NodeProcesses(domain_id(), Path(tempfile.mkdtemp(prefix="bench_view_fed_")))
    try:
        view = group.start_command("view", [*(command or view_command(None)), "-p", f"view.port:={_free_port()}"])
        deadline = time.monotonic() + 60.0
        while "Foxglove live view on" not in group.output("view") and time.monotonic() < deadline:
            time.sleep(0.1)
        feeder.create_timer(period_ns * 1e-9, publish)
        spin_for(executor, 1.0)  # discovery
        with CpuSampler(view.pid, period_s=0.5) as sampler:
            first_sent, start = sent[0], time.monotonic()
            spin_for(executor, seconds)
            rate = (sent[0] - first_sent) / (time.monotonic() - start)
    finally:
        codes = _stop(group, executor, feeder, context)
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
    from ros_harness import NodeProcesses, domain_id

    # This process's probes and the node processes share one domain, localhost only (as the tests do).
    os.environ["ROS_DOMAIN_ID"] = str(domain_id())
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    from pantograph_control.tools.launcher import view_command

    config = ROOT / "config" / "pantograph.yaml"
    result = {"load_average_start": os.getloadavg(), "cpus": os.cpu_count(), "duration_s": args.duration,
              "note": "shared machine: the loop's figures vary between runs by more than the view's share"}
    result["in_process"] = in_process_costs()
    print("in process:", result["in_process"], flush=True)
    result["view_callbacks"] = view_callbacks(result["in_process"]["nominal_inverse_dynamics_us"])
    print("view callbacks:", result["view_callbacks"], flush=True)
    result["lockstep_view_process"] = lockstep_view_cpu(args.lockstep_s, args.trajectory)
    print("lockstep view process:", result["lockstep_view_process"], flush=True)
    result["fed_view_process"] = fed_view_cpu(args.fed_s)
    print("view process fed at 1 kHz:", result["fed_view_process"], flush=True)
    result["fed_view_process_100hz"] = fed_view_cpu(args.fed_s, 100.0)
    print("view process fed at 100 Hz (as the real-time nodes feed it):", result["fed_view_process_100hz"], flush=True)
    if args.before is not None:
        # The file as a script: with ``python -m`` the working directory (this tree) would come first on the path.
        tree = args.before.resolve()
        command = ["env", f"PYTHONPATH={tree}", sys.executable, str(tree / "pantograph_control/nodes/view_node.py"),
                   "--ros-args"]
        result["fed_before_as_realtime"] = fed_view_cpu(args.fed_s, 1000.0, 10, "joint_states", command)
        result["fed_before_as_realtime"]["tree"] = str(args.before)
        print(f"the view of {args.before} fed as the real-time nodes fed it:", result["fed_before_as_realtime"],
              flush=True)
    if args.skip_realtime:
        return _write(args.out, result)
    off = realtime_system(args.duration, config, args.trajectory, args.controller, VARIANTS["realtime"])
    result["view_off"] = loop_figures(off)
    print("view off:", result["view_off"], flush=True)
    group = NodeProcesses(domain_id(), Path(off["node_logs"]))
    view = group.start_command("view", [*view_command(config), "-p", f"view.port:={_free_port()}"])
    try:
        time.sleep(2.0)  # the view's start-up (imports, server) is not its running cost
        with CpuSampler(view.pid) as sampler:
            start = time.monotonic()
            on = realtime_system(args.duration, config, args.trajectory, args.controller, VARIANTS["realtime"])
            end = time.monotonic()
    finally:
        codes = group.stop()
    shares = sampler.shares(start, end)
    running = shares[len(shares) // 4: -1] or shares  # past the nodes' start-up, before their stop
    result["view_on"] = loop_figures(on)
    result["view_process"] = {
        "cpu_share_of_a_core_median": round(float(np.median(running)), 4) if running else None,
        "cpu_share_of_a_core_max": round(float(np.max(running)), 4) if running else None,
        "cpu_share_whole_run": round(sampler.used()[0] / sampler.used()[1], 4) if len(sampler.samples) > 1 else None,
        "target": TARGET_CPU_SHARE, "exit_code": codes.get("view"),
        "log_tail": group.output("view").splitlines()[-3:]}
    result["view_process"]["met"] = (None if result["view_process"]["cpu_share_of_a_core_median"] is None
                                     else result["view_process"]["cpu_share_of_a_core_median"] <= TARGET_CPU_SHARE)
    print("view on:", result["view_on"], flush=True)
    print("view process:", result["view_process"], flush=True)
    return _write(args.out, result)


def _write(path: Path, result: dict) -> int:
    result["load_average_end"] = os.getloadavg()
    write_result(path, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
