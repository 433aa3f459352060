"""``pantograph_experiment robustness``: the command line of the robustness study."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Sequence

from pantograph_control.tools.config_args import add_config_argument, config_paths

__all__ = ["main"]

#: Exit status of an interrupted study (as a shell reports SIGINT).
INTERRUPTED = 130


def main(argv: Sequence[str] | None = None) -> int:
    """Run or resume a robustness study; 0 when complete, 2 on bad input, 130 when interrupted."""
    from pantograph_control.tools.robustness.backends import DaskCluster, LocalPool, StudyError
    from pantograph_control.tools.robustness.sampling import controller_names
    from pantograph_control.tools.robustness.study import StudyPlan, run_study

    parser = argparse.ArgumentParser(
        prog="pantograph_experiment robustness",
        description="Monte-Carlo robustness study: every controller on the same perturbed worlds "
                    "(link masses, payload, noise, loop delay, trajectory and speed; see the robustness: "
                    "section of the parameter file).")
    parser.add_argument("--samples", type=int, help="number of perturbed worlds N (> 0)")
    parser.add_argument("--seed", type=int, help="seed S (>= 0): the same seed gives the same robustness.json")
    parser.add_argument("--out", help="study directory (new); robustness.json, robustness.md and plots/ go there")
    parser.add_argument("--resume", metavar="DIR", help="complete the interrupted study in DIR (only the missing samples)")
    add_config_argument(parser, "parameter YAML (one file, copied into the study directory)", repeatable=False)
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                        help="run the tasks on this Dask distributed scheduler instead of a local process pool")
    parser.add_argument("--jobs", type=int, help="local pool: worker processes (default: every core)")
    parser.add_argument("--batch-size", type=int, help="samples per task (default: automatic)")
    parser.add_argument("--duration-scale", type=float,
                        help="share of each trajectory that is run, in (0, 1] (default: robustness.duration_scale)")
    parser.add_argument("--only", type=int, nargs="+", metavar="K", help="run just these samples of the seed (reruns)")
    parser.add_argument("--no-plots", action="store_true", help="skip the plots")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    if (args.out is None) == (args.resume is None):
        parser.error("give either --out DIR (a new study) or --resume DIR (complete one)")
    if len(config_paths(args)) > 1:
        parser.error("the robustness study takes one --config file (it is copied into the study directory)")
    plan = None
    if args.out is not None:
        if args.samples is None and not args.only:
            parser.error("a new study needs --samples N (or --only K ...)")
        if args.seed is None:
            parser.error("a new study needs --seed S")
    elif any(v is not None for v in (args.samples, args.seed, args.only, args.duration_scale, args.config)):
        parser.error("--resume takes the plan and config of the study directory; "
                     "give no --samples, --seed, --only, --duration-scale or --config with it")
    backend = None
    try:
        if args.out is not None:
            samples = args.samples if args.samples is not None else max(args.only) + 1
            plan = StudyPlan(seed=args.seed, samples=samples, only=tuple(args.only) if args.only else None,
                             duration_scale=args.duration_scale, controllers=controller_names())
        if args.batch_size is not None and args.batch_size < 1:
            raise StudyError(f"--batch-size must be an integer >= 1, got {args.batch_size}")
        if args.scheduler and args.jobs is not None:
            raise StudyError("--jobs is for the local pool; a Dask cluster runs as many tasks as its workers "
                             "have threads")
        backend = DaskCluster(args.scheduler) if args.scheduler else LocalPool(args.jobs)
        print(f"robustness: {backend.describe()}", file=sys.stderr)
        run = run_study(args.out or args.resume, backend, plan=plan, config_path=(args.config or [None])[0],
                        resume=args.resume is not None, batch_size=args.batch_size,
                        progress=not args.no_progress, plots=not args.no_plots)
    except StudyError as exc:
        print(f"pantograph_experiment robustness: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        directory = args.out or args.resume
        print(f"\nrobustness: interrupted; the finished samples are in {directory}/samples.jsonl; "
              f"`pantograph_experiment robustness --resume {directory}` completes the study", file=sys.stderr)
        return INTERRUPTED
    finally:
        if backend is not None:
            backend.close()
    rate = run.ran / run.wall_s if run.wall_s > 0 else math.nan
    print(f"robustness: {run.ran} of {run.total} samples run in {run.wall_s:.1f} s ({rate:.2f} samples/s, "
          f"{run.tasks} tasks on {run.slots} slot(s))")
    print(f"records: {run.directory / 'robustness.json'}")
    print(f"table:   {run.directory / 'robustness.md'}")
    if not args.no_plots:
        print(f"plots:   {run.directory / 'plots'}/error_cdf.png, error_vs_parameters.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
