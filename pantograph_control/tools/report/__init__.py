"""Plots, an animation and a Markdown summary of recorded pantograph runs (the paper's figures).

``pantograph_report BAG [BAG ...] --out DIR`` reads rosbag2 bags (ours or ``ros2 bag record``'s; sqlite3
or MCAP, through rosbags' ``AnyReader``) and writes ``ee_path.png`` (desired vs actual end-effector
path, Figs. 12, 25), ``joint_error.png`` (slider-space error per axis, Figs. 8, 13, 21, 26),
``forces.png`` (Figs. 10, 15, 23), ``animation.gif`` (``--animation``) and ``report.md`` (the core's
tracking metrics, one row per run, and each topic's stamps checked against the control period).
Several bags are drawn on the same axes.

Samples are joined on their ``header.stamp``, never interpolated: an instant missing on one topic is
left out, listed as a gap and shaded on the plots. A lockstep bag with a gap is refused (every lockstep
sample is published reliably); in real time a gap is a step between stamps longer than 1.5 of the
topic's own periods. The slider-space error is ``e / diag(J)`` (the kinematics are linear, eqs. 9-10).
No rclpy: rosbags, numpy and matplotlib (Agg).

Modules: :mod:`.series` (``RunSeries``, the checks and metrics of a run), :mod:`.bag` (reading and
joining a bag), :mod:`.plots`, :mod:`.animation`, :mod:`.markdown` (``report.md``), :mod:`.cli`.
"""

from pantograph_control.tools.report.bag import read_bag
from pantograph_control.tools.report.cli import main
from pantograph_control.tools.report.plots import _pyplot, plot_runs
from pantograph_control.tools.report.series import ReportError, RunSeries

__all__ = ["ReportError", "RunSeries", "read_bag", "plot_runs", "main", "_pyplot"]
