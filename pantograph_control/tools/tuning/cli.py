"""``python -m pantograph_control.tools.tuning``: the report, the ``controller:`` section, the overlays
(docs/tuning.md; the options' help says which file each writes)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Sequence

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.settings import Rates
from pantograph_control.tools.config_args import add_config_argument, settings_from_args
from pantograph_control.tools.tuning.overlays import (
    OVERLAYS,
    TUNING_COMMAND,
    controller_section_yaml,
    delay_schedule_yaml,
    noise_free_overlay_yaml,
    realtime_overlay_yaml,
)
from pantograph_control.tools.tuning.procedure import TuningOptions, report_delay_margin, tune

#: Statistic of the bench's state-to-command latency the design delay is taken from: the median, the
#: delay of most ticks (docs/tuning.md, "Which d for real time").
DESIGN_LATENCY_STATISTIC = "median_ms"


def delay_periods_from_latency(latency_s: float, period_s: float) -> int:
    """Loop delay ``d`` [control periods] of a state-to-command latency [s]: ``max(1, ceil(latency / T))``
    (a command answering the state of ``t_k`` acts over ``[t_{k+d-1}, t_{k+d}]``)."""
    latency_s, period_s = float(latency_s), float(period_s)
    if not (math.isfinite(latency_s) and latency_s >= 0.0) or not period_s > 0.0:
        raise ValueError(f"expected a latency >= 0 s and a period > 0 s, got {latency_s!r} s, {period_s!r} s")
    return max(1, math.ceil(latency_s / period_s - 1e-9))


def measured_latency_s(bench_path, variant: str = "composed", statistic: str = DESIGN_LATENCY_STATISTIC) -> float:
    """``runs[variant].state_to_command_latency_here[statistic]`` [s] of a bench_realtime.py result."""
    try:
        runs = json.loads(Path(bench_path).read_text(encoding="utf-8"))["runs"]
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{bench_path}: expected a bench/bench_realtime.py result with 'runs' ({exc})") from exc
    if variant not in runs:
        raise ValueError(f"{bench_path} has no run {variant!r}; it has {sorted(runs)}")
    latency = runs[variant].get("state_to_command_latency_here", {})
    if statistic not in latency:
        raise ValueError(f"{bench_path}: run {variant!r} has no state_to_command_latency_here.{statistic} "
                         f"(has {sorted(latency)}; the run answered no state?)")
    return float(latency[statistic]) * 1e-3


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=TUNING_COMMAND, description="One documented tuning procedure for every "
                                     "registered controller (docs/tuning.md).")
    add_config_argument(parser)
    parser.add_argument("--write-yaml", action="store_true", help="print the controller: section instead of the report")
    parser.add_argument("--estimator-hint", default="model", choices=["desired", "model"],
                        help="Kalman prediction in the loop: model-based observer (what control_step.TrackingStep "
                        "feeds it: the force applied last) or the desired acceleration")
    parser.add_argument("--noise-force-fraction", type=float, help="bound (d) fraction of the force limit")
    parser.add_argument("--observer", default="kalman_disturbance", choices=["kalman_disturbance", "kalman"],
                        help="velocity estimator of bounds (b)-(d) (default: the disturbance observer of the noise "
                        "case)")
    parser.add_argument("--noise-free", action="store_true",
                        help="the design for exact positions and the plant's velocity: bounds (c), (d) without noise")
    parser.add_argument("--write-noise-free-overlay", metavar="PATH",
                        help="write the noise-free gains overlay to PATH (the shipped one: config/noise_free.yaml; "
                        "implies --noise-free)")
    parser.add_argument("--loop-delay-periods", type=int, default=1, help="loop delay d [control periods] of bounds "
                        "(b)-(d): 1 = lockstep/low latency (the shipped config/pantograph.yaml); real time: "
                        "ceil(state-to-command latency / T) (config/realtime.yaml)")
    parser.add_argument("--delay-from", metavar="REALTIME_JSON", help="take the loop delay from a "
                        "bench/bench_realtime.py result: d = max(1, ceil(latency / T)) of the run --delay-variant's "
                        "--delay-statistic")
    parser.add_argument("--delay-variant", default="composed", help="bench run to read (default: composed)")
    parser.add_argument("--delay-statistic", default=DESIGN_LATENCY_STATISTIC, choices=["median_ms", "p99_ms",
                        "max_ms"], help=f"state-to-command latency statistic (default {DESIGN_LATENCY_STATISTIC}: "
                        "the delay of most ticks)")
    parser.add_argument("--write-overlay", metavar="PATH",
                        help="write the whole real-time overlay of --layout for the delay")
    parser.add_argument("--control-hz", type=float, metavar="HZ", help="design for this control rate instead of "
                        "--config's rates.control_hz; with --write-overlay the overlay sets it (the lower-rate "
                        "overlays of pantograph_launch --check)")
    parser.add_argument("--layout", default="processes", choices=sorted(OVERLAYS), help="which deployment the "
                        "overlay is for: " + "; ".join(f"{name}: {entry[0]}" for name, entry in OVERLAYS.items()))
    parser.add_argument("--write-delay-schedule", metavar="PATH",
                        help="write the gain schedule over the loop delay (config/delay_schedule.yaml)")
    parser.add_argument("--schedule-delays", default="1-8", metavar="A-B",
                        help="design delays of --write-delay-schedule [periods] (default 1-8)")
    return parser


def _write(path: str, text: str, message: str) -> int:
    Path(path).write_text(text, encoding="utf-8")
    print(f"written {path} ({message})")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (``--help``)."""
    parser = _parser()
    args = parser.parse_args(argv)
    settings = settings_from_args(args, parser=parser)
    if args.control_hz is not None:
        try:  # the physics rate must stay an integer multiple of the new control rate
            settings = replace(settings, rates=Rates(control_hz=args.control_hz, physics_hz=settings.rates.physics_hz))
        except ConfigError as exc:
            parser.error(f"--control-hz {args.control_hz:g}: {exc}")
    if args.write_delay_schedule is not None:
        low, _, high = args.schedule_delays.partition("-")
        try:
            delays = range(int(low), int(high or low) + 1)
        except ValueError:
            parser.error(f"--schedule-delays must be A-B (integers), got {args.schedule_delays!r}")
        if not delays or delays[0] < 1:
            parser.error(f"--schedule-delays must be 1 <= A <= B, got {args.schedule_delays!r}")
        reports = [tune(settings, TuningOptions(loop_delay_periods=d)) for d in delays]
        return _write(args.write_delay_schedule, delay_schedule_yaml(reports, settings.rates.control_hz),
                      f"design delays {delays[0]}..{delays[-1]}")
    period_s = settings.rates.control_period_s
    delay, source = _loop_delay(args, parser, period_s)
    noise_free = args.noise_free or args.write_noise_free_overlay is not None
    options = TuningOptions(estimator_hint=args.estimator_hint, loop_delay_periods=delay,
                            observer_type=args.observer, position_noise=not noise_free)
    if args.noise_force_fraction is not None:
        options = replace(options, noise_force_fraction=args.noise_force_fraction)
    report = tune(settings, options)
    if args.write_noise_free_overlay is not None:
        return _write(args.write_noise_free_overlay, noise_free_overlay_yaml(report),
                      f"noise-free design: p = {report.sliding_pole_rad_s:g} rad/s")
    if args.delay_from is not None:  # warn when the run's p99 latency is a longer delay than the gains' margin
        try:
            tail = delay_periods_from_latency(measured_latency_s(args.delay_from, args.delay_variant, "p99_ms"),
                                              period_s)
        except ValueError:
            tail = 0
        margin = report_delay_margin(report, period_s)
        if tail > margin:
            print(f"warning: the p99 state-to-command latency of {args.delay_from} [{args.delay_variant}] is a loop "
                  f"delay of {tail} periods, beyond these gains' delay margin of {margin}: under that load the "
                  f"loop can leave the workspace; choose a larger --loop-delay-periods", file=sys.stderr)
    if args.write_overlay is not None:
        return _write(args.write_overlay, realtime_overlay_yaml(report, source, args.layout, args.control_hz),
                      f"design delay {delay} period(s): {source}")
    print(controller_section_yaml(report) if args.write_yaml else report.summary())
    if not args.write_yaml:
        print(f"delay margin              stable up to a loop delay of "
              f"{report_delay_margin(report, period_s)} period(s) ({source})")
    return 0


def _loop_delay(args, parser, period_s: float) -> tuple[int, str]:
    """``(d, the command that reproduces it)``, with every option the gains depend on."""
    comment = ""
    if args.delay_from is None:
        if args.loop_delay_periods < 1:
            parser.error(f"--loop-delay-periods must be >= 1 (1 = lockstep), got {args.loop_delay_periods}")
        d, options = args.loop_delay_periods, f"--loop-delay-periods {args.loop_delay_periods}"
    else:
        try:
            latency = measured_latency_s(args.delay_from, args.delay_variant, args.delay_statistic)
        except ValueError as exc:
            parser.error(str(exc))
        d = delay_periods_from_latency(latency, period_s)
        options = (f"--delay-from {args.delay_from} --delay-variant {args.delay_variant} "
                   f"--delay-statistic {args.delay_statistic}")
        comment = f"  # state -> command {args.delay_statistic[:-3]} {latency * 1e3:.3f} ms"
    if args.observer != parser.get_default("observer"):
        options += f" --observer {args.observer}"
    if args.control_hz is not None:
        options += f" --control-hz {args.control_hz:g}"
    return d, f"{TUNING_COMMAND} {options}{comment}"
