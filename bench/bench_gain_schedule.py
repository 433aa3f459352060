"""The delay's gain schedule in the closed loop: a loop delay that grows from 1 to d mid-run.

Per d and plant, three runs of sine_6 (``schedule_study.run_scheduled``): with the schedule, with the
gains designed for d all along (target: at most 1.5x its max error) and with the file's gains; then a
delay that comes and goes. Prints a markdown table; writes ``bench/results/gain_schedule.json``.
"""

from __future__ import annotations

import math
import sys
import time

from _common import bench_parser, bench_settings, id_call_us, write_result
from pantograph_control.tools.schedule_study import run_scheduled, step_delay


def _mm(x: float) -> str:
    return "diverged" if not math.isfinite(x) else f"{x * 1e3:.3g}"


def main(argv=None) -> dict:
    parser = bench_parser(__doc__, "gain_schedule.json", no_write=True)
    parser.add_argument("--delays", default="2,3,4,5,6,7,8")
    parser.add_argument("--plants", default="nominal,pybullet")
    parser.add_argument("--steps", default="0.3,1.0", help="times [s] at which the delay grows")
    parser.add_argument("--duration", type=float, default=1.5, help="simulated time of each run [s]")
    parser.add_argument("--trajectory", default="sine_6")
    args = parser.parse_args(argv)
    id_us = id_call_us()
    settings = bench_settings()
    rows, lines = [], ["| plant | delay from t | d | with the schedule [mm] | d-design [mm] | ratio | "
                       "d = 1 gains [mm] | switches |", "|---|---|---|---|---|---|---|---|"]
    cpu0 = time.process_time()
    for plant in args.plants.split(","):
        for at_s in (float(x) for x in args.steps.split(",")):
            for d in (int(x) for x in args.delays.split(",")):
                delay = step_delay(1, d, int(round(at_s * 1000)))
                common = dict(trajectory=args.trajectory, plant=plant)
                scheduled = run_scheduled(settings, delay, args.duration, **common)
                designed = run_scheduled(settings, delay, args.duration, schedule=False, design_delay=d, **common)
                lockstep = run_scheduled(settings, delay, args.duration, schedule=False, **common)
                ratio = scheduled.max_error_m / designed.max_error_m
                rows.append(dict(plant=plant, delay_from_s=at_s, d=d, scheduled_max_error_m=scheduled.max_error_m,
                                 designed_max_error_m=designed.max_error_m, ratio=ratio,
                                 lockstep_gains_max_error_m=lockstep.max_error_m, switches=scheduled.switches,
                                 lockstep_gains_failure=lockstep.failure))
                lines.append(f"| {plant} | {at_s:g} s | {d} | {_mm(scheduled.max_error_m)} | "
                             f"{_mm(designed.max_error_m)} "
                             f"| {ratio:.2f} | {_mm(lockstep.max_error_m)} | {scheduled.switches} |")
                print(lines[-1], flush=True)
    # A delay that comes and goes: up at once, back only after gain_schedule_hold_s (5 s) without it.
    comes_and_goes = run_scheduled(settings, lambda k: 6 if 500 <= k < 1500 else 1, 8.0, trajectory="sine_2")
    print("\n".join(["", *lines]))
    print(f"\ndelay 1 -> 6 at 0.5 s -> 1 at 1.5 s (sine_2, 8 s, nominal plant): max error "
          f"{_mm(comes_and_goes.max_error_m)} mm, switches {comes_and_goes.switches}")
    cpu = time.process_time() - cpu0
    print(f"nominal ID call here: {id_us:.2f} us; {cpu:.1f} s of CPU")
    report = {"benchmark": "bench/bench_gain_schedule.py " + " ".join(argv if argv is not None else sys.argv[1:]),
              "nominal_id_call_us": round(id_us, 3), "cpu_s": round(cpu, 1), "trajectory": args.trajectory,
              "duration_s": args.duration, "runs": rows,
              "comes_and_goes": {"delay": "1, 6 over [0.5, 1.5) s, 1", "max_error_m": comes_and_goes.max_error_m,
                                 "switches": comes_and_goes.switches}}
    write_result(args.out, report)
    return report


if __name__ == "__main__":
    main()
