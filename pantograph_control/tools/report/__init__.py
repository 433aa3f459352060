"""Plots, an animation and a Markdown summary of recorded pantograph runs (the paper's figures).

``pantograph_report BAG [BAG ...] --out DIR``: samples joined on their ``header.stamp``, never
interpolated; what it reads, checks and writes: docs/reproducing.md ("The report"). No rclpy.
Modules: :mod:`.bag` (reading, ``RunSeries``), :mod:`.plots` (figures, animation), :mod:`.cli` (and Markdown).
"""

from pantograph_control.tools.report.bag import ReportError, RunSeries, read_bag
from pantograph_control.tools.report.cli import main
from pantograph_control.tools.report.plots import plot_runs

__all__ = ["ReportError", "RunSeries", "read_bag", "plot_runs", "main"]
