"""What bench_realtime.py compares the loop with: a plain rclpy timer, a JointState ping-pong to an echo
process (one way: half the round trip), an empty 1 kHz timer per executor; and :class:`Hogs` (``--hog``)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np

from _common import ros_node, spin_for, summary


class Hogs:
    """``n`` busy-loop processes (pure CPU, the normal scheduling class), stopped by :meth:`stop` (also on exit)."""

    def __init__(self, n: int):
        self.processes = [subprocess.Popen([sys.executable, "-c", "while True:\n    pass\n"], start_new_session=True)
                          for _ in range(n)]

    def stop(self) -> None:
        """Kill the hogs (again: a no-op)."""
        for process in self.processes:
            if process.poll() is None:
                process.kill()
            process.wait()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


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
    from sensor_msgs.msg import JointState

    out = {}
    for kind in ("single", "events"):
        for services in (True, False):
            with ros_node("overhead", executor=kind, start_parameter_services=services) as (node, executor):
                ticks = [0]
                node.create_timer(0.001, lambda: ticks.__setitem__(0, ticks[0] + 1))
                for i in range(3):
                    node.create_subscription(JointState, f"overhead_{i}", lambda m: None, 1)
                c0 = os.times()
                spin_for(executor, duration_s)
                c1 = os.times()
            cpu = c1.user + c1.system - c0.user - c0.system
            out[f"{kind}, parameter services {'on' if services else 'off'}"] = {
                "ticks_per_s": round(ticks[0] / duration_s, 1),
                "cpu_us_per_tick": round(1e6 * cpu / max(ticks[0], 1), 1),
                "cpu_fraction_of_a_core": round(cpu / duration_s, 3)}
    return out


def baseline_timer(rate_hz: float, duration_s: float) -> dict:
    """Periods of a plain rclpy timer at ``rate_hz`` for ``duration_s``."""
    stamps: list[int] = []
    with ros_node("baseline_timer") as (node, executor):
        node.create_timer(1.0 / rate_hz, lambda: stamps.append(time.perf_counter_ns()))
        spin_for(executor, duration_s, timeout_sec=0.1)
    return period_stats(np.diff(stamps), int(round(1e9 / rate_hz)))


def baseline_ping_pong(n: int = 2000, rate_hz: float = 1000.0, transport: str = "default") -> dict:
    """Round trip of a JointState to the self-check's echo process and back (reliable, depth 1), over ``transport``."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from pantograph_control.tools.selfcheck_timing import ping
    from ros_harness import ros_environment

    suffix = str(os.getpid())
    echo = subprocess.Popen([sys.executable, "-m", "pantograph_control.tools.selfcheck_timing", suffix],
                            env=ros_environment(transport=transport), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    rtt: list[int] = []
    sent: dict[int, int] = {}

    def on_pong(msg):
        k = msg.header.stamp.nanosec
        if k in sent:
            rtt.append(time.perf_counter_ns() - sent.pop(k))

    try:
        with ros_node("bench_ping", namespace=f"pantograph_selfcheck_{suffix}") as (node, executor):
            pub = node.create_publisher(JointState, "ping", qos)
            node.create_subscription(JointState, "pong", on_pong, qos)
            deadline = time.monotonic() + 20.0
            spin_for(executor, 20.0, lambda: pub.get_subscription_count() and node.count_publishers("pong"))
            msg, k = JointState(name=["slider_x", "slider_y", "slider_z"], effort=[0.0] * 3), 0
            while len(rtt) < 5 and time.monotonic() < deadline:  # warm up until the echo is matched both ways
                k += 1
                ping(pub, msg, k, sent, executor)
            rtt.clear()
            for k in range(k + 1, k + 1 + n):
                ping(pub, msg, k, sent, executor)
                time.sleep(max(0.0, 1.0 / rate_hz - 2e-4))
    finally:
        echo.terminate()
        try:
            echo.wait(5)
        except subprocess.TimeoutExpired:
            echo.kill()
    return {"round_trip": stats_ms(rtt), "one_way_estimate": stats_ms(np.asarray(rtt) / 2.0), "sent": n,
            "answered": len(rtt)}
