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
published reliably, so a gap means the record is wrong). Times are relative to
the run's first sample; a bag whose stamps are all zero falls back to the
bag's receive times. The slider-space error is ``e / diag(J)`` with ``J`` the
kinematics' constant Jacobian (the kinematics are linear, eqs. 9-10).

This module is core-side: no rclpy, only rosbags, numpy and matplotlib (Agg).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from pantograph_control.core.closed_loop import RunMetrics, compute_metrics
from pantograph_control.core.config import ActuatorLimits, Geometry, Rates, mapping_to_dataclass
from pantograph_control.core.kinematics import PantographKinematics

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

#: Topics a bag must hold, relative to the namespace.
REQUIRED_TOPICS = (
    "joint_states",
    "force_command",
    "desired_end_effector",
    "actual_end_effector",
    "tracking_error",
)

#: Optional: the plant's simulated (true) end-effector. When a bag has it, the error is
#: measured against it, as the in-process runs measure against the true state; otherwise
#: against the controller's ``actual_end_effector`` (from the measured, possibly noisy, sliders).
TRUE_END_EFFECTOR_TOPIC = "end_effector"

#: Topics stamped once per control period, checked for gaps (relative to the namespace).
PERIODIC_TOPICS = (*REQUIRED_TOPICS, TRUE_END_EFFECTOR_TOPIC)

AXES = "xyz"
DEFAULT_TRANSIENT_S = 0.1


class ReportError(ValueError):
    """A bag cannot be reported on (missing topics, no samples, gaps in lockstep); the message says why."""


@dataclass
class TopicCheck:
    """A control-rate topic's samples against the control period.

    Attributes
    ----------
    topic : str
        Absolute topic name.
    messages : int
        Messages in the bag (re-sent states included).
    samples : int
        Distinct stamps on the control-period grid of the run.
    expected : int
        Periods from the run's first to its last checked stamp, both included.
    gaps_s : list of (float, float)
        ``(start, end)`` [s] of each stretch of missing samples (relative times).
    off_grid : int
        Stamps that are not a whole number of periods from the run's start.
    """

    topic: str
    messages: int
    samples: int
    expected: int
    gaps_s: list = field(default_factory=list)
    off_grid: int = 0

    @property
    def missing(self) -> int:
        """Samples of the grid that are not in the bag."""
        return self.expected - self.samples


@dataclass
class RunSeries:
    """Time series of one run, in SI units, times relative to the run's first sample.

    Every array is sampled at the stamps present on every topic it joins: a
    sample missing on one topic is left out of all of them (never interpolated)
    and shows as a gap in ``gaps_s``.

    Attributes
    ----------
    label : str
        Name of the run in plots and tables (controller, bag name).
    t_s : ndarray, shape (N,)
        Times of the samples [s].
    ee_desired_m, ee_actual_m, ee_error_m : ndarray, shape (N, 3)
        Desired and actual end-effector position and ``E_des - E`` [m].
    force_t_s : ndarray, shape (N,)
        Times of the force samples [s] (``t_s``).
    force_N : ndarray, shape (N, 3)
        Commanded actuator force [N].
    geometry : Geometry
        The run's link lengths (for the magnification and the animation).
    force_limit_N : tuple of 3 floats
        Actuator limits used for the saturation share [N].
    joint_t_s, joint_q_m : ndarray
        Measured slider positions from ``joint_states`` (may be empty).
    period_s : float
        Period [s] of the joined samples: the control period, or a multiple of it
        when the monitoring topics are decimated (the force rate's step).
    gaps_s : list of (float, float)
        ``(start, end)`` [s] of every stretch with samples missing on some topic.
    checks : list of TopicCheck
        Per-topic count and stamp check.
    info : dict
        Free-form facts about the run (bag path, message counts, parameters).
    """

    label: str
    t_s: np.ndarray
    ee_desired_m: np.ndarray
    ee_actual_m: np.ndarray
    ee_error_m: np.ndarray
    force_t_s: np.ndarray
    force_N: np.ndarray
    geometry: Geometry = field(default_factory=Geometry)
    force_limit_N: tuple = field(default_factory=lambda: tuple(ActuatorLimits().force_limit_N))
    joint_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    joint_q_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    period_s: float = field(default_factory=lambda: Rates().control_period_s)
    gaps_s: list = field(default_factory=list)
    checks: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def magnification(self) -> np.ndarray:
        """``dE/dp`` per axis: the diagonal of the kinematics' constant Jacobian (eqs. 9-10)."""
        return np.diag(PantographKinematics(self.geometry).jacobian).copy()

    @property
    def joint_error_m(self) -> np.ndarray:
        """Slider-space error ``q_des - q`` [m] (exact: the kinematics are linear)."""
        return self.ee_error_m / self.magnification


def series_metrics(run: RunSeries, transient_s: float = DEFAULT_TRANSIENT_S) -> RunMetrics:
    """The core's :func:`~pantograph_control.core.closed_loop.compute_metrics` of a run.

    The same definitions as the in-process runs: error against the true (or
    measured) end-effector, force rate over the control period, the start
    window ``transient_s`` [s] from the first sample.
    """
    if len(run.t_s) == 0:
        raise ReportError(f"{run.label}: no samples to measure")
    if len(run.force_N) != len(run.t_s):
        raise ReportError(f"{run.label}: {len(run.force_N)} force samples for {len(run.t_s)} end-effector "
                          "samples; the metrics need both at the same instants")
    return compute_metrics(run.t_s - run.t_s[0], run.ee_actual_m, run.ee_desired_m, run.force_N,
                           run.period_s, run.force_limit_N, start_window_s=transient_s)


# --------------------------------------------------------------------- reading
def _resolve(namespace: str, topic: str) -> str:
    namespace = namespace.strip("/")
    return f"/{namespace}/{topic}" if namespace else f"/{topic}"


def _stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _bag_parameters(bag: Path) -> dict:
    """The run's parameters saved beside the bag by the recorder (params.yaml), if any."""
    from pantograph_control.core.config import read_parameter_file

    params = bag / "params.yaml" if bag.is_dir() else None
    if params is not None and params.is_file():
        try:
            return read_parameter_file(params)
        except Exception:  # a report without the parameters is still a report
            return {}
    return {}


def _bag_metadata(bag: Path) -> dict:
    """``custom_data`` of the bag's metadata.yaml and what the recorder saved about the nodes."""
    import yaml

    facts = {"custom_data": {}, "plant_parameters": {}}
    if not bag.is_dir():
        return facts
    try:
        meta = yaml.safe_load((bag / "metadata.yaml").read_text(encoding="utf-8"))
        facts["custom_data"] = meta["rosbag2_bagfile_information"].get("custom_data") or {}
    except Exception:  # a bag written by another tool may lack it
        pass
    try:
        effective = yaml.safe_load((bag / "effective_parameters.yaml").read_text(encoding="utf-8")) or {}
        nodes = effective.get("at_start", {}) | effective.get("at_end", {})
        facts["plant_parameters"] = next((v for k, v in nodes.items() if k.endswith("plant_node")), {})
    except Exception:
        pass
    return facts


def _clock_mode(facts: dict, counts: dict) -> str:
    """``lockstep`` or ``realtime``: the recorder's note, else the plant's parameters, else /clock."""
    custom = facts["custom_data"].get("pantograph.clock_mode")
    if custom in ("lockstep", "realtime"):
        return custom
    plant = facts["plant_parameters"].get("clock_mode")
    if plant in ("lockstep", "realtime"):
        return plant
    return "lockstep" if counts.get("/clock", 0) else "realtime"


def check_stamps(stamps_by_topic: dict, messages: dict, period_ns: int) -> tuple[list, int, int]:
    """Check control-rate topics' stamps against their period over the run's common span.

    The run spans from the first stamp of any checked topic to the earliest last
    stamp (a recording stops each topic at a slightly different step). A topic
    published every control period is checked on the grid from the span's start;
    one published every ``n``-th period (``monitor_decimation``) on its own grid of
    ``n`` periods from its first stamp (:func:`~pantograph_control.tools.recording.own_period_ns`).
    Returns the :class:`TopicCheck` per topic and the span's first and last stamps [ns].
    """
    start = min(int(s.min()) for s in stamps_by_topic.values())
    end = min(int(s.max()) for s in stamps_by_topic.values())
    checks = []
    for topic, stamps in stamps_by_topic.items():
        inside = stamps[(stamps >= start) & (stamps <= end)]
        grid, off_grid = _grid(inside, start, end, period_ns)
        present = np.isin(grid, inside)
        checks.append(TopicCheck(topic=topic, messages=int(messages.get(topic, len(stamps))),
                                 samples=int(present.sum()), expected=len(grid),
                                 gaps_s=_runs(grid, ~present), off_grid=off_grid))
    return checks, start, end


def _grid(stamps: np.ndarray, start: int, end: int, period_ns: int) -> tuple[np.ndarray, int]:
    """The grid [ns] a stream's ``stamps`` should fill over ``[start, end]``, and how many lie off it."""
    from pantograph_control.tools.recording import own_period_ns

    steps = np.diff(stamps)
    own = own_period_ns(int(steps.min()), period_ns) if len(steps) else period_ns
    first = start if own == period_ns or len(stamps) == 0 else int(stamps[0])
    return np.arange(first, end + 1, own, dtype=np.int64), int(np.count_nonzero((stamps - first) % own))


def _runs(grid: np.ndarray, missing: np.ndarray) -> list:
    """``[(first_ns, last_ns)]`` of each run of consecutive missing grid points."""
    if not missing.any():
        return []
    edges = np.diff(np.concatenate([[0], missing.astype(np.int8), [0]]))
    return [(int(grid[a]), int(grid[b - 1])) for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1))]


def read_bag(bag, *, namespace: str = "/pantograph", label: str | None = None,
             t0_ns: int | None = None, allow_gaps: bool | None = None) -> RunSeries:
    """Read one bag into a :class:`RunSeries`, its stamps checked against the control period.

    Parameters
    ----------
    bag : path
        Bag directory (or storage file).
    namespace : str
        Namespace of the required topics.
    label : str, optional
        Run label (default: the bag's name).
    t0_ns : int, optional
        Time origin [ns] (default: the run's first sample). A run in lockstep
        starts at simulated time 0: pass 0 to keep its own time axis.
    allow_gaps : bool, optional
        Accept samples missing from the control-period grid (they are left out
        and flagged, never interpolated). Default: accepted in real time,
        refused in lockstep, where every sample is published reliably and a gap
        means the record is wrong.

    Raises
    ------
    ReportError
        If a required topic is missing (the message names the missing topics
        and lists what the bag holds) or holds no messages, or if a lockstep bag
        has gaps (the message names the topics, how many samples and where).
    """
    from rosbags.highlevel import AnyReader

    bag = Path(bag)
    if not bag.exists():
        raise ReportError(f"{bag}: no such bag")
    wanted = {name: _resolve(namespace, name) for name in REQUIRED_TOPICS}
    try:
        reader_cm = AnyReader([bag])
        reader = reader_cm.__enter__()
    except Exception as exc:
        raise ReportError(f"{bag}: not a readable rosbag2/rosbag1 bag: {exc}") from exc
    try:
        found = {c.topic: c.msgtype for c in reader.connections}
        counts: dict[str, int] = {}
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        missing = [topic for topic in wanted.values() if counts.get(topic, 0) == 0]
        if missing:
            listing = ", ".join(f"{t} ({found[t]}, {counts[t]} msgs)" for t in sorted(found)) or "nothing"
            # The namespace(s) under which the bag does hold the state topic: what --namespace should say.
            suffix = "/" + REQUIRED_TOPICS[0]
            others = sorted({t[: -len(suffix)] or "/" for t in found if t.endswith(suffix)} - {namespace})
            hint = f" (recorded under another namespace? try --namespace {others[0]})" if others else ""
            raise ReportError(
                f"{bag}: missing topic(s) {', '.join(missing)} (absent or empty){hint}; "
                f"the report needs {', '.join(wanted.values())}; the bag holds: {listing}"
            )
        true_topic = _resolve(namespace, TRUE_END_EFFECTOR_TOPIC)
        if counts.get(true_topic, 0):
            wanted[TRUE_END_EFFECTOR_TOPIC] = true_topic
        topic_of = {v: k for k, v in wanted.items()}
        data: dict[str, list] = {k: [] for k in wanted}
        connections = [c for c in reader.connections if c.topic in topic_of]
        for connection, log_ns, raw in reader.messages(connections=connections):
            key = topic_of[connection.topic]
            msg = reader.deserialize(raw, connection.msgtype)
            if key in ("desired_end_effector", "actual_end_effector", TRUE_END_EFFECTOR_TOPIC):
                value = (msg.point.x, msg.point.y, msg.point.z)
            elif key == "tracking_error":
                value = (msg.vector.x, msg.vector.y, msg.vector.z)
            elif key == "force_command":
                value = _by_name(msg.name, msg.effort, "force_command effort")
            else:
                value = _by_name(msg.name, msg.position, "joint_states position")
            data[key].append((_stamp_ns(msg), log_ns, value))
    finally:
        reader_cm.__exit__(None, None, None)

    use_header = any(stamp != 0 for stamp, _, _ in data["tracking_error"])
    index = 0 if use_header else 1
    series = {key: _by_stamp(rows, index) for key, rows in data.items()}
    parameters = _bag_parameters(bag)
    facts = _bag_metadata(bag)
    try:
        geometry = mapping_to_dataclass(Geometry, parameters.get("geometry", {}), "geometry")
        limits = mapping_to_dataclass(ActuatorLimits, parameters.get("actuators", {}), "actuators")
        rates = mapping_to_dataclass(Rates, parameters.get("rates", {}), "rates")
    except Exception:
        geometry, limits, rates = Geometry(), ActuatorLimits(), Rates()
    period_ns = int(round(rates.control_period_s * 1e9))
    clock_mode = _clock_mode(facts, counts)
    error_against = "controller actual_end_effector (measured sliders)"
    actual_key = "actual_end_effector"
    if TRUE_END_EFFECTOR_TOPIC in series:
        actual_key = TRUE_END_EFFECTOR_TOPIC
        error_against = f"plant {TRUE_END_EFFECTOR_TOPIC} (simulated, noise-free)"

    checks, gaps_ns, own_period_s = [], [], rates.control_period_s
    joined = ("desired_end_effector", actual_key, "force_command")
    if use_header:
        checks, first_ns, last_ns = check_stamps({wanted[k]: series[k][0] for k in series}, counts, period_ns)
        if allow_gaps is None:
            allow_gaps = clock_mode != "lockstep"
        faulty = [c for c in checks if c.missing or c.off_grid]
        if faulty and not allow_gaps:
            raise ReportError(
                f"{bag}: a lockstep bag must hold every control period, but "
                + "; ".join(f"{c.topic} misses {c.missing} of {c.expected} samples"
                            + (f" and has {c.off_grid} stamps off the {period_ns} ns grid" if c.off_grid else "")
                            + (f" (first gap at t = {(c.gaps_s[0][0] - first_ns) * 1e-9:.4f} s)" if c.gaps_s else "")
                            for c in faulty)
                + ". The recording lost messages: record again (pantograph_record --clock-mode lockstep subscribes "
                  "before the nodes start); --allow-gaps reports it anyway with the gaps flagged.")
        # The run's samples: stamps present on every joined topic, inside the common span.
        common = series[joined[0]][0]
        for key in joined[1:]:
            common = np.intersect1d(common, series[key][0])
        common = common[(common >= first_ns) & (common <= last_ns)]
        if len(common):  # the joined series' own grid (every n-th period when the monitors are decimated)
            grid, _ = _grid(common, first_ns, last_ns, period_ns)
            gaps_ns = _runs(grid, ~np.isin(grid, common))
            own_period_s = float(grid[1] - grid[0]) * 1e-9 if len(grid) > 1 else own_period_s
    else:  # no header stamps: receive times cannot be joined exactly; the error topic's own samples
        common = series["tracking_error"][0]
    if len(common) == 0:
        raise ReportError(f"{bag}: no instant has a sample on every one of {', '.join(wanted[k] for k in joined)}")
    desired = _at(series["desired_end_effector"], common)
    actual = _at(series[actual_key], common)
    force = _at(series["force_command"], common)
    t0 = int(common[0]) if t0_ns is None else int(t0_ns)
    rel = lambda ns: (np.asarray(ns, dtype=np.int64) - t0) * 1e-9  # noqa: E731
    t_q, q = series["joint_states"]
    lost_by_recorder = facts["custom_data"].get("pantograph.lost_total")
    return RunSeries(
        label=label or bag.name,
        t_s=rel(common),
        ee_desired_m=desired,
        ee_actual_m=actual,
        ee_error_m=desired - actual,
        force_t_s=rel(common),
        force_N=force,
        geometry=geometry,
        force_limit_N=tuple(limits.force_limit_N),
        joint_t_s=rel(t_q),
        joint_q_m=q,
        period_s=own_period_s,
        gaps_s=[(float(rel(a)), float(rel(b))) for a, b in gaps_ns],
        checks=[TopicCheck(c.topic, c.messages, c.samples, c.expected,
                           [(float(rel(a)), float(rel(b))) for a, b in c.gaps_s], c.off_grid) for c in checks],
        info={"bag": str(bag), "message_counts": {k: len(v) for k, v in data.items()},
              "time_base": "header.stamp" if use_header else "bag receive time",
              "error_against": error_against, "clock_mode": clock_mode,
              "lost_by_recorder": None if lost_by_recorder is None else int(lost_by_recorder),
              "payload_kg": parameters.get("payload_kg")},
    )


def _by_stamp(rows: list, index: int) -> tuple[np.ndarray, np.ndarray]:
    """(sorted distinct stamps, values): a re-sent message (same stamp) counts once, its first copy."""
    t = np.array([r[index] for r in rows], dtype=np.int64)
    v = np.array([r[2] for r in rows], dtype=float).reshape(-1, 3)
    t, first = np.unique(t, return_index=True)
    return t, v[first]


def _at(series: tuple[np.ndarray, np.ndarray], stamps: np.ndarray) -> np.ndarray:
    """Values of a (stamps, values) series at ``stamps``, each of which it holds (no interpolation)."""
    t, v = series
    return v[np.searchsorted(t, stamps)]


def trim(run: RunSeries, end_s: float) -> RunSeries:
    """The run up to ``end_s`` [s] (a recording usually goes on after the trajectory's end)."""
    import dataclasses

    keep, q_keep = run.t_s <= end_s + 1e-9, run.joint_t_s <= end_s + 1e-9
    return dataclasses.replace(
        run, t_s=run.t_s[keep], ee_desired_m=run.ee_desired_m[keep], ee_actual_m=run.ee_actual_m[keep],
        ee_error_m=run.ee_error_m[keep], force_t_s=run.force_t_s[keep], force_N=run.force_N[keep],
        joint_t_s=run.joint_t_s[q_keep], joint_q_m=run.joint_q_m[q_keep],
        gaps_s=[g for g in run.gaps_s if g[0] <= end_s + 1e-9],
    )


def _by_name(names, values, what: str):
    """(x, y, z) ordered by joint name, so a publisher's ordering does not matter."""
    values = list(values)
    names = list(names)
    if not names:
        if len(values) != 3:
            raise ReportError(f"{what}: expected 3 values, got {len(values)}")
        return tuple(values)
    try:
        return tuple(values[names.index(n)] for n in ("slider_x", "slider_y", "slider_z"))
    except (ValueError, IndexError) as exc:
        raise ReportError(f"{what}: names {names} lack slider_x/y/z or values: {exc}") from None


# --------------------------------------------------------------------- plotting
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only, no display needed
    import matplotlib.pyplot as plt

    return plt


def _broken(t: np.ndarray, values: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(t, values)`` with a NaN row wherever samples are missing, so a plotted line breaks there."""
    if len(t) < 2:
        return t, values
    cut = np.flatnonzero(np.diff(t) > 1.5 * period_s) + 1
    nan = np.full((len(cut),) + values.shape[1:], np.nan)
    return np.insert(t.astype(float), cut, np.nan), np.insert(values.astype(float), cut, nan, axis=0)


def _shade_gaps(ax, run: RunSeries, labelled: bool) -> bool:
    """Shade each gap of ``run`` [s] on ``ax``; returns whether a legend entry was made."""
    for first, last in run.gaps_s:
        ax.axvspan(first - 0.5 * run.period_s, last + 0.5 * run.period_s, color="red", alpha=0.25, lw=0,
                   label=None if labelled else "samples missing (not recorded)")
        labelled = True
    return labelled


def plot_runs(runs: Sequence[RunSeries], out_dir, *, title: str = "") -> dict[str, Path]:
    """Write ``ee_path.png``, ``joint_error.png`` and ``forces.png``; return their paths."""
    plt = _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    suffix = f" ({title})" if title else ""

    # End-effector path: 3D and the yz / xy projections (the paper draws pick-and-place in yz).
    fig = plt.figure(figsize=(15, 4.8))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    ax_yz = fig.add_subplot(1, 3, 2)
    ax_xy = fig.add_subplot(1, 3, 3)
    reference = runs[0]
    _, desired = _broken(reference.t_s, reference.ee_desired_m, reference.period_s)
    ax3.plot(*desired.T, "k--", lw=1.2, label="desired")
    ax_yz.plot(desired[:, 2], desired[:, 1], "k--", lw=1.2, label="desired")
    ax_xy.plot(desired[:, 0], desired[:, 1], "k--", lw=1.2, label="desired")
    for run in runs:
        _, actual = _broken(run.t_s, run.ee_actual_m, run.period_s)
        label = run.label + (f" ({len(run.gaps_s)} gaps)" if run.gaps_s else "")
        ax3.plot(*actual.T, lw=0.9, label=label)
        ax_yz.plot(actual[:, 2], actual[:, 1], lw=0.9, label=label)
        ax_xy.plot(actual[:, 0], actual[:, 1], lw=0.9, label=label)
    ax3.set_xlabel("x [m]"), ax3.set_ylabel("y [m]"), ax3.set_zlabel("z [m]")
    ax3.set_title("end-effector path")
    for ax, (h, v), name in ((ax_yz, ("z", "y"), "yz"), (ax_xy, ("x", "y"), "xy")):
        ax.set_xlabel(f"{h} [m]"), ax.set_ylabel(f"{v} [m]")
        ax.set_title(f"{name} projection"), ax.grid(True, alpha=0.3)
        ax.set_aspect("equal", adjustable="datalim")
    ax_yz.legend(fontsize=8)
    fig.suptitle(f"Desired vs actual end-effector path{suffix}")
    fig.tight_layout()
    paths["ee_path"] = out / "ee_path.png"
    fig.savefig(paths["ee_path"], dpi=110)
    plt.close(fig)

    # Slider-space error per axis (Figs. 8, 13, 21) and actuator forces (Figs. 10, 15, 23).
    paths["joint_error"] = _plot_per_axis(
        plt, runs, lambda run: (run.t_s, run.joint_error_m * 1e3), "e_{axis}a [mm]",
        f"Joint-space (slider) tracking error q_des - q{suffix}", out / "joint_error.png")
    paths["forces"] = _plot_per_axis(
        plt, runs, lambda run: (run.force_t_s, run.force_N), "f_{axis} [N]",
        f"Actuator forces{suffix}", out / "forces.png")
    return paths


def _plot_per_axis(plt, runs, series, ylabel: str, title: str, path: Path) -> Path:
    """One subplot per slider axis, one line per run; ``series(run) -> (t [s], values (n, 3))``."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    labelled = [False] * 3
    for run in runs:
        t, values = _broken(*series(run), run.period_s)
        for i, ax in enumerate(axes):
            ax.plot(t, values[:, i], lw=0.9, label=run.label)
            labelled[i] = _shade_gaps(ax, run, labelled[i])
    for i, ax in enumerate(axes):
        ax.set_ylabel(ylabel.format(axis=AXES[i])), ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def animate_run(run: RunSeries, path, *, max_frames: int = 40) -> Path:
    """A GIF of the mechanism moving along the recorded slider positions (matplotlib's PillowWriter).

    Each frame draws the links A-C-D, B-C, D-F-E, B-F and the sliders from
    :meth:`PantographKinematics.points` of the recorded ``joint_states``, and the
    desired and actual end-effector paths up to that instant. Frames are
    decimated to at most ``max_frames`` so rendering stays cheap (about 0.2 s a
    frame on a loaded 2-core machine); the GIF plays at about the run's own speed.
    """
    from matplotlib.animation import PillowWriter

    plt = _pyplot()
    if len(run.joint_t_s) == 0:
        raise ReportError(f"{run.label}: no joint_states samples to animate")
    kinematics = PantographKinematics(run.geometry)
    frames = np.unique(np.linspace(0, len(run.joint_t_s) - 1, min(max_frames, len(run.joint_t_s))).astype(int))
    links = (("A", "C"), ("C", "D"), ("B", "C"), ("D", "F"), ("F", "E"), ("B", "F"), ("A1", "A"))
    points = []
    for k in frames:
        try:
            p = kinematics.points(run.joint_q_m[k])
        except ValueError:  # a recorded pose outside the workspace: drawn as a missing frame
            p = None
        points.append(p)
    drawn = [p for p in points if p is not None]
    if not drawn:
        raise ReportError(f"{run.label}: no recorded pose lies in the workspace")
    cloud = np.array([getattr(p, name) for p in drawn for name in ("A", "A1", "B", "C", "D", "E", "F")])
    cloud = np.vstack([cloud, run.ee_desired_m, run.ee_actual_m])
    low, high = cloud.min(axis=0), cloud.max(axis=0)
    centre, half = (low + high) / 2, max(float((high - low).max()) / 2, 1e-3) * 1.05

    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]")
    ax.locator_params(nbins=4)  # fewer ticks: the 3D axes are most of each frame's rendering time
    link_lines = [ax.plot([], [], [], "o-", color="tab:blue", lw=2, ms=3)[0] for _ in links]
    desired_line, = ax.plot([], [], [], "k--", lw=1, label="desired E")
    actual_line, = ax.plot([], [], [], color="tab:red", lw=1.2, label="actual E")
    ax.legend(loc="upper left", fontsize=8)

    def draw(i) -> None:
        k, p = frames[i], points[i]
        shown = run.t_s <= run.joint_t_s[k] + 1e-12
        desired = _broken(run.t_s[shown], run.ee_desired_m[shown], run.period_s)[1]
        actual = _broken(run.t_s[shown], run.ee_actual_m[shown], run.period_s)[1]
        desired_line.set_data_3d(*desired.T)
        actual_line.set_data_3d(*actual.T)
        for line, (a, b) in zip(link_lines, links):
            xyz = np.array([getattr(p, a), getattr(p, b)]).T if p is not None else np.full((3, 2), np.nan)
            line.set_data_3d(*xyz)
        ax.set_title(f"{run.label}: t = {run.joint_t_s[k]:.3f} s")

    path = Path(path)
    duration_s = max(float(run.joint_t_s[frames[-1]] - run.joint_t_s[frames[0]]), 1e-9)
    writer = PillowWriter(fps=int(np.clip(round(len(frames) / duration_s), 1, 25)))
    with writer.saving(fig, path, dpi=70):
        for i in range(len(frames)):  # one render per frame (FuncAnimation would draw each twice)
            draw(i)
            writer.grab_frame()
    plt.close(fig)
    return path


# ------------------------------------------------------------------- markdown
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
    text = [f"# Pantograph tracking report{': ' + title if title else ''}", ""]
    text.append(
        "End-effector error e = E_des - E; max and RMS of its Euclidean norm. "
        f"Transient: the first {transient_s:g} s after the first sample; steady: the rest. "
        "Chatter: RMS of df/dt per axis over the control period and the share of samples with any axis at its "
        "force limit (the core's compute_metrics, as the in-process runs). Samples missing on a topic are left "
        "out, never interpolated, and counted under gaps."
    )
    text += ["", metrics_table(rows)]
    text.append("Sources: " + "; ".join(
        f"{run.label}: {run.info.get('bag', '-')} ({run.info.get('time_base', '-')}, "
        f"{run.info.get('clock_mode', '-')})" for run in runs))
    text += ["", "## Recording", ""]
    text.append("Each control-rate topic's distinct stamps against the control period, over the run's span. "
                + "; ".join(f"{run.label}: the recorder counted "
                            + (f"{run.info['lost_by_recorder']} lost messages" if run.info.get("lost_by_recorder")
                               is not None else "no losses (not counted by this recorder)")
                            for run in runs) + ".")
    text += ["", recording_table(runs)]
    text += ["## Figures", ""]
    for name, path in paths.items():
        text.append(f"![{name}]({path.name})")
    report = out / "report.md"
    report.write_text("\n".join(text) + "\n", encoding="utf-8")
    return report


# ------------------------------------------------------------------------ CLI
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
        runs = [read_bag(b, namespace=args.namespace, label=l, allow_gaps=args.allow_gaps or None)
                for b, l in zip(args.bags, labels)]
        if args.end_s is not None:
            runs = [trim(run, args.end_s) for run in runs]
        report = write_report(runs, args.out, transient_s=args.transient_s, title=args.title,
                              animation=args.animation)
    except ReportError as exc:
        print(f"pantograph_report: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {report} and the plots beside it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
