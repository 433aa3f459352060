"""What ``pantograph_launch --check`` times: the hot path's parts on the thread clock (another process's load
does not count), the executor's CPU, the DDS latency (wall time)."""

from __future__ import annotations

import contextlib
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from types import SimpleNamespace

import numpy as np
import rclpy
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from pantograph_control.tools.processes import ManagedProcess

#: Layouts, in the order of preference at one rate: on 2 cores the composed one is the real-time deployment.
LAYOUTS = ("composed", "processes")


def nominal_id_call_us(seconds: float = 0.3) -> float:
    """Median thread-CPU time of one nominal inverse-dynamics call [us], over about ``seconds`` at 5 us a call."""
    from pantograph_control.core.loop_health import measure_nominal_id_call_ns

    return measure_nominal_id_call_ns(max(200, int(seconds / 5e-6))) * 1e-3


@dataclass
class TickCosts:
    """Thread-CPU per tick [ns] of each part of the loop at one rate (arrays of equal length)."""

    rate_hz: float
    parts: dict = field(default_factory=dict)  # name -> ndarray [ns]
    wall_ns: int = 0
    cpu_ns: int = 0

    def thread_costs(self, layout: str, executor_ns: float) -> dict:
        """Per-tick cost [ns] of each loop thread of ``layout``: one composed, or the plant and the controller."""
        p = self.parts
        if layout == "composed":
            return {"composed": p["physics"] + p["state messages"] + p["control"] + p["command messages"]}
        return {"plant": p["physics"] + p["state messages"] + p["command parse"] + executor_ns,
                "controller": p["state parse"] + p["control"] + p["command messages"] + executor_ns}


def overlay_settings(layout: str, rate_hz: float):
    """config/pantograph.yaml with the layout's real-time overlay at ``rate_hz`` over it, in real time, sine_2."""
    from pantograph_control.core.parameter_file import find_share_file
    from pantograph_control.core.settings import load_settings
    from pantograph_control.tools.realtime_overlays import overlay_path

    settings = load_settings(find_share_file("config/pantograph.yaml"), find_share_file(overlay_path(layout, rate_hz)))
    return replace(settings, clock_mode="realtime", trajectory=replace(settings.trajectory, name="sine_2"))


def time_ticks(settings, seconds: float, publishers) -> TickCosts:
    """Time each part of the composed loop's tick of ``settings`` (:func:`overlay_settings`) for ``seconds`` of
    CPU (at most twice that of wall time), publishing on ``publishers`` (:func:`loop_publishers`)."""
    import pantograph_control.nodes.conversions as cv
    from pantograph_control.core.control_loop import ControlLoop, build_controller_config
    from pantograph_control.core.setpoint_stream import build_trajectory_config, window_at
    from pantograph_sim.plant import Plant
    from pantograph_sim.plant_loop import check_force_command

    loop = ControlLoop(build_controller_config(settings), hold_when_uncovered=True)
    stream = build_trajectory_config(settings)
    decimation = settings.monitor_decimation
    state_writer, command_writer = cv.JointStateWriter(), cv.JointStateWriter()
    span = stream.point_spacing * (stream.window_points - 1)  # ticks per window
    parts = {name: [] for name in ("physics", "state messages", "state parse", "control", "command messages",
                                   "command parse")}
    clock = time.thread_time_ns
    with Plant(settings) as plant:
        plant.reset(stream.trajectory.sample(0.0).q_m)
        force = np.zeros(3)
        k = next_window = 0
        wall0, cpu0 = time.perf_counter_ns(), clock()
        budget_ns = seconds * 1e9  # of CPU; on a loaded machine at most twice that of wall time
        while (clock() - cpu0 < budget_ns and time.perf_counter_ns() - wall0 < 2 * budget_ns) or k < 20:
            if k >= next_window:  # the trajectory node's job, on another thread: not timed
                loop.add_window(window_at(stream, k, 0))
                next_window = k + span // 2
            t_ns = (k + 1) * stream.period_ns
            a = clock()
            plant.step(force)
            q, qd = plant.measure()
            ee = plant.end_effector()
            b = clock()
            state = state_writer.state(t_ns, q, qd, force)
            publishers.state.publish(state)
            publishers.ee.publish(cv.point_msg(t_ns, ee))
            c = clock()
            cv.parse_joint_state(state)
            d = clock()
            out = loop.step(t_ns, q, qd)
            e = clock()
            force = np.zeros(3) if out is None else out.force_N
            command = command_writer.command(t_ns, force)
            publishers.command.publish(command)
            if out is not None and k % decimation == 0:
                publishers.desired.publish(cv.point_msg(t_ns, out.E_desired_m))
                publishers.actual.publish(cv.point_msg(t_ns, out.E_m))
                publishers.error.publish(cv.vector_msg(t_ns, out.error_m))
            f = clock()
            cv.time_to_ns(command.header.stamp)  # the plant's intake: the stamp and the one check
            check_force_command(command.name, command.effort)
            g = clock()
            for name, ns in zip(parts, (b - a, c - b, d - c, e - d, f - e, g - f)):
                parts[name].append(ns)
            k += 1
        wall_ns, cpu_ns = time.perf_counter_ns() - wall0, clock() - cpu0
    warm = k // 10  # the first tenth: caches and the controller's start
    return TickCosts(settings.rates.control_hz, {name: np.asarray(v[warm:], dtype=float) for name, v in parts.items()},
                     wall_ns, cpu_ns)


@contextlib.contextmanager
def _private_node(name: str, suffix: str, executor_class=None, **options):
    """A node in a context of its own, in the namespace ``pantograph_selfcheck_<suffix>``, with an
    ``executor_class`` executor (None: none) on that context: ``(node, executor)``; shut down at the end."""
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node(name, namespace=f"pantograph_selfcheck_{suffix}", context=context, **options)
    executor = None if executor_class is None else executor_class(context=context)
    try:
        if executor is not None:
            executor.add_node(node)
        yield node, executor
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)


@contextlib.contextmanager
def loop_publishers():
    """The loop's publishers on a private namespace (no subscriber), in their own context."""
    from pantograph_control.nodes.qos import topic_qos

    qos = topic_qos("realtime")
    with _private_node("selfcheck", str(os.getpid()), start_parameter_services=False) as (node, _):
        yield SimpleNamespace(
            state=node.create_publisher(JointState, "joint_states", qos.joint_states),
            ee=node.create_publisher(PointStamped, "end_effector", qos.end_effector),
            command=node.create_publisher(JointState, "force_command", qos.force_command),
            desired=node.create_publisher(PointStamped, "desired_end_effector", qos.monitor),
            actual=node.create_publisher(PointStamped, "actual_end_effector", qos.monitor),
            error=node.create_publisher(Vector3Stamped, "tracking_error", qos.monitor))


def executor_overhead_us(seconds: float = 1.0) -> float:
    """Process CPU per tick [us] of an EventsExecutor serving an empty 1 kHz timer and 3 subscriptions:
    the wake-up path each node process pays per tick besides its own work (all its threads)."""
    ticks = [0]
    with _private_node("selfcheck_overhead", str(os.getpid()), EventsExecutor) as (node, executor):
        node.create_timer(0.001, lambda: ticks.__setitem__(0, ticks[0] + 1))
        for i in range(3):
            node.create_subscription(JointState, f"overhead_{i}", lambda msg: None, 1)
        cpu0, end = time.process_time_ns(), time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        cpu = time.process_time_ns() - cpu0
    return cpu * 1e-3 / max(ticks[0], 1)


def _ping_qos():
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)


def run_echo(suffix: str) -> int:
    """The echo process of :func:`ping_pong_one_way_ms`: answers each ping until stopped."""
    with _private_node("selfcheck_echo", suffix, SingleThreadedExecutor) as (node, executor):
        pong = node.create_publisher(JointState, "pong", _ping_qos())
        node.create_subscription(JointState, "ping", pong.publish, _ping_qos())
        with contextlib.suppress(KeyboardInterrupt):
            while node.context.ok():
                executor.spin_once(timeout_sec=0.1)
    return 0


def start_echo() -> ManagedProcess:
    """The echo process (:func:`run_echo`), started early: its start-up overlaps the in-process timing."""
    return ManagedProcess("selfcheck echo", [sys.executable, "-m", "pantograph_control.tools.selfcheck_timing",
                                             str(os.getpid())], output=None)


def ping(pub, msg, k: int, sent: dict, executor, timeout_s: float = 0.05) -> None:
    """Publish ``msg`` stamped ``k`` (``sent[k]``: its send time) and spin ``executor`` until the pong's callback
    took ``k`` out of ``sent``, or ``timeout_s`` passed."""
    msg.header.stamp.nanosec = k
    sent.clear()
    sent[k] = time.perf_counter_ns()
    pub.publish(msg)
    wait = time.monotonic() + timeout_s
    while k in sent and time.monotonic() < wait:
        executor.spin_once(timeout_sec=0.01)


def ping_pong_one_way_ms(seconds: float = 1.0, rate_hz: float = 1000.0) -> float | None:
    """Median one-way DDS latency [ms]: half the round trip of a JointState to :func:`start_echo`'s process and
    back (None when the echo is not matched within ``max(5, 4 seconds)`` s)."""
    sent: dict[int, int] = {}
    rtt: list[int] = []

    def on_pong(msg):
        start = sent.pop(msg.header.stamp.nanosec, None)
        if start is not None:
            rtt.append(time.perf_counter_ns() - start)

    with _private_node("selfcheck_ping", str(os.getpid()), SingleThreadedExecutor) as (node, executor):
        pub = node.create_publisher(JointState, "ping", _ping_qos())
        node.create_subscription(JointState, "pong", on_pong, _ping_qos())
        deadline = time.monotonic() + max(5.0, 4.0 * seconds)
        while (pub.get_subscription_count() == 0 or node.count_publishers("pong") == 0) \
                and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        msg = JointState(name=["slider_x", "slider_y", "slider_z"], effort=[0.0, 0.0, 0.0])
        k, warm, end = 0, 5, None
        while time.monotonic() < deadline and (end is None or time.monotonic() < end):
            k += 1
            ping(pub, msg, k, sent, executor)
            if end is None and len(rtt) >= warm:  # matched both ways: measure from here
                rtt.clear()
                end = time.monotonic() + seconds
            time.sleep(max(0.0, 1.0 / rate_hz - 2e-4))
    return float(np.median(rtt)) * 0.5e-6 if end is not None and rtt else None


def fifo_permitted() -> str | None:
    """None if this user may give a thread SCHED_FIFO (tried on a short-lived thread), else the reason."""
    def attempt():
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except (OSError, AttributeError) as exc:  # AttributeError: no SCHED_FIFO on this platform
            return str(exc)

    with ThreadPoolExecutor(1, thread_name_prefix="selfcheck fifo probe") as pool:  # its end drops the policy
        return pool.submit(attempt).result()


if __name__ == "__main__":
    sys.exit(run_echo(sys.argv[1]))
