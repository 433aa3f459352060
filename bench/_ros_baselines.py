"""The baselines the real-time bench compares the loop with, and the load it runs beside.

A plain rclpy timer's periods, a JointState ping-pong to an echo process (one way: half the round
trip), the CPU per tick of an empty 1 kHz timer per executor, and :class:`Hogs` (busy loops for
``--hog``). Used by ``bench/bench_realtime.py``; imported as ``_ros_baselines``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np

from _common import spin_for, summary

__all__ = ["Hogs", "stats_ms", "period_stats", "executor_overhead", "baseline_timer", "baseline_ping_pong"]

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


def stats_ms(values_ns) -> dict:
    """``n``, median, p99 and max [ms] of times in ns (``{"n": 0}`` when there are none)."""
    return summary(values_ns, "ms", 1e-6, 4) if len(values_ns) else {"n": 0}


def period_stats(intervals_ns, period_ns) -> dict:
    """:func:`stats_ms` of the intervals, and the ticks missed (a gap of ``n T`` counts ``n - 1``)."""
    out = stats_ms(intervals_ns)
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
            c0 = os.times()
            spin_for(executor, duration_s)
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
    spin_for(executor, duration_s, timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    return period_stats(np.diff(stamps), int(round(1e9 / rate_hz)))


def baseline_ping_pong(n: int = 2000, rate_hz: float = 1000.0, transport: str = "default") -> dict:
    """Round trip of a JointState to an echo process and back (reliable, depth 1), over ``transport``."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from pantograph_control.tools.selfcheck_timing import ping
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
        spin_for(executor, 20.0, lambda: pub.get_subscription_count() and node.count_publishers("bench_pong"))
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
    return {"round_trip": stats_ms(rtt), "one_way_estimate": stats_ms(np.asarray(rtt) / 2.0), "sent": n,
            "answered": len(rtt)}
