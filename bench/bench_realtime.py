"""Real-time mode at 1 kHz: loop period, state-to-command latency and tracking, against two baselines.

Run (from the repository root, venv active)::

    python bench/bench_realtime.py --duration 10

All in one run, so that every figure sees the same machine load:

1. Baseline timer: a plain rclpy timer at the control rate in this process
   (SingleThreadedExecutor), ``--baseline`` seconds.
2. Baseline ping-pong: this process publishes a stamped ``JointState`` (reliable,
   depth 1), an echo process answers it; round trip and one way (half of it).
3. The three nodes in ``clock_mode: realtime`` as separate processes (as
   ``pantograph_launch`` starts them), ``--duration`` seconds from the start of the
   motion, once per variant (``--variants``):

   * ``before``: the earlier design (SingleThreadedExecutor, controller computes on its
     own 1 kHz timer, 4 messages per tick, the lockstep gains of config/pantograph.yaml);
   * ``state``: SingleThreadedExecutor, commands computed at each state's arrival,
     monitoring decimated 10x, lockstep gains;
   * ``realtime_single``: config/realtime.yaml (``state`` with the delay-robust gains),
     SingleThreadedExecutor;
   * ``realtime``: config/realtime.yaml with the default executor (``auto``: the
     EventsExecutor in real time), i.e. what ships;
   * ``composed``: as ``realtime``, the three nodes in one process on one EventsExecutor
     (``pantograph_composed``, as ``pantograph_launch --composed`` starts it);
   * ``realtime_fifo`` (opt-in, not in the default list): as ``realtime`` with
     config/realtime_scheduling.yaml's ``scheduling.thread_priority`` (SCHED_FIFO 50 for the loop thread)
     and ``scheduling.lock_memory`` in the plant and controller; ``composed_fifo`` the same for
     ``composed`` (granted to root or an rtprio/memlock limit; each node logs what it got).

``--hog N`` runs N busy loops (one process each, normal priority) beside everything
above, baselines included, and reports the same figures; after each node run's
measurement the hogs are stopped and the run goes on for ``--recovery`` seconds:
``recovery_after_hog`` says when the commands came back at the control rate
(``resumed_after_s``) and whether the plant's holding brake was still engaged.
``--profile`` adds ``hot_path_profile``: each hop of the loop timed in this process.

Machine-independent figures: ``nominal_id_call_us`` is the median thread-CPU time of one
``NominalPlant.inverse_dynamics(list, list, list, out=buf)`` call timed in this process at the start of
the run (under ``--hog`` too); each run's ``cpu_per_tick`` gives every node process's CPU (all its
threads, from /proc) over the measurement per control period, in us and in those ID calls.

   This process (EventsExecutor) subscribes to ``force_command`` (stamped with the joint state it
   answers): the stamps give the loop period and the states never answered
   (missed ticks: a gap of ``n T`` between answered states counts ``n - 1``), the
   arrival times here give the state-to-command latency (plant publish ->
   controller -> command -> this process); to ``joint_states`` (state stamp ->
   arrival here: the plant's publishing lateness + one DDS hop) and to
   ``tracking_error``. The nodes' own diagnostics give the hops they see:
   controller ``state_to_command_p50_ms`` (state stamp -> command published),
   plant ``latency_p50_ms`` (state stamp -> command received at the plant; the
   plant applies it at its next tick, at most one period later).

Writes ``bench/results/realtime.json`` (with the load average and CPU count).
Figures depend on the machine's load.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))

SINGLE = {"PANTOGRAPH_EXECUTOR": "single"}
VARIANTS = {
    "before": {"realtime.trigger": "timer", "monitor_decimation": 1, "_env": SINGLE},
    "state": {"realtime.trigger": "state", "monitor_decimation": 10, "_env": SINGLE},
    "realtime_single": {"_gains": "config/realtime.yaml", "_env": SINGLE},
    "realtime": {"_gains": "config/realtime.yaml", "_env": {"PANTOGRAPH_EXECUTOR": "auto"}},
    "composed": {"_gains": "config/realtime_composed.yaml", "_env": {"PANTOGRAPH_EXECUTOR": "auto"},
                 "_composed": True},
    "realtime_fifo": {"_gains": "config/realtime.yaml", "_scheduling": "config/realtime_scheduling.yaml"},
    "composed_fifo": {"_gains": "config/realtime_composed.yaml", "_scheduling": "config/realtime_scheduling.yaml",
                      "_composed": True},
}

#: A busy loop for ``--hog``: pure CPU, no I/O, the normal scheduling class.
HOG = "while True:\n    pass\n"


class Hogs:
    """``n`` busy-loop processes, started at once and stopped by :meth:`stop` (also on exit)."""

    def __init__(self, n: int):
        self.processes = [subprocess.Popen([sys.executable, "-c", HOG], start_new_session=True)
                          for _ in range(n)]
        self.stopped_at: float | None = None if self.processes else time.monotonic()

    def stop(self) -> None:
        """Kill the hogs (once) and note when, on ``time.monotonic()``."""
        for process in self.processes:
            if process.poll() is None:
                process.kill()
            process.wait()
        if self.stopped_at is None:
            self.stopped_at = time.monotonic()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()

ECHO = r"""
import sys, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("bench_echo")
qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
pub = node.create_publisher(JointState, "bench_pong", qos)
node.create_subscription(JointState, "bench_ping", pub.publish, qos)
print("ready", flush=True)
try:
    while rclpy.ok():
        rclpy.spin_once(node, timeout_sec=0.1)
except KeyboardInterrupt:
    pass
"""


def _stats_ms(values_ns) -> dict:
    v = np.asarray(values_ns, dtype=float)
    if v.size == 0:
        return {"n": 0}
    return {
        "n": int(v.size),
        "median_ms": round(float(np.median(v)) * 1e-6, 4),
        "p99_ms": round(float(np.percentile(v, 99)) * 1e-6, 4),
        "max_ms": round(float(v.max()) * 1e-6, 4),
    }


def _period_stats(intervals_ns, period_ns) -> dict:
    out = _stats_ms(intervals_ns)
    v = np.asarray(intervals_ns, dtype=float)
    if v.size:
        late = v[v > 1.5 * period_ns]
        out["missed_ticks"] = int(np.sum(np.round(late / period_ns) - 1))
        out["missed_fraction"] = round(out["missed_ticks"] / (out["missed_ticks"] + v.size), 4)
    return out


def executor_overhead(duration_s: float = 2.0) -> dict:
    """CPU per tick of an empty 1 kHz timer (3 subscriptions, parameter services on/off) per executor."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState

    out = {}
    for kind in ("single", "events"):
        for services in (True, False):
            context = Context()
            rclpy.init(context=context)
            node = rclpy.create_node("overhead", context=context, start_parameter_services=services)
            ticks = [0]
            node.create_timer(0.001, lambda: ticks.__setitem__(0, ticks[0] + 1))
            for i in range(3):
                node.create_subscription(JointState, f"overhead_{i}", lambda m: None, 1)
            executor = EventsExecutor(context=context) if kind == "events" else SingleThreadedExecutor(context=context)
            executor.add_node(node)
            c0, end = os.times(), time.monotonic() + duration_s
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
            c1 = os.times()
            cpu = c1.user + c1.system - c0.user - c0.system
            out[f"{kind}, parameter services {'on' if services else 'off'}"] = {
                "ticks_per_s": round(ticks[0] / duration_s, 1),
                "cpu_us_per_tick": round(1e6 * cpu / max(ticks[0], 1), 1),
                "cpu_fraction_of_a_core": round(cpu / duration_s, 3)}
            node.destroy_node()
            executor.shutdown(timeout_sec=1.0)
            rclpy.try_shutdown(context=context)
    return out


def baseline_timer(rate_hz: float, duration_s: float) -> dict:
    """Periods of a plain rclpy timer at ``rate_hz`` for ``duration_s``."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("baseline_timer", context=context)
    stamps: list[int] = []
    node.create_timer(1.0 / rate_hz, lambda: stamps.append(time.perf_counter_ns()))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    return _period_stats(np.diff(stamps), int(round(1e9 / rate_hz)))


def baseline_ping_pong(n: int = 2000, rate_hz: float = 1000.0, transport: str = "default") -> dict:
    """Round trip of a JointState to an echo process and back (reliable, depth 1), over ``transport``."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from pantograph_control.tools.selfcheck import ping
    from ros_harness import ros_environment

    echo = subprocess.Popen([sys.executable, "-c", ECHO], env=ros_environment(transport=transport), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_ping", context=context)
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(JointState, "bench_ping", qos)
    rtt: list[int] = []
    sent: dict[int, int] = {}

    def on_pong(msg):
        k = msg.header.stamp.nanosec
        if k in sent:
            rtt.append(time.perf_counter_ns() - sent.pop(k))

    node.create_subscription(JointState, "bench_pong", on_pong, qos)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        echo.stdout.readline()
        deadline = time.monotonic() + 20.0
        while (pub.get_subscription_count() == 0 or node.count_publishers("bench_pong") == 0) \
                and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        k = 0
        while len(rtt) < 5 and time.monotonic() < deadline:  # warm up until the echo is matched both ways
            k += 1
            msg = JointState()
            msg.header.stamp.nanosec = k
            sent[k] = time.perf_counter_ns()
            pub.publish(msg)
            executor.spin_once(timeout_sec=0.05)
        rtt.clear()
        for _ in range(n):
            k += 1
            ping(pub, JointState(name=["slider_x", "slider_y", "slider_z"], effort=[0.0, 0.0, 0.0]), k, sent, executor)
            time.sleep(max(0.0, 1.0 / rate_hz - 2e-4))
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        echo.terminate()
        try:
            echo.wait(5)
        except subprocess.TimeoutExpired:
            echo.kill()
    return {"round_trip": _stats_ms(rtt), "one_way_estimate": _stats_ms(np.asarray(rtt) / 2.0), "sent": n,
            "answered": len(rtt)}


def overlay_parameters(path: Path) -> dict:
    """The flattened ``-p`` overrides of a parameter overlay such as config/realtime.yaml."""
    from pantograph_control.tools.tuning import overlay_parameters as flatten

    return flatten(path)


def _recovery(arrivals_ns, stop_ns: int, period_ns: int, window_s: float = 0.1) -> dict:
    """When the commands came back at the control rate after the hogs stopped at ``stop_ns``.

    ``resumed_after_s``: start of the first ``window_s`` window after ``stop_ns`` holding at
    least 90 % of the commands of the control rate, relative to ``stop_ns`` (None: never).
    """
    t = np.sort(np.asarray(arrivals_ns, dtype=np.int64))
    t = t[t >= stop_ns]
    window_ns = int(window_s * 1e9)
    need = 0.9 * window_ns / period_ns
    for i in range(t.size):
        if np.searchsorted(t, t[i] + window_ns) - i >= need:
            return {"resumed_after_s": round((t[i] - stop_ns) * 1e-9, 4), "window_s": window_s}
    return {"resumed_after_s": None, "window_s": window_s}


def realtime_system(duration_s: float, config: Path, trajectory: str, controller: str, variant: dict,
                    hog: int = 0, recovery_s: float = 2.0, transport: str = "default") -> dict:
    """Run the three nodes in real time (``hog`` busy loops beside them, over ``transport``) and measure."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.context import Context
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from pantograph_control.nodes.conversions import time_to_ns
    from pantograph_control.nodes.qos import topic_qos
    from ros_harness import NodeProcesses, domain_id

    qos = topic_qos("realtime")
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench", namespace="pantograph", context=context)
    commands: list[tuple[int, int]] = []  # (state stamp, arrival here) [ns, ROS time]
    states: list[int] = []  # arrival - stamp [ns]
    errors: list[tuple[int, list[float]]] = []
    diagnostics: dict = {}
    clock = node.get_clock()

    def on_command(msg):
        commands.append((time_to_ns(msg.header.stamp), clock.now().nanoseconds))

    def on_state(msg):
        states.append(clock.now().nanoseconds - time_to_ns(msg.header.stamp))

    def on_error(msg):
        errors.append((time_to_ns(msg.header.stamp), [msg.vector.x, msg.vector.y, msg.vector.z]))

    windows: dict[str, list[float]] = {}  # per-report figures of the nodes during the measurement
    measuring = [False]

    def on_diag(msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            diagnostics[status.name] = values | {"message": status.message}
            for key in ("state_to_command_p50_ms", "latency_p50_ms"):
                if measuring[0] and key in values:
                    windows.setdefault(f"{status.name.rsplit('/', 1)[-1]}.{key}", []).append(float(values[key]))

    # Deeper history than the nodes' depth 1: the bench must not drop samples it measures.
    node.create_subscription(JointState, "force_command", on_command,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    node.create_subscription(JointState, "joint_states", on_state,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    node.create_subscription(Vector3Stamped, "tracking_error", on_error,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, qos.diagnostics)
    # The events executor: this process takes two 1 kHz streams, and the SingleThreadedExecutor's
    # overhead (executor_overhead) would take CPU from the nodes it measures.
    from rclpy.experimental import EventsExecutor

    executor = EventsExecutor(context=context)
    executor.add_node(node)

    log_dir = Path(tempfile.mkdtemp(prefix="bench_realtime_"))  # the nodes' output, if needed
    group = NodeProcesses(domain_id(), log_dir, transport)
    common = {"clock_mode": "realtime", "trajectory.name": trajectory}
    ctrl = {k: v for k, v in variant.items() if not k.startswith("_")} | {"controller.type": controller}
    params_files = [config]
    if "_gains" in variant and variant.get("_composed"):
        params_files.append(ROOT / variant["_gains"])  # layered after the file, as pantograph_launch does
    elif "_gains" in variant:
        ctrl |= overlay_parameters(ROOT / variant["_gains"])
    scheduling = {}  # scheduling.thread_priority and lock_memory: the plant's and the controller's
    if "_scheduling" in variant and variant.get("_composed"):
        params_files.append(ROOT / variant["_scheduling"])
    elif "_scheduling" in variant:
        scheduling = overlay_parameters(ROOT / variant["_scheduling"])
    start_delay_s = 1.0
    saved_env = {k: os.environ.get(k) for k in variant.get("_env", {})}
    os.environ.update(variant.get("_env", {}))
    hogs = Hogs(hog)
    recovery = None
    try:
        per_node = {"plant": common | scheduling, "controller": common | ctrl | scheduling,
                    "trajectory": common | {"trajectory.start_delay_s": start_delay_s}}
        if variant.get("_composed"):
            group.start_composed(params_files, per_node)
        else:
            for name, parameters in per_node.items():
                group.start(name, config, parameters)
        # Wait for the loop to close, then for the start of the motion; measure for duration_s.
        deadline = time.monotonic() + 60.0
        while not commands and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        end = time.monotonic() + start_delay_s + 0.5
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        warmup = len(commands)
        del commands[:], states[:], errors[:]
        measuring[0] = True
        cpu_before, start = {p.name: _process_cpu_ns(p.pid) for p in group.processes}, time.monotonic()
        end = start + duration_s
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        ticks = (time.monotonic() - start) * 1000.0  # control periods of the measurement
        cpu_per_tick_us = {name: round((_process_cpu_ns(pid) - cpu_before[name]) * 1e-3 / ticks, 1)
                           for name, pid in ((p.name, p.pid) for p in group.processes)}
        measuring[0] = False
        measured = list(commands), list(states), list(errors)
        if hog:
            hogs.stop()
            stop_ns = clock.now().nanoseconds
            end = time.monotonic() + recovery_s
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
            recovery = _recovery([a for _, a in commands[len(measured[0]):]], stop_ns, 1_000_000)
        # One more diagnostics round from each node.
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        if recovery is not None:
            plant_now = diagnostics.get("pantograph/plant_node", {})
            recovery |= {"braking_at_end": plant_now.get("braking"),
                         "brake_engagements": plant_now.get("brake_engagements")}
    finally:
        hogs.stop()
        for k, v in saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        codes = group.stop()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    commands, states, errors = measured
    period_ns = 1_000_000
    stamps = np.array(sorted({s for s, _ in commands}), dtype=np.int64)
    arrivals = np.array([a for _, a in commands], dtype=np.int64)
    err = np.abs(np.array([e for _, e in errors])) if errors else np.zeros((0, 3))
    plant = diagnostics.get("pantograph/plant_node", {})
    ctrl_diag = diagnostics.get("pantograph/controller_node", {})
    return {
        "variant": variant,
        "controller_period_from_command_stamps": _period_stats(np.diff(stamps), period_ns),
        "command_arrival_interval_here": _stats_ms(np.diff(arrivals)),
        "state_to_command_latency_here": _stats_ms([a - s for s, a in commands]),
        "state_stamp_to_arrival_here": _stats_ms(states),
        "controller_state_to_command_p50_ms": ctrl_diag.get("state_to_command_p50_ms"),
        # Median over the node's 1 s reports during the measurement (the key above: its last report).
        "controller_state_to_command_p50_ms_over_run": _median_or_none(
            windows.get("controller_node.state_to_command_p50_ms")),
        "plant_latency_p50_ms_over_run": _median_or_none(windows.get("plant_node.latency_p50_ms")),
        "design_delay_periods": ctrl_diag.get("design_delay_periods"),
        "plant_latency_p50_ms": plant.get("latency_p50_ms"),
        "cpu_per_tick_us": cpu_per_tick_us,
        "max_abs_tracking_error_m": round(float(err.max()), 6) if err.size else None,
        "tracking_error_samples": len(errors),
        "plant_message": plant.get("message"),
        "plant_stopped": str(plant.get("message", "")).startswith("stopped"),
        "commands_received": len(commands),
        "warmup_commands": warmup,
        "hog": hog,
        "recovery_after_hog": recovery,
        "node_diagnostics_at_end": diagnostics,
        "exit_codes": codes,
        "leftover_processes": group.leftovers(),
        "node_logs": str(log_dir),
    }


def _process_cpu_ns(pid: int) -> int:
    """CPU time of process ``pid`` so far, all its threads (user + system, /proc/<pid>/stat) [ns]."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as stream:
        fields = stream.read().rsplit(")", 1)[1].split()
    return int((int(fields[11]) + int(fields[12])) * 1e9 / os.sysconf("SC_CLK_TCK"))  # utime, stime


def hot_path_profile(config: Path, duration_s: float = 5.0, trajectory: str = "sine_2") -> dict:
    """Each hop of the real-time loop, timed inside one process (the composed layout).

    The plant, controller and trajectory nodes run in this process on one EventsExecutor in
    real time (config + config/realtime.yaml), the loop closed in the process as
    ``pantograph_composed`` does, with timing wrappers around, per tick: the timer's
    lateness after the plant's deadline, the plant's timer callback, its loop tick and
    advance, the plant step (``physics_hz / control_hz`` physics steps), the state message
    build and publish, the controller (state handed over -> command applied and published),
    the controller tick (``ControlLoop.step``), the command build, apply and publish; also the
    trajectory windows' publish and receive, which share the thread. Median and p99 [us]; the wrappers add about
    1 us each. The sum of the medians is the loop's own cost; the rest of a 1 ms period is
    idle time, or the other processes of the machine.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor

    import pantograph_control.nodes.conversions as cv
    import gc

    from pantograph_control.core.control_loop import ControlLoop, build_controller_config
    from pantograph_control.core.loop_health import measure_nominal_id_call_ns
    from pantograph_control.core.setpoint_stream import build_trajectory_config
    from pantograph_control.nodes.composed import close_loop_in_process
    from pantograph_control.nodes.runtime import prepare_realtime_process
    from pantograph_control.nodes.controller_node import ControllerNode
    from pantograph_control.nodes.plant_node import PlantNode
    from pantograph_control.nodes.trajectory_node import TrajectoryNode
    from pantograph_sim.plant import Plant
    from pantograph_sim.plant_loop import PlantLoop

    samples: dict[str, list[int]] = {}
    cpu_samples: dict[str, list[int]] = {}  # the same hops in the calling thread's CPU time [ns]
    marks: dict[str, int] = {}
    clock = time.perf_counter_ns
    thread_clock = time.thread_time_ns

    def timed(hop, function, mark_end=None, since=None):
        def wrapper(*args, **kwargs):
            start = clock()
            start_cpu = thread_clock()
            if since is not None and since in marks:
                samples.setdefault(f"executor wake-up ({since} -> callback)", []).append(start - marks.pop(since))
            try:
                return function(*args, **kwargs)
            finally:
                cpu_samples.setdefault(hop, []).append(thread_clock() - start_cpu)
                end = clock()
                samples.setdefault(hop, []).append(end - start)
                if mark_end is not None:
                    marks[mark_end] = end
        return wrapper

    patched = [(PlantNode, "_on_tick"), (PlantLoop, "tick"), (PlantLoop, "advance"), (ControllerNode, "on_plant_state"),
               (ControlLoop, "step"), (Plant, "step"), (cv.JointStateWriter, "state"), (cv.JointStateWriter, "command"),
               (PlantNode, "apply_command"), (TrajectoryNode, "_on_timer"), (ControllerNode, "on_window")]
    saved = [(owner, name, getattr(owner, name)) for owner, name in patched]
    on_tick = PlantNode._on_tick

    from pantograph_control.core.settings import TABLE1_MASSES
    from pantograph_control.core.dynamics import NominalPlant

    id_model = NominalPlant(TABLE1_MASSES, payload=4.0)
    id_args = ([0.1, 0.02, 0.01], [0.1, 0.2, -0.1], [1.0, 2.0, 3.0], np.empty(3))
    id_on_loop_thread: list[float] = []  # [ns per call] on the loop's thread, between its ticks
    ticks = [0]

    def tick_with_lateness(node):
        now = time.monotonic_ns()
        samples.setdefault("timer lateness (deadline -> plant tick)", []).append(node.loop.lateness_ns(now))
        try:
            return on_tick(node)
        finally:
            ticks[0] += 1
            if ticks[0] % 50 == 0:  # the unit, as the ticks see it
                start = thread_clock()
                for _ in range(10):
                    id_model.inverse_dynamics(*id_args[:3], out=id_args[3])
                id_on_loop_thread.append((thread_clock() - start) / 10)

    PlantNode._on_tick = timed("plant tick (timer callback, all of it)", tick_with_lateness)
    PlantLoop.tick = timed("plant loop tick (catch-up steps, state)", PlantLoop.tick)
    PlantLoop.advance = timed("plant advance (step with the answer)", PlantLoop.advance)
    ControllerNode.on_plant_state = timed("controller (state handed over -> command out)", ControllerNode.on_plant_state)
    ControlLoop.step = timed("controller tick (ControlLoop.step)", ControlLoop.step)
    Plant.step = timed("plant step (one control period of physics)", Plant.step)
    cv.JointStateWriter.state = timed("state message build", cv.JointStateWriter.state)
    cv.JointStateWriter.command = timed("command message build", cv.JointStateWriter.command)
    PlantNode.apply_command = timed("command apply (in process)", PlantNode.apply_command)
    # Not on the loop's path, but on its thread in one process: a window every 1 / publish_hz.
    TrajectoryNode._on_timer = timed("trajectory window build and hand-over (20 Hz)", TrajectoryNode._on_timer)
    ControllerNode.on_window = timed("trajectory window handed to the controller (20 Hz)", ControllerNode.on_window)
    # Side jobs of the executor thread (the loop's GIL): diagnostics, and below the collector's passes.
    for node_class in (ControllerNode, PlantNode, TrajectoryNode):
        saved.append((node_class, "_publish_diagnostics", node_class._publish_diagnostics))
        node_class._publish_diagnostics = timed(f"side job: {node_class.__name__} diagnostics",
                                                node_class._publish_diagnostics)
    gc_start: list[tuple[int, int]] = []

    def on_gc(phase, info):
        if phase == "start":
            gc_start.append((clock(), thread_clock()))
        elif gc_start:
            wall, cpu_ns = gc_start.pop()
            hop = f"side job: garbage collection (generation {info['generation']})"
            samples.setdefault(hop, []).append(clock() - wall)
            cpu_samples.setdefault(hop, []).append(thread_clock() - cpu_ns)

    id_before = measure_nominal_id_call_ns(8000, clock)  # wall time, as the hops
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
        gc.callbacks.append(on_gc)
        plant.pub_state.publish = timed("state publish", plant.pub_state.publish)
        plant.pub_ee.publish = timed("end-effector publish", plant.pub_ee.publish)
        controller.pub_force.publish = timed("command publish", controller.pub_force.publish)
        executor = EventsExecutor(context=context)
        for node in nodes:
            executor.add_node(node)
        end = time.monotonic() + 1.0 + duration_s  # the trajectory starts start_delay_s (1 s) in
        warm = time.monotonic() + 1.5
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
            if warm is not None and time.monotonic() > warm:
                samples.clear()
                warm = None
        cpu = os.times()
        gc.callbacks.remove(on_gc)
        executor.shutdown(timeout_sec=1.0)
        # What a parameter change builds on the executor thread (the callbacks' validation and stacks).
        for what, node, build in (("controller stack", controller, build_controller_config),
                                  ("trajectory configuration", nodes[1], build_trajectory_config)):
            for _ in range(5):
                timed(f"side job: parameter change, {what} build", build)(node.params.document())
    finally:
        for node in reversed(nodes):  # the plant (its clock thread) first, as pantograph_composed
            node.destroy_node()
        for owner, name, original in saved:
            setattr(owner, name, original)
        rclpy.try_shutdown(context=context)
    id_quiet_ns = float(np.median([id_before, measure_nominal_id_call_ns(8000, clock)]))
    # The unit: the ID call timed on the loop's thread during the run (the machine state of the hops).
    id_ns = float(np.median(id_on_loop_thread)) if id_on_loop_thread else id_quiet_ns
    hops = {}
    for hop, v in samples.items():
        if not v:
            continue
        row = {"n": len(v), "median_us": round(float(np.median(v)) * 1e-3, 1),
               "p99_us": round(float(np.percentile(v, 99)) * 1e-3, 1), "max_us": round(float(np.max(v)) * 1e-3, 1)}
        cpu_ns = cpu_samples.get(hop)
        if cpu_ns:
            row |= {"cpu_median_us": round(float(np.median(cpu_ns)) * 1e-3, 1),
                    "cpu_p99_us": round(float(np.percentile(cpu_ns, 99)) * 1e-3, 1),
                    "cpu_max_us": round(float(np.max(cpu_ns)) * 1e-3, 1)}
        row |= {f"{key[:-3]}_id_calls": round(row[key] * 1e3 / id_ns, 1)
                for key in list(row) if key.endswith("_us")}
        hops[hop] = row
    return {"duration_s": duration_s, "trajectory": trajectory, "nominal_id_call_us": round(id_ns * 1e-3, 2),
            "nominal_id_call_quiet_us": round(id_quiet_ns * 1e-3, 2),
            "hops": hops, "process_cpu_s": round(cpu.user + cpu.system, 2)}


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


def inprocess_delay_study(trajectory: str, extra_delays=(0, 2, 4, 6, 9, 12), duration_s: float = 2.0) -> dict:
    """In process (PyBullet plant, no middleware): max end-effector error of FFOPID along
    ``trajectory`` with the force applied ``extra`` periods late, for the lockstep gains
    (config/pantograph.yaml) and the real-time gains (config/realtime.yaml). A loop delay
    ``d = 1 + extra`` in the terms of pantograph_control.tools.tuning.
    """
    from pantograph_control.core.controllers import ControllerSettings, make_controller
    from pantograph_control.core.dynamics import NominalPlant
    from pantograph_control.core.estimation import make_estimator
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.settings import load_settings, read_parameter_file
    from pantograph_control.core.closed_loop import run_closed_loop
    from pantograph_control.core.trajectories import make_trajectory
    from pantograph_sim.plant import Plant

    from pantograph_control.tools.delay_study import DelayedPlant

    s = load_settings()
    rate = s.rates.control_hz
    overlay = read_parameter_file(ROOT / "config" / "realtime.yaml")
    gains = {"lockstep gains (d = 1)": s.controller,
             f"real-time gains (d = {overlay['realtime']['design_delay_periods']})":
                 ControllerSettings.from_mapping(overlay["controller"])}
    out: dict = {"trajectory": trajectory, "duration_s": duration_s, "max_abs_error_m": {}}
    for name, cs in gains.items():
        row = {}
        for extra in extra_delays:
            traj = make_trajectory(trajectory, s.trajectories, PantographKinematics(s.geometry))
            model = NominalPlant.from_settings(s)
            controller = make_controller("ffopid", cs, model, rate, s.actuators.force_limit_N)
            with Plant(s) as plant:
                try:
                    r = run_closed_loop(controller, traj, DelayedPlant(plant, 1 + extra), rate, duration_s=duration_s,
                                        estimator=make_estimator(s.estimator, rate, model=model))
                    row[f"d={1 + extra}"] = float(np.abs(r.error_ee_m).max())
                except Exception as exc:  # diverged: left the workspace
                    row[f"d={1 + extra}"] = f"failed: {str(exc)[:80]}"
        out["max_abs_error_m"][name] = row
        print(name, {k: (f"{v:.2e}" if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
    return out


def _median_or_none(values):
    return round(float(np.median(values)), 3) if values else None


#: Issue 10's targets on an idle machine: (figure, limit, unit) per variant; ratios to the baselines.
TARGETS = {
    "realtime": {"unanswered_fraction": 0.03, "state_to_command_p50_over_one_way": 2.0,
                 "period_p99_over_timer_p99": 2.0},
    "composed": {"unanswered_fraction": 0.01, "state_to_command_p50_ms": 0.3, "period_p99_over_timer_p99": 1.3},
}
#: Both variants: design delay [periods] and max error along sine_2 [m] (FFOPID, 0 kg).
COMMON_TARGETS = {"design_delay_periods": 2, "max_abs_tracking_error_m": 5e-5}


def target_figures(name: str, run: dict, result: dict) -> dict:
    """The figures issue 10 sets targets for, their limits, and whether each is met (None: not measured)."""
    period = run["controller_period_from_command_stamps"]
    p50 = run["controller_state_to_command_p50_ms_over_run"]
    one_way = result["baseline_ping_pong"]["one_way_estimate"].get("median_ms")
    timer_p99 = result["baseline_plain_timer_period"].get("p99_ms")
    figures = {
        "unanswered_fraction": period.get("missed_fraction"),
        "state_to_command_p50_ms": p50,
        "state_to_command_p50_over_one_way": round(p50 / one_way, 2) if p50 and one_way else None,
        "period_p99_over_timer_p99": (round(period["p99_ms"] / timer_p99, 2)
                                      if period.get("p99_ms") and timer_p99 else None),
        "design_delay_periods": None if run["design_delay_periods"] is None else int(run["design_delay_periods"]),
        "max_abs_tracking_error_m": run["max_abs_tracking_error_m"],
    }
    limits = TARGETS.get(name, {}) | COMMON_TARGETS
    return {key: {"value": figures[key], "limit": limit,
                  "met": None if figures[key] is None else figures[key] <= limit}
            for key, limit in limits.items()}


def summary_line(name: str, r: dict) -> str:
    p = r["controller_period_from_command_stamps"]
    lat = r["state_to_command_latency_here"]
    return (f"{name:9s} period med {p.get('median_ms')} p99 {p.get('p99_ms')} max {p.get('max_ms')} ms, "
            f"missed {100 * p.get('missed_fraction', float('nan')):.1f} %; latency med {lat.get('median_ms')} "
            f"p99 {lat.get('p99_ms')} max {lat.get('max_ms')} ms; plant latency p50 {r['plant_latency_p50_ms']} ms; "
            f"max |error| {r['max_abs_tracking_error_m']} m; plant: {r['plant_message']}"
            + (f"; after the hogs: {r['recovery_after_hog']}" if r.get("recovery_after_hog") else ""))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=10.0, help="measurement of each node run [s]")
    parser.add_argument("--baseline", type=float, default=5.0, help="plain timer measurement [s]")
    parser.add_argument("--variants", default="before,state,realtime_single,realtime,composed",
                        help=f"comma list of {list(VARIANTS)}")
    parser.add_argument("--hog", type=int, default=0, metavar="N",
                        help="run N busy loops beside the baselines and the nodes (load), then measure the recovery")
    parser.add_argument("--recovery", type=float, default=2.0,
                        help="with --hog: seconds measured after the hogs stop")
    parser.add_argument("--profile", action="store_true", help="also time each hop of the loop in this process")
    parser.add_argument("--trajectory", default="sine_2")
    parser.add_argument("--controller", default="ffopid")
    parser.add_argument("--config", type=Path, default=ROOT / "config" / "pantograph.yaml")
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "realtime.json")
    parser.add_argument("--delay-study", action="store_true",
                        help="also the in-process loop with an artificial delay (about 1 min)")
    parser.add_argument("--transport", choices=("default", "udp"), default="default",
                        help="Fast DDS transport of every process: ROS's default (shared memory and UDP) or "
                             "config/fastdds_udp_localhost.xml (docs/reliability.md, 'Transport')")
    args = parser.parse_args(argv)
    from ros_harness import transport_environment

    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    os.environ.update(transport_environment(args.transport))  # this process's contexts too (before any is made)
    unknown = [name for name in args.variants.split(",") if name not in VARIANTS]
    if unknown:
        parser.error(f"unknown variant(s) {unknown}; expected a comma list of {list(VARIANTS)}")
    if args.hog < 0:
        parser.error(f"--hog must be >= 0 busy loops, got {args.hog}")
    result = {
        "command": "python bench/bench_realtime.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "transport": args.transport,
        "cpu_count": os.cpu_count(),
        "load_average_before": os.getloadavg(),
        "rate_hz": 1000.0,
        "hog": args.hog,
    }
    from pantograph_control.core.loop_health import measure_nominal_id_call_ns

    with Hogs(args.hog):  # the baselines under the same load as the nodes
        result["nominal_id_call_us"] = round(measure_nominal_id_call_ns(50000) * 1e-3, 3)
        result |= {
            "baseline_plain_timer_period": baseline_timer(1000.0, args.baseline),
            "baseline_ping_pong": baseline_ping_pong(transport=args.transport),
            "executor_overhead": executor_overhead(),
        }
        if args.profile:
            result["hot_path_profile"] = hot_path_profile(args.config)
    result["runs"] = {}
    print(f"nominal ID call {result['nominal_id_call_us']} us (thread CPU, median; the unit of the ID-call figures)",
          flush=True)
    print("plain timer", result["baseline_plain_timer_period"], flush=True)
    print("ping-pong", result["baseline_ping_pong"]["round_trip"], flush=True)
    print("executor overhead", result["executor_overhead"], flush=True)
    if args.profile:
        print_hot_path(result["hot_path_profile"])
    for name in args.variants.split(","):
        run = realtime_system(args.duration, args.config, args.trajectory, args.controller, VARIANTS[name],
                              hog=args.hog, recovery_s=args.recovery, transport=args.transport)
        run["load_average_after"] = os.getloadavg()
        run["targets"] = target_figures(name, run, result)
        run["cpu_per_tick_id_calls"] = {process: round(us / result["nominal_id_call_us"], 1)
                                        for process, us in run["cpu_per_tick_us"].items()}
        result["runs"][name] = run
        print(summary_line(name, run), flush=True)
        print(f"{'':9s} CPU per tick: " + ", ".join(f"{process} {us} us = {run['cpu_per_tick_id_calls'][process]} ID calls"
                                                   for process, us in run["cpu_per_tick_us"].items()), flush=True)
        print(f"{'':9s} targets: " + ", ".join(f"{k} {v['value']} (<= {v['limit']}: {v['met']})"
                                              for k, v in run["targets"].items()), flush=True)
    if args.delay_study:
        result["inprocess_delay_study"] = inprocess_delay_study(args.trajectory)
    result["load_average_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
