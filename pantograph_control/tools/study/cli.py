"""``pantograph_experiment``: the study (or the demo) from the command line."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Sequence

from pantograph_control.core.controllers import CONTROLLERS
from pantograph_control.core.schema import ConfigError
from pantograph_control.tools.config_args import add_config_argument, config_error_text, config_paths
from pantograph_control.tools.study.demo import run_demo
from pantograph_control.tools.study.outputs import write_outputs
from pantograph_control.tools.study.plan import DEFAULT_SEEDS, plan_cases
from pantograph_control.tools.study.nodes import run_through_nodes
from pantograph_control.tools.study.runners import load_study_settings, run_cases, simulate_case

__all__ = ["main"]

#: Noise seeds per noisy cell of ``--quick`` (a small subset, a small statistic).
QUICK_SEEDS = 2


def main(argv: Sequence[str] | None = None) -> int:
    """``pantograph_experiment``: the paper's study, tabulated beside Table 3 and plotted."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["robustness"]:  # the Monte-Carlo study has its own options (tools/robustness)
        from pantograph_control.tools.robustness import main as robustness_main

        return robustness_main(argv[1:])
    parser = argparse.ArgumentParser(
        prog="pantograph_experiment", description=main.__doc__,
        epilog=f"Every registered controller runs every case: {', '.join(CONTROLLERS)}.")
    parser.add_argument("mode", nargs="?", choices=("run", "demo", "robustness"), default="run",
                        help="run: the study (default); demo: one case through the nodes, recorded and reported "
                             "(`pantograph_experiment robustness --help`: the Monte-Carlo robustness study)")
    parser.add_argument("--out", default=None,
                        help="output directory (default: results/experiment, or out/demo for the demo)")
    add_config_argument(parser)
    parser.add_argument("--through-nodes", action="store_true", help="run each case through the ROS nodes in lockstep")
    parser.add_argument("--jobs", type=int, default=None, help="parallel processes (default: all cores)")
    parser.add_argument("--quick", action="store_true", help="a small subset of the runs")
    parser.add_argument("--only", nargs="*", help="run ids (or substrings) to keep")
    parser.add_argument("--seeds", type=int, default=None,
                        help=f"noise seeds per noisy cell, plant.noise_seed 0..N-1 (default {DEFAULT_SEEDS}, "
                             f"{QUICK_SEEDS} with --quick); the noise-free cells run once")
    parser.add_argument("--no-plots", action="store_true")
    args = parser.parse_args(argv)
    if args.mode == "robustness":  # reached only when other options came first
        parser.error("robustness takes its own options: put it first (pantograph_experiment robustness --help)")
    if args.out is None:
        args.out = "out/demo" if args.mode == "demo" else "results/experiment"
    try:
        study = load_study_settings(*config_paths(args))  # the only reading of the files
    except (ConfigError, OSError) as exc:
        parser.error(config_error_text(exc))
    if args.mode == "demo":
        return run_demo(args.out, study)

    if args.seeds is None:
        args.seeds = QUICK_SEEDS if args.quick else DEFAULT_SEEDS
    if args.seeds < 1:
        parser.error(f"--seeds must be at least 1, got {args.seeds}")
    cases = plan_cases(quick=args.quick, seeds=args.seeds)
    if args.through_nodes:
        # In-process only: the run-time payload change (its node test: test_payload_estimation_nodes) and the
        # commanded motions (the nodes runner sends no commands; their node test: test_commanded_nodes).
        if commanded := sum(c.command is not None for c in cases):
            print(f"--through-nodes: the {commanded} commanded-motion runs are in-process only "
                  "(the nodes runner does not send commands); run them without --through-nodes")
        cases = [c for c in cases if c.payload_change_s is None and c.command is None]
    if args.only:
        cases = [c for c in cases if any(s in c.run_id for s in args.only)]
        if not cases:
            parser.error(f"--only {args.only} matches no run")
    backend, runner, jobs = ("nodes", run_through_nodes, 1) if args.through_nodes else \
        ("in-process", simulate_case, args.jobs)
    started = time.time()
    records = run_cases(cases, runner=runner, study=study, jobs=jobs, out_dir=args.out, backend=backend)
    meta = {"backend": backend, "runs": len(records), "quick": args.quick, "noise_seeds": args.seeds,
            "config": " + ".join(config_paths(args)) or "package default",
            "wall_time_s": round(time.time() - started, 1),
            "jobs": jobs or os.cpu_count()}
    paths = write_outputs(records, args.out, force_limit_N=study.settings().actuators.force_limit_N,
                          plots=not args.no_plots, meta=meta)
    bad = [r for r in records if r.status != "ok"]
    print(f"{len(records)} runs ({len(bad)} not ok) in {meta['wall_time_s']} s")
    print(f"table:   {paths['results_md']}")
    print(f"records: {paths['results_json']}")
    if "table3_png" in paths:
        print(f"plots:   {Path(args.out) / 'plots'}/<case>/*.png and {paths['table3_png']}")
    return 0
