"""Real-time mode at 1 kHz: loop period, state-to-command latency and tracking, against two baselines.

``python bench/bench_realtime.py --duration 10``. In one run, on one machine load: a plain rclpy timer
(``--baseline`` s), a JointState ping-pong to an echo process, then the three nodes in ``clock_mode:
realtime`` for ``--duration`` s per variant of :data:`VARIANTS`. ``--hog N``: N busy loops beside
everything, then ``--recovery`` s after they stop; ``--profile``: each hop timed in this process.
``nominal_id_call_us`` is the unit of ``cpu_per_tick_id_calls``; docs/reliability.md reads the figures.
Writes ``bench/results/realtime.json``.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

import numpy as np

from _common import (CONFIG, ROOT, bench_parser, bench_settings, bench_trajectory, command_line, id_call_us,
                     process_cpu_s, ros_domain, ros_node, spin_for, write_result)
from bench_hot_path import hot_path_profile, print_hot_path
from _ros_baselines import Hogs, baseline_ping_pong, baseline_timer, executor_overhead, period_stats, stats_ms

SINGLE = {"PANTOGRAPH_EXECUTOR": "single"}
#: ``before``: the controller on its own timer, lockstep gains; ``state``: commands at each state's
#: arrival; ``realtime*``: config/realtime.yaml (what ships: the default executor); ``composed``: one
#: process, one EventsExecutor; ``*_fifo`` (opt-in): SCHED_FIFO and locked memory (root or rtprio).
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


def _recovery(arrivals_ns, stop_ns: int, period_ns: int, window_s: float = 0.1) -> dict:
    """``resumed_after_s``: the first ``window_s`` window after ``stop_ns`` (the hogs stopped) holding
    90 % of the control rate's commands, relative to ``stop_ns`` (None: never)."""
    t = np.sort(np.asarray(arrivals_ns, dtype=np.int64))
    t = t[t >= stop_ns]
    window_ns = int(window_s * 1e9)
    need = 0.9 * window_ns / period_ns
    for i in range(t.size):
        if np.searchsorted(t, t[i] + window_ns) - i >= need:
            return {"resumed_after_s": round((t[i] - stop_ns) * 1e-9, 4), "window_s": window_s}
    return {"resumed_after_s": None, "window_s": window_s}


class _Listener:
    """This process's view of the loop on ``node``: ``commands`` (state stamp, arrival here) [ns], ``states``
    (arrival - stamp) [ns], tracking ``errors``, the nodes' ``diagnostics`` and their figures while ``measuring``."""

    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        from pantograph_control.nodes.conversions import time_to_ns
        from pantograph_control.nodes.qos import topic_qos

        self.clock = node.get_clock()
        self.commands: list[tuple[int, int]] = []
        self.states: list[int] = []
        self.errors: list[tuple[int, list[float]]] = []
        self.diagnostics: dict = {}
        self.windows: dict[str, list[float]] = {}
        self.measuring = False
        # Deeper history than the nodes' depth 1: the bench must not drop samples it measures.
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        best_effort = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
        ns, now = time_to_ns, lambda: self.clock.now().nanoseconds
        node.create_subscription(JointState, "force_command",
                                 lambda msg: self.commands.append((ns(msg.header.stamp), now())), reliable)
        node.create_subscription(JointState, "joint_states",
                                 lambda msg: self.states.append(now() - ns(msg.header.stamp)), best_effort)
        node.create_subscription(Vector3Stamped, "tracking_error", lambda msg: self.errors.append(
            (ns(msg.header.stamp), [msg.vector.x, msg.vector.y, msg.vector.z])), best_effort)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, topic_qos("realtime").diagnostics)

    def _on_diag(self, msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            self.diagnostics[status.name] = values | {"message": status.message}
            for key in ("state_to_command_p50_ms", "latency_p50_ms"):
                if self.measuring and key in values:
                    self.windows.setdefault(f"{status.name.rsplit('/', 1)[-1]}.{key}", []).append(float(values[key]))

def _start_nodes(group, config: Path, trajectory: str, controller: str, variant: dict, start_delay_s: float):
    """Start the nodes of ``variant`` (separate processes, or one composed) in ``clock_mode: realtime``."""
    from pantograph_control.tools.tuning import overlay_parameters  # an overlay as -p overrides

    common = {"clock_mode": "realtime", "trajectory.name": trajectory}
    ctrl = {k: v for k, v in variant.items() if not k.startswith("_")} | {"controller.type": controller}
    params_files, overlays = [config], {}
    for key in ("_gains", "_scheduling"):  # composed: layered after the file, as pantograph_launch does
        if key in variant and variant.get("_composed"):
            params_files.append(ROOT / variant[key])
        elif key in variant:
            overlays[key] = overlay_parameters(ROOT / variant[key])
    ctrl |= overlays.get("_gains", {})
    scheduling = overlays.get("_scheduling", {})  # scheduling.thread_priority and lock_memory: plant and controller
    per_node = {"plant": common | scheduling, "controller": common | ctrl | scheduling,
                "trajectory": common | {"trajectory.start_delay_s": start_delay_s}}
    if variant.get("_composed"):
        group.start_composed(params_files, per_node)
    else:
        for name, parameters in per_node.items():
            group.start(name, config, parameters)


def realtime_system(duration_s: float, config: Path, trajectory: str, controller: str, variant: dict,
                    hog: int = 0, recovery_s: float = 2.0, transport: str = "default") -> dict:
    """Run the three nodes in real time (``hog`` busy loops beside them, over ``transport``) and measure."""
    from ros_harness import NodeProcesses, domain_id

    log_dir = Path(tempfile.mkdtemp(prefix="bench_realtime_"))  # the nodes' output, if needed
    group = NodeProcesses(domain_id(), log_dir, transport)
    start_delay_s = 1.0
    with ros_node("bench", namespace="pantograph", executor="events") as (node, executor), \
            mock.patch.dict(os.environ, variant.get("_env", {})):
        listener = _Listener(node)
        hogs = Hogs(hog)
        try:
            _start_nodes(group, config, trajectory, controller, variant, start_delay_s)
            spin_for(executor, 60.0, lambda: listener.commands)  # the loop closed, then the motion started
            spin_for(executor, start_delay_s + 0.5)
            warmup = len(listener.commands)
            del listener.commands[:], listener.states[:], listener.errors[:]
            listener.measuring = True
            cpu_before, start = {p.name: process_cpu_s(p.pid) for p in group.processes}, time.monotonic()
            spin_for(executor, duration_s)
            ticks = (time.monotonic() - start) * 1000.0  # control periods of the measurement
            cpu_per_tick_us = {p.name: round((process_cpu_s(p.pid) - cpu_before[p.name]) * 1e6 / ticks, 1)
                               for p in group.processes}
            listener.measuring = False
            commands, states, errors = list(listener.commands), list(listener.states), list(listener.errors)
            recovery = None
            if hogs.processes:
                hogs.stop()
                stop_ns = listener.clock.now().nanoseconds
                spin_for(executor, recovery_s)
                recovery = _recovery([a for _, a in listener.commands[len(commands):]], stop_ns, 1_000_000)
            spin_for(executor, 1.5)  # one more diagnostics round from each node
        finally:
            hogs.stop()
            codes = group.stop()
    diagnostics, windows = listener.diagnostics, listener.windows
    plant = diagnostics.get("pantograph/plant_node", {})
    ctrl_diag = diagnostics.get("pantograph/controller_node", {})
    if recovery is not None:
        recovery |= {"braking_at_end": plant.get("braking"), "brake_engagements": plant.get("brake_engagements")}
    stamps = np.array(sorted({s for s, _ in commands}), dtype=np.int64)
    arrivals = np.array([a for _, a in commands], dtype=np.int64)
    err = np.abs(np.array([e for _, e in errors])) if errors else np.zeros((0, 3))
    return {
        "variant": variant,
        "controller_period_from_command_stamps": period_stats(np.diff(stamps), 1_000_000),
        "command_arrival_interval_here": stats_ms(np.diff(arrivals)),
        "state_to_command_latency_here": stats_ms([a - s for s, a in commands]),
        "state_stamp_to_arrival_here": stats_ms(states),
        "controller_state_to_command_p50_ms": ctrl_diag.get("state_to_command_p50_ms"),
        # Median over the node's 1 s reports during the measurement (the key above: its last report).
        "controller_state_to_command_p50_ms_over_run": _median_or_none(
            windows.get("controller_node.state_to_command_p50_ms")),
        "plant_latency_p50_ms_over_run": _median_or_none(windows.get("plant_node.latency_p50_ms")),
        "design_delay_periods": ctrl_diag.get("design_delay_periods"),
        "plant_latency_p50_ms": plant.get("latency_p50_ms"), "cpu_per_tick_us": cpu_per_tick_us,
        "max_abs_tracking_error_m": round(float(err.max()), 6) if err.size else None,
        "tracking_error_samples": len(errors),
        "plant_message": plant.get("message"), "plant_stopped": str(plant.get("message", "")).startswith("stopped"),
        "commands_received": len(commands), "warmup_commands": warmup, "hog": hog, "recovery_after_hog": recovery,
        "node_diagnostics_at_end": diagnostics, "exit_codes": codes, "leftover_processes": group.leftovers(),
        "node_logs": str(log_dir),
    }


def inprocess_delay_study(trajectory: str, extra_delays=(0, 2, 4, 6, 9, 12), duration_s: float = 2.0) -> dict:
    """Max end-effector error of FFOPID in process (PyBullet plant) with the loop delay ``d = 1 + extra``,
    for the lockstep gains (config/pantograph.yaml) and the real-time gains (config/realtime.yaml)."""
    from dataclasses import replace

    from pantograph_control.core.closed_loop import run_closed_loop
    from pantograph_control.core.composition import build_control_stack
    from pantograph_control.core.perturbations import DelayedPlant
    from pantograph_sim.plant import Plant

    s, realtime = bench_settings(), bench_settings("config/realtime.yaml")
    gains = {"lockstep gains (d = 1)": s.controller,
             f"real-time gains (d = {realtime.realtime.design_delay_periods})": realtime.controller}
    out: dict = {"trajectory": trajectory, "duration_s": duration_s, "max_abs_error_m": {}}
    for name, cs in gains.items():
        row = {}
        for d in (1 + extra for extra in extra_delays):
            stack = build_control_stack(replace(s, controller=cs), controller_type="ffopid")
            with Plant(s) as plant:
                try:
                    r = run_closed_loop(stack.controller, bench_trajectory(trajectory, s),
                                        DelayedPlant(plant, d), s.rates.control_hz, duration_s=duration_s,
                                        estimator=stack.estimator)
                    row[f"d={d}"] = float(np.abs(r.error_ee_m).max())
                except Exception as exc:  # diverged: left the workspace
                    row[f"d={d}"] = f"failed: {str(exc)[:80]}"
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


def _print_run(name: str, r: dict) -> None:
    """The summary of one node run: the loop's figures, its CPU per tick and the targets."""
    p, lat = r["controller_period_from_command_stamps"], r["state_to_command_latency_here"]
    print(f"{name:9s} period med {p.get('median_ms')} p99 {p.get('p99_ms')} max {p.get('max_ms')} ms, "
          f"missed {100 * p.get('missed_fraction', float('nan')):.1f} %; latency med {lat.get('median_ms')} "
          f"p99 {lat.get('p99_ms')} max {lat.get('max_ms')} ms; plant latency p50 {r['plant_latency_p50_ms']} ms; "
          f"max |error| {r['max_abs_tracking_error_m']} m; plant: {r['plant_message']}"
          + (f"; after the hogs: {r['recovery_after_hog']}" if r.get("recovery_after_hog") else ""), flush=True)
    print(f"{'':9s} CPU per tick: " + ", ".join(f"{process} {us} us = {r['cpu_per_tick_id_calls'][process]} ID calls"
                                               for process, us in r["cpu_per_tick_us"].items()), flush=True)
    print(f"{'':9s} targets: " + ", ".join(f"{k} {v['value']} (<= {v['limit']}: {v['met']})"
                                          for k, v in r["targets"].items()), flush=True)


def main(argv=None) -> int:
    parser = bench_parser(__doc__, "realtime.json")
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
    parser.add_argument("--config", type=Path, default=CONFIG)
    parser.add_argument("--delay-study", action="store_true",
                        help="also the in-process loop with an artificial delay (about 1 min)")
    parser.add_argument("--transport", choices=("default", "udp"), default="default",
                        help="Fast DDS transport of every process: ROS's default (shared memory and UDP) or "
                             "config/fastdds_udp_localhost.xml (docs/reliability.md, 'Transport')")
    args = parser.parse_args(argv)
    from ros_harness import transport_environment

    ros_domain()
    os.environ.update(transport_environment(args.transport))  # this process's contexts too (before any is made)
    unknown = [name for name in args.variants.split(",") if name not in VARIANTS]
    if unknown:
        parser.error(f"unknown variant(s) {unknown}; expected a comma list of {list(VARIANTS)}")
    if args.hog < 0:
        parser.error(f"--hog must be >= 0 busy loops, got {args.hog}")
    result = {"command": command_line("bench_realtime.py", argv), "transport": args.transport,
              "cpu_count": os.cpu_count(), "load_average_before": os.getloadavg(), "rate_hz": 1000.0,
              "hog": args.hog}
    with Hogs(args.hog):  # the nominal ID call and the baselines, under the same load as the nodes
        result["nominal_id_call_us"] = round(id_call_us(50000), 3)
        result |= {
            "baseline_plain_timer_period": baseline_timer(1000.0, args.baseline),
            "baseline_ping_pong": baseline_ping_pong(transport=args.transport),
            "executor_overhead": executor_overhead(),
        }
        if args.profile:
            result["hot_path_profile"] = hot_path_profile(args.config)
    print(f"nominal ID call {result['nominal_id_call_us']} us (thread CPU, median; the unit of the ID-call figures)",
          flush=True)
    print("plain timer", result["baseline_plain_timer_period"], flush=True)
    print("ping-pong", result["baseline_ping_pong"]["round_trip"], flush=True)
    print("executor overhead", result["executor_overhead"], flush=True)
    if args.profile:
        print_hot_path(result["hot_path_profile"])
    result["runs"] = {}
    for name in args.variants.split(","):
        run = realtime_system(args.duration, args.config, args.trajectory, args.controller, VARIANTS[name],
                              hog=args.hog, recovery_s=args.recovery, transport=args.transport)
        run["load_average_after"] = os.getloadavg()
        run["targets"] = target_figures(name, run, result)
        run["cpu_per_tick_id_calls"] = {process: round(us / result["nominal_id_call_us"], 1)
                                        for process, us in run["cpu_per_tick_us"].items()}
        result["runs"][name] = run
        _print_run(name, run)
    if args.delay_study:
        result["inprocess_delay_study"] = inprocess_delay_study(args.trajectory)
    result["load_average_after"] = os.getloadavg()
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
