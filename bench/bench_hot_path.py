"""The loop thread's work per tick and its side jobs, in microseconds and in nominal inverse-dynamics calls.

Run (from the repository root, venv active)::

    python bench/bench_hot_path.py [--duration 5] [--ticks 4000] [--no-ros]

1. Without ROS (thread CPU): ``ControlLoop.step`` per controller and velocity source (the
   composed real-time configuration, sine_2), and the composed process's 20 Hz side jobs
   (``SetpointStream.window``, ``ControlLoop.screen``, ``ControlLoop.add_window``).
2. With ROS: bench/_hot_path_profile.py's ``hot_path_profile`` of the composed process.

The unit is the nominal ID call timed in this run (issue 17's budgets: 35 calls a tick, 0.2 ms
for any side job). Writes ``bench/results/hot_path.json``.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from _common import CONFIG, bench_parser, bench_settings, command_line, ros_domain, summary, write_result

CASES = (("ffopid", "measured"), ("ipid", "measured"), ("nric", "measured"), ("ffopid", "kalman"),
         ("ffopid", "kalman_disturbance"))


def _document(controller: str, estimator: str) -> dict:
    """config/pantograph.yaml + config/realtime_composed.yaml, as the composed process layers them."""
    document = bench_settings("config/realtime_composed.yaml").to_mapping()
    document["controller"]["type"] = controller
    document["estimator"]["type"] = estimator
    document["clock_mode"] = "realtime"
    document["trajectory"]["name"] = "sine_2"
    return document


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
        document = _document(controller, estimator)
        loop = ControlLoop(build_controller_config(document), hold_when_uncovered=True)
        trajectory = build_trajectory_config(document)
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
        from _hot_path_profile import hot_path_profile, print_hot_path

        result["hot_path_profile"] = hot_path_profile(CONFIG, args.duration)
        print_hot_path(result["hot_path_profile"])
    result["load_average_after"] = os.getloadavg()
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
