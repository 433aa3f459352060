"""``pantograph_report``: the command line of the report."""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from pantograph_control.tools.report.bag import read_bag, trim
from pantograph_control.tools.report.markdown import write_report
from pantograph_control.tools.report.series import DEFAULT_TRANSIENT_S, ReportError
from pantograph_control.tools.progress import progress_bar


def main(argv: Sequence[str] | None = None) -> int:
    """``pantograph_report``: plots, an animation and a Markdown summary of recorded runs."""
    parser = argparse.ArgumentParser(prog="pantograph_report", description=main.__doc__)
    parser.add_argument("bags", nargs="+", help="bag directories (or .mcap/.db3 files)")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--labels", nargs="*", help="one label per bag (default: bag names)")
    parser.add_argument("--namespace", default="/pantograph",
                        help="namespace the nodes ran in, as given to the launcher (default: /pantograph)")
    parser.add_argument("--transient-s", type=float, default=DEFAULT_TRANSIENT_S,
                        help="length of the start transient [s] (default %(default)s)")
    parser.add_argument("--title", default="")
    parser.add_argument("--end-s", type=float, default=None,
                        help="ignore samples after this time [s] (e.g. the trajectory's end)")
    parser.add_argument("--allow-gaps", action="store_true",
                        help="report a lockstep bag with missing samples (flagged) instead of refusing it")
    parser.add_argument("--animation", action=argparse.BooleanOptionalAction, default=False,
                        help="also write animation.gif of the first bag's run (default: off)")
    args = parser.parse_args(argv)
    if args.labels and len(args.labels) != len(args.bags):
        parser.error(f"--labels needs one label per bag ({len(args.bags)}), got {len(args.labels)}")
    labels = args.labels or [None] * len(args.bags)
    try:
        bar = progress_bar(len(args.bags) + 1, desc="pantograph_report", unit="step")
        runs = []
        for b, l in zip(args.bags, labels):
            bar.set_postfix_str(f"reading {b}")
            runs.append(read_bag(b, namespace=args.namespace, label=l, allow_gaps=args.allow_gaps or None))
            bar.update()
        bar.set_postfix_str("tables and plots")
        if args.end_s is not None:
            runs = [trim(run, args.end_s) for run in runs]
        report = write_report(runs, args.out, transient_s=args.transient_s, title=args.title,
                              animation=args.animation)
        bar.update()
        bar.close()
    except ReportError as exc:
        print(f"pantograph_report: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {report} and the plots beside it")
    return 0
