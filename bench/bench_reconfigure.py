"""Cost of a control tick that swaps in a new configuration, against a normal tick, in one run.

A parameter change is built in the parameter callback (``build_controller_config``) and swapped in by
:meth:`ControlLoop.step` at the next tick. Normal and swap ticks of a running loop (FFOPID or NRIC,
model-based Kalman observer, moving setpoint) interleaved, and the build itself: median and p99 [us]
per kind, printed and written to ``bench/results/reconfigure.json`` with the nominal ID call of the run.
"""

from __future__ import annotations

import os
import platform
import sys
import time

import numpy as np

from _common import bench_parser, bench_settings, id_call_us, write_result
from pantograph_control.core.control_loop import ControlLoop, build_controller_config
from pantograph_control.core.setpoints import SetpointWindow
from pantograph_control.core.settings import Settings

PERIOD_NS = 1_000_000
Q0 = np.array([0.1487, 0.0031, 0.0])

#: Parameter changes, as (name, function of the nested document and the swap number).
CHANGES = {
    "payload_kg": lambda d, i: d.__setitem__("payload_kg", [0.0, 2.0][i % 2]),
    "gains": lambda d, i: d["controller"]["ffopid"].__setitem__("gamma", [0.05, 0.06][i % 2]),
    "controller.type": lambda d, i: d["controller"].__setitem__("type", ["nric", "ffopid"][i % 2]),
    "estimator": lambda d, i: d["estimator"].__setitem__("acceleration_noise_variance_m2_s4", [10.0, 20.0][i % 2]),
}


def _document():
    document = bench_settings().to_mapping()
    document["controller"]["type"] = "ffopid"
    document["estimator"]["type"] = "kalman"
    return document


def _moving_window(n: int) -> SetpointWindow:
    """``n`` periods of a 0.5 Hz sine of 1 cm amplitude (0.5 cm along z) about Q0."""
    w, shape = 2 * np.pi * 0.5, 0.01 * np.array([1.0, 1.0, 0.5])
    wt = w * np.arange(n)[:, None] * 1e-3
    return SetpointWindow(np.arange(n) * PERIOD_NS, Q0 + shape * np.sin(wt), shape * w * np.cos(wt),
                          -shape * w**2 * np.sin(wt))


def _stats(samples_s) -> dict:
    us = np.asarray(samples_s) * 1e6
    return {"median_us": round(float(np.median(us)), 2), "p99_us": round(float(np.percentile(us, 99)), 2),
            "count": int(us.size)}


def measure(change: str, swaps: int, normal_per_swap: int) -> dict:
    """Normal-tick, swap-tick and build times for one kind of change."""
    document = _document()
    ticks = swaps * (normal_per_swap + 1) + 100
    loop = ControlLoop(build_controller_config(Settings.from_document(document)), hold_when_uncovered=True)
    loop.add_window(_moving_window(ticks + 10))
    normal, swap, build = [], [], []
    k = 0
    for _ in range(100):  # warm up (first calls, caches)
        loop.step(k * PERIOD_NS, Q0, np.zeros(3))
        k += 1
    for i in range(swaps):
        for _ in range(normal_per_swap):
            t0 = time.perf_counter()
            loop.step(k * PERIOD_NS, Q0, np.zeros(3))
            normal.append(time.perf_counter() - t0)
            k += 1
        CHANGES[change](document, i)
        t0 = time.perf_counter()
        config = build_controller_config(Settings.from_document(document))  # the parameter callback's work
        build.append(time.perf_counter() - t0)
        loop.reconfigure(config)
        t0 = time.perf_counter()
        loop.step(k * PERIOD_NS, Q0, np.zeros(3))
        swap.append(time.perf_counter() - t0)
        k += 1
        assert loop.config is config
    result = {"normal_tick": _stats(normal), "swap_tick": _stats(swap), "build_in_callback": _stats(build)}
    result["swap_over_normal_median"] = round(result["swap_tick"]["median_us"] / result["normal_tick"]["median_us"], 3)
    return result


def main(argv=None) -> int:
    parser = bench_parser(__doc__, "reconfigure.json")
    parser.add_argument("--swaps", type=int, default=300, help="swap ticks per kind of change")
    parser.add_argument("--normal-per-swap", type=int, default=9, help="normal ticks between two swaps")
    args = parser.parse_args(argv)
    id_us = id_call_us()
    results = {}
    for change in CHANGES:
        results[change] = measure(change, args.swaps, args.normal_per_swap)
        normal, swap, build = (results[change][key] for key in ("normal_tick", "swap_tick", "build_in_callback"))
        print(f"{change:16s} normal tick {normal['median_us']:7.1f} us (p99 {normal['p99_us']:7.1f}), "
              f"swap tick {swap['median_us']:7.1f} us (p99 {swap['p99_us']:7.1f}), "
              f"ratio {results[change]['swap_over_normal_median']:.2f}; "
              f"build in the callback {build['median_us']:8.1f} us")
    print(f"nominal ID call {id_us:.2f} us")
    write_result(args.out, {
        "python": platform.python_version(), "machine": platform.machine(), "load_average": os.getloadavg(),
        "swaps": args.swaps, "normal_per_swap": args.normal_per_swap, "nominal_id_call_us": id_us,
        "results": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
