"""Start the plant and controller nodes in real time and print their diagnostics once a second.

What a loaded machine does to the loop before any trajectory runs (docs/reliability.md): the plant's
loop rate, catch-up and dropped steps, brake; the controller's status, states answered, stale ticks.
``--repo`` selects the code under test.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from _common import ROOT, bench_parser, ros_node, spin_for

KEYS = ("state", "loop_rate_hz", "states_answered_fraction", "stale_ticks", "no_setpoint_ticks",
        "catch_up_steps", "dropped_steps", "braking", "commands")


def main(argv=None) -> int:
    parser = bench_parser(__doc__)
    parser.add_argument("--repo", type=Path, default=ROOT)
    parser.add_argument("--duration", type=float, default=6.0, help="how long to watch [s]")
    parser.add_argument("--domain", type=int, default=32, help="ROS_DOMAIN_ID (localhost-only discovery)")
    args = parser.parse_args(argv)
    repo = args.repo.resolve()
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONPATH=str(repo), PYTHONUNBUFFERED="1")
    env.pop("ROS_LOCALHOST_ONLY", None)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    params = ["--ros-args", "--params-file", str(repo / "config" / "pantograph.yaml"),
              "-p", "clock_mode:=realtime", "-p", "trajectory.name:=sine_2"]
    nodes = [["pantograph_control.nodes.plant_node"],
             ["pantograph_control.nodes.controller_node", "--params-file", str(repo / "config" / "realtime.yaml")]]
    procs = [subprocess.Popen([sys.executable, "-m", node[0]] + params + node[1:], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for node in nodes]
    from diagnostic_msgs.msg import DiagnosticArray

    def show(msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            print(f"{time.monotonic():.2f} {status.name}: "
                  + ", ".join(f"{k}={values[k]}" for k in KEYS if k in values), flush=True)

    try:
        with ros_node("diagnostics_probe") as (probe, executor):
            probe.create_subscription(DiagnosticArray, "/diagnostics", show, 10)
            spin_for(executor, args.duration, timeout_sec=0.1)
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.wait(10)
    print(f"load average {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
