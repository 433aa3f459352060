"""``pantograph_report``: the command line and the Markdown report (tracking metrics and recording tables)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Sequence

from pantograph_control.core.closed_loop import RunMetrics
from pantograph_control.tools.arg_types import number
from pantograph_control.tools.progress import progress_bar
from pantograph_control.tools.report.bag import (DEFAULT_TRANSIENT_S, ReportError, RunSeries, read_bag,
                                                 series_metrics, trim)
from pantograph_control.tools.report.plots import animate_run, plot_runs


def _fmt(value: float) -> str:
    if value == 0 or not math.isfinite(value):
        return f"{value:g}"
    return f"{value:.3g}" if 1e-3 <= abs(value) < 1e4 else f"{value:.2e}"


def _gaps_cell(run: RunSeries) -> str:
    if not run.checks:
        return "not checked"
    missing = sum(c.missing for c in run.checks)
    if not run.gaps_s:
        return "none"
    return f"**{len(run.gaps_s)} gaps, {missing} samples missing**"


def metrics_table(rows: Sequence[tuple[str, RunMetrics, RunSeries]]) -> str:
    """Markdown table, one row per (label, metrics, run)."""
    head = (
        "| run | max \\|e\\| [m] | RMS \\|e\\| [m] | transient max [m] | steady max [m] | steady RMS [m] "
        "| peak f x/y/z [N] | RMS df/dt x/y/z [N/s] | saturated [%] | duration [s] | gaps |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for label, m, run in rows:
        lines.append(
            f"| {label} | {_fmt(m.max_error_m)} | {_fmt(m.rms_error_m)} "
            f"| {_fmt(m.start_max_error_m)} | {_fmt(m.steady_max_error_m)} "
            f"| {_fmt(m.steady_rms_error_m)} | {' / '.join(f'{v:.1f}' for v in m.peak_force_N)} "
            f"| {' / '.join(_fmt(v) for v in m.rms_force_rate_N_s)} | {100 * m.saturation_fraction:.1f} "
            f"| {run.t_s[-1] - run.t_s[0]:.3f} | {_gaps_cell(run)} |"
        )
    return head + "\n".join(lines) + "\n"


def recording_table(runs: Sequence[RunSeries]) -> str:
    """Markdown table of each run's topics: messages, samples on the control-period grid, gaps."""
    lines = ["| run | topic | messages | samples | expected | missing | gaps (t [s]) |",
             "|---|---|---|---|---|---|---|"]
    for run in runs:
        for c in run.checks:
            where = ", ".join(f"{a:.3f}-{b:.3f}" for a, b in c.gaps_s[:5]) + (" ..." if len(c.gaps_s) > 5 else "")
            lines.append(f"| {run.label} | {c.topic} | {c.messages} | {c.samples} | {c.expected} "
                         f"| {c.missing} | {where or '-'} |")
    return "\n".join(lines) + "\n"


def write_report(runs: Sequence[RunSeries], out_dir, *, transient_s: float = DEFAULT_TRANSIENT_S,
                 title: str = "", animation: bool = False) -> Path:
    """Plots (and the first run's animation) plus ``report.md``; returns the Markdown file's path."""
    out = Path(out_dir)
    paths = plot_runs(runs, out, title=title)
    if animation:
        paths["animation"] = animate_run(runs[0], out / "animation.gif")
    rows = [(run.label, series_metrics(run, transient_s), run) for run in runs]
    sources = "; ".join(f"{run.label}: {run.info.get('bag', '-')} ({run.info.get('time_base', '-')}, "
                        f"{run.info.get('clock_mode', '-')})" for run in runs)
    counted = "; ".join(f"{run.label}: the recorder counted "
                        + (f"{run.info['lost_by_recorder']} lost messages" if run.info.get("lost_by_recorder")
                           is not None else "no losses (not counted by this recorder)") for run in runs)
    text = [
        f"# Pantograph tracking report{': ' + title if title else ''}", "",
        "End-effector error e = E_des - E; max and RMS of its Euclidean norm. "
        f"Transient: the first {transient_s:g} s after the first sample; steady: the rest. "
        "Chatter: RMS of df/dt per axis over the control period and the share of samples with any axis at its "
        "force limit (the core's compute_metrics, as the in-process runs). Samples missing on a topic are left "
        "out, never interpolated, and counted under gaps.",
        "", metrics_table(rows), f"Sources: {sources}", "", "## Recording", "",
        f"Each control-rate topic's distinct stamps against the control period, over the run's span. {counted}.",
        "", recording_table(runs), "## Figures", "",
        *(f"![{name}]({path.name})" for name, path in paths.items()),
    ]
    report = out / "report.md"
    report.write_text("\n".join(text) + "\n", encoding="utf-8")
    return report


def main(argv: Sequence[str] | None = None) -> int:
    """``pantograph_report``: plots, an animation and a Markdown summary of recorded runs."""
    parser = argparse.ArgumentParser(prog="pantograph_report", description=main.__doc__)
    parser.add_argument("bags", nargs="+", help="bag directories (or .mcap/.db3 files)")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--labels", nargs="*", help="one label per bag (default: bag names)")
    parser.add_argument("--namespace", default="/pantograph",
                        help="namespace the nodes ran in, as given to the launcher (default: /pantograph)")
    parser.add_argument("--transient-s", type=number(0.0, inclusive=True, unit="s"), default=DEFAULT_TRANSIENT_S,
                        help="length of the start transient [s] (default %(default)s)")
    parser.add_argument("--title", default="")
    parser.add_argument("--end-s", type=number(0.0, unit="s"), default=None,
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
