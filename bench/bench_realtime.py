"""Real-time mode at 1 kHz: loop period and state-to-command latency, against a plain rclpy timer.

Run (from the repository root, venv active)::

    python bench/bench_realtime.py --duration 10

1. Baseline: a plain rclpy timer at the control rate in this process
   (SingleThreadedExecutor), ``--baseline`` seconds; its callback records
   ``time.perf_counter_ns()``.
2. The three nodes in ``clock_mode: realtime`` as separate processes (as
   ``pantograph_launch`` starts them), ``--duration`` seconds. This process
   subscribes to ``tracking_error`` (stamped with the controller tick's ROS
   time, so consecutive stamps give the controller's loop period) and to
   ``force_command`` (stamped with the joint state it answers, so
   ``arrival - stamp`` is the state-to-command latency seen here: plant ->
   controller tick -> command -> this process). The nodes' own diagnostics
   (loop rate, overruns, latency at the plant) are recorded too.

Missed ticks: an interval ``dt > 1.5 T`` counts ``round(dt / T) - 1`` missed ticks
(for the node loop, a ``tracking_error`` sample lost on the way, best effort,
also counts as missed: an upper bound).
Writes ``bench/results/realtime.json``. Figures depend on the machine's load;
the JSON records the load average and the CPU count.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))


def _stats_ms(values_ns, period_ns=None) -> dict:
    v = np.asarray(values_ns, dtype=float)
    if v.size == 0:
        return {"n": 0}
    out = {
        "n": int(v.size),
        "median_ms": round(float(np.median(v)) * 1e-6, 4),
        "p99_ms": round(float(np.percentile(v, 99)) * 1e-6, 4),
        "max_ms": round(float(v.max()) * 1e-6, 4),
    }
    if period_ns is not None:
        late = v[v > 1.5 * period_ns]
        out["missed_ticks"] = int(np.sum(np.round(late / period_ns) - 1))
        out["missed_fraction"] = round(out["missed_ticks"] / (out["missed_ticks"] + v.size), 4)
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
    return _stats_ms(np.diff(stamps), int(round(1e9 / rate_hz)))


def realtime_system(duration_s: float, config: Path, trajectory: str, controller: str) -> dict:
    """Run the three nodes in real time and measure what the bench process sees."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from pantograph_control.nodes.conversions import time_to_ns
    from pantograph_control.nodes.qos import topic_qos
    from ros_harness import NodeProcesses, domain_id

    qos = topic_qos("realtime")
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench", namespace="pantograph", context=context)
    ticks: list[int] = []
    errors: list[list[float]] = []
    latency: list[int] = []
    diagnostics: dict = {}
    clock = node.get_clock()

    def on_error(msg):
        ticks.append(time_to_ns(msg.header.stamp))
        errors.append([msg.vector.x, msg.vector.y, msg.vector.z])

    def on_command(msg):
        latency.append(clock.now().nanoseconds - time_to_ns(msg.header.stamp))

    def on_diag(msg):
        for status in msg.status:
            diagnostics[status.name] = {kv.key: kv.value for kv in status.values} | {"message": status.message}

    # Deeper history than the nodes' depth 1: the bench must not drop samples it measures.
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    node.create_subscription(Vector3Stamped, "tracking_error", on_error,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    node.create_subscription(JointState, "force_command", on_command,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, qos.diagnostics)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    import tempfile

    log_dir = Path(tempfile.mkdtemp(prefix="bench_realtime_"))  # the nodes' output, if needed
    group = NodeProcesses(domain_id(), log_dir)
    common = {"clock_mode": "realtime", "trajectory.name": trajectory}
    try:
        group.start("plant", config, common)
        group.start("controller", config, common | {"controller.type": controller})
        group.start("trajectory", config, common)
        # Wait for the loop to close, then measure for duration_s.
        deadline = time.monotonic() + 60.0
        while not ticks and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        warmup = len(ticks)
        del ticks[:], errors[:], latency[:]
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        # One more diagnostics round from each node.
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        codes = group.stop()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    period_ns = 1_000_000
    ordered = np.sort(np.asarray(ticks, dtype=np.int64))
    err = np.abs(np.asarray(errors)) if errors else np.zeros((0, 3))
    return {
        "controller_period": _stats_ms(np.diff(ordered), period_ns),
        "state_to_command_latency": _stats_ms(latency),
        "max_abs_tracking_error_m": float(err.max()) if err.size else None,
        "samples_received": len(ticks),
        "warmup_samples": warmup,
        "node_diagnostics_at_end": diagnostics,
        "exit_codes": codes,
        "leftover_processes": group.leftovers(),
        "node_logs": str(log_dir),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=10.0, help="measurement of the node loop [s]")
    parser.add_argument("--baseline", type=float, default=5.0, help="plain timer measurement [s]")
    parser.add_argument("--trajectory", default="sine_2")
    parser.add_argument("--controller", default="ffopid")
    parser.add_argument("--config", type=Path, default=ROOT / "config" / "pantograph.yaml")
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "realtime.json")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    result = {
        "command": "python bench/bench_realtime.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "cpu_count": os.cpu_count(),
        "load_average_before": os.getloadavg(),
        "rate_hz": 1000.0,
        "baseline_plain_timer_period": baseline_timer(1000.0, args.baseline),
    }
    result["realtime_nodes"] = realtime_system(args.duration, args.config, args.trajectory, args.controller)
    result["load_average_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    summary = {k: result[k] for k in ("baseline_plain_timer_period",)}
    summary["controller_period"] = result["realtime_nodes"]["controller_period"]
    summary["state_to_command_latency"] = result["realtime_nodes"]["state_to_command_latency"]
    print(json.dumps(summary, indent=2))
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
