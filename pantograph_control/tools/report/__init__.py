"""Plots, an animation and a Markdown summary of recorded pantograph runs (the paper's figures).

``pantograph_report BAG [BAG ...] --out DIR`` reads one or more rosbag2 bags
(ours, or written by ``ros2 bag record``; sqlite3 or MCAP, through rosbags'
``AnyReader``, which reads the message definitions embedded in the bag) and writes

* ``ee_path.png``: desired vs actual end-effector path, 3D and yz / xy
  projections (Fig. 12, Fig. 25);
* ``joint_error.png``: slider-space error per axis over time (Figs. 8, 13, 21, 26);
* ``forces.png``: actuator force per axis over time (Figs. 10, 15, 23);
* ``animation.gif`` (``--animation``): the mechanism's links moving along the
  recorded slider positions, with the desired and actual end-effector paths;
* ``report.md``: the core's tracking metrics
  (:func:`pantograph_control.core.closed_loop.compute_metrics`, the same as the
  in-process runs'), one row per run, and each topic's count and stamps
  checked against the control period.

Several bags (one per controller, say) are drawn on the same axes.

Samples are joined on their ``header.stamp`` (simulated time in lockstep),
never interpolated: an instant missing on one topic is left out, listed as a
gap in the table and shaded on the plots (the lines break there). A lockstep
bag with a gap is refused, with the topics and where (every lockstep sample is
published reliably, so a gap means the record is wrong); a lockstep topic is
checked on its period's exact grid. In real time (``pantograph.clock_mode`` in
the bag's metadata) the controller skips states and a decimated topic's grid
shifts, so a gap there is a step between stamps longer than 1.5 of the topic's
own periods. Times are relative to
the run's first sample; a bag whose stamps are all zero falls back to the
bag's receive times. The slider-space error is ``e / diag(J)`` with ``J`` the
kinematics' constant Jacobian (the kinematics are linear, eqs. 9-10).

This package is core-side: no rclpy, only rosbags, numpy and matplotlib (Agg).

Modules: :mod:`.series` (``RunSeries``, the checks and metrics of a run), :mod:`.bag` (reading and
joining a bag), :mod:`.plots` (the figures), :mod:`.animation` (the GIF), :mod:`.markdown`
(``report.md``), :mod:`.cli` (``pantograph_report``).
"""

from pantograph_control.tools.report.series import (
    REQUIRED_TOPICS,
    TRUE_END_EFFECTOR_TOPIC,
    PERIODIC_TOPICS,
    AXES,
    DEFAULT_TRANSIENT_S,
    ReportError,
    TopicCheck,
    RunSeries,
    series_metrics,
)
from pantograph_control.tools.report.bag import check_stamps, read_bag, trim
from pantograph_control.tools.report.plots import _pyplot, _broken, plot_runs
from pantograph_control.tools.report.animation import animate_run
from pantograph_control.tools.report.markdown import metrics_table, recording_table, write_report
from pantograph_control.tools.report.cli import main

__all__ = [
    "REQUIRED_TOPICS",
    "ReportError",
    "RunSeries",
    "TopicCheck",
    "check_stamps",
    "series_metrics",
    "read_bag",
    "plot_runs",
    "metrics_table",
    "write_report",
    "main",
]
