"""Plots and a Markdown summary of recorded pantograph runs, in the spirit of the paper's figures.

``pantograph_report BAG [BAG ...] --out DIR`` reads one or more rosbag2 bags
(ours, or written by ``ros2 bag record``; sqlite3 or MCAP, through rosbags'
``AnyReader``, which reads the message definitions embedded in the bag) and writes

* ``ee_path.png``: desired vs actual end-effector path, 3D and yz / xy
  projections (Fig. 12, Fig. 25);
* ``joint_error.png``: slider-space error per axis over time (Figs. 8, 13, 21, 26);
* ``forces.png``: actuator force per axis over time (Figs. 10, 15, 23);
* ``report.md``: max and RMS end-effector error, per-axis peak force, the
  start-transient / steady split and the force chatter, one row per run.

Several bags (one per controller, say) are drawn on the same axes.

Definitions (shared with :mod:`pantograph_control.tools.experiment`, so that a run
in-process and a run through the nodes are measured the same way):

* end-effector error ``e(t) = E_des - E`` [m] (``tracking_error``); *max error*
  is ``max_t |e(t)|`` (Euclidean norm, as Table 3's "maximum tracking error at
  the end-effector"), *RMS error* is ``sqrt(mean_t |e(t)|^2)``;
* slider-space error ``e_q = e / (5.75, -4.75, -4.75)``: the kinematics are
  linear (``E = diag(1 + b/a, -b/a, -b/a) p``), so this *is* ``q_des - q`` at
  the controller's sample instants;
* *transient*: the samples with ``t < transient_s`` after the first sample
  (default 0.1 s); *steady*: the rest;
* *chatter*: RMS over time of the force's rate of change ``df/dt`` [N/s] per
  axis, and the share of samples in which any axis is at its force limit.

Times are the messages' ``header.stamp`` (simulated time in lockstep), made
relative to the first ``tracking_error`` sample; a bag whose stamps are all
zero falls back to the bag's receive times.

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

from pantograph_control.core.config import ActuatorLimits

__all__ = [
    "REQUIRED_TOPICS",
    "ReportError",
    "RunSeries",
    "RunMetrics",
    "compute_metrics",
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

AXES = "xyz"
DEFAULT_TRANSIENT_S = 0.1
DEFAULT_FORCE_LIMIT_N = ActuatorLimits().force_limit_N  # the one default: core/config.py


class ReportError(ValueError):
    """A bag cannot be reported on (missing topics, no samples); the message says why."""


@dataclass
class RunSeries:
    """Time series of one run, in SI units, times relative to the run's first sample.

    Attributes
    ----------
    label : str
        Name of the run in plots and tables (controller, bag name).
    t_s : ndarray, shape (N,)
        Times of the end-effector samples [s].
    ee_desired_m, ee_actual_m, ee_error_m : ndarray, shape (N, 3)
        Desired and actual end-effector position and ``E_des - E`` [m].
    force_t_s : ndarray, shape (K,)
        Times of the force samples [s].
    force_N : ndarray, shape (K, 3)
        Commanded actuator force [N].
    magnification : ndarray, shape (3,)
        ``dE/dp`` diagonal, to convert end-effector to slider space.
    force_limit_N : tuple of 3 floats
        Actuator limits used for the saturation share [N].
    joint_t_s, joint_q_m : ndarray
        Measured slider positions from ``joint_states`` (may be empty).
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
    magnification: np.ndarray = field(default_factory=lambda: np.array([5.75, -4.75, -4.75]))
    force_limit_N: tuple = DEFAULT_FORCE_LIMIT_N
    joint_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    joint_q_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    info: dict = field(default_factory=dict)

    @property
    def joint_error_m(self) -> np.ndarray:
        """Slider-space error ``q_des - q`` [m] (exact: the kinematics are linear)."""
        return self.ee_error_m / self.magnification


@dataclass(frozen=True)
class RunMetrics:
    """Errors, forces and chatter of one run; every field carries its unit.

    ``*_ee_error_m`` use the Euclidean norm of the end-effector error; lists
    are per axis (x, y, z).
    """

    max_ee_error_m: float
    rms_ee_error_m: float
    max_ee_error_axis_m: list
    peak_force_N: list
    transient_s: float
    transient_max_ee_error_m: float
    steady_max_ee_error_m: float
    steady_rms_ee_error_m: float
    force_rate_rms_N_s: list
    saturation_share: float
    duration_s: float
    samples: int

    def as_dict(self) -> dict:
        """Plain dict (JSON-able)."""
        return asdict(self)


def compute_metrics(
    t_s,
    ee_error_m,
    force_t_s,
    force_N,
    *,
    transient_s: float = DEFAULT_TRANSIENT_S,
    force_limit_N=DEFAULT_FORCE_LIMIT_N,
) -> RunMetrics:
    """Measure one run (see the module docs for the definitions).

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Sample times of the error [s].
    ee_error_m : array_like, shape (N, 3)
        End-effector error ``E_des - E`` [m].
    force_t_s : array_like, shape (K,)
        Sample times of the force [s].
    force_N : array_like, shape (K, 3)
        Actuator force [N].
    transient_s : float
        Length of the start transient [s], counted from the first sample.
    force_limit_N : sequence of 3 floats
        Saturation limit per axis [N].
    """
    t = np.asarray(t_s, dtype=float)
    e = np.asarray(ee_error_m, dtype=float).reshape(-1, 3)
    tf = np.asarray(force_t_s, dtype=float)
    f = np.asarray(force_N, dtype=float).reshape(-1, 3)
    if len(t) == 0 or len(t) != len(e):
        raise ReportError(f"need matching, non-empty error samples; got {len(t)} times, {len(e)} errors")
    if len(tf) != len(f):
        raise ReportError(f"need matching force samples; got {len(tf)} times, {len(f)} forces")
    norm = np.linalg.norm(e, axis=1)
    transient = t < t[0] + transient_s
    steady = ~transient
    if len(f) >= 2:
        dt = np.diff(tf)
        ok = dt > 0  # repeated stamps (a command re-sent) carry no rate
        rate = np.diff(f, axis=0)[ok] / dt[ok, None]
        rate_rms = np.sqrt(np.mean(rate**2, axis=0)).tolist() if ok.any() else [0.0] * 3
    else:
        rate_rms = [0.0] * 3
    limit = np.asarray(force_limit_N, dtype=float)
    # A saturated command equals the limit up to rounding; 1e-6 relative absorbs that.
    saturated = np.any(np.abs(f) >= limit * (1.0 - 1e-6), axis=1) if len(f) else np.zeros(0, bool)
    return RunMetrics(
        max_ee_error_m=float(norm.max()),
        rms_ee_error_m=float(np.sqrt(np.mean(norm**2))),
        max_ee_error_axis_m=np.abs(e).max(axis=0).tolist(),
        peak_force_N=(np.abs(f).max(axis=0).tolist() if len(f) else [0.0] * 3),
        transient_s=float(transient_s),
        transient_max_ee_error_m=float(norm[transient].max()) if transient.any() else 0.0,
        steady_max_ee_error_m=float(norm[steady].max()) if steady.any() else 0.0,
        steady_rms_ee_error_m=float(np.sqrt(np.mean(norm[steady] ** 2))) if steady.any() else 0.0,
        force_rate_rms_N_s=[float(v) for v in rate_rms],
        saturation_share=float(saturated.mean()) if len(f) else 0.0,
        duration_s=float(t[-1] - t[0]),
        samples=int(len(t)),
    )


def series_metrics(run: RunSeries, transient_s: float = DEFAULT_TRANSIENT_S) -> RunMetrics:
    """:func:`compute_metrics` of a :class:`RunSeries`."""
    return compute_metrics(run.t_s, run.ee_error_m, run.force_t_s, run.force_N,
                           transient_s=transient_s, force_limit_N=run.force_limit_N)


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


def read_bag(bag, *, namespace: str = "/pantograph", label: str | None = None,
             t0_ns: int | None = None) -> RunSeries:
    """Read one bag into a :class:`RunSeries`.

    Parameters
    ----------
    bag : path
        Bag directory (or storage file).
    namespace : str
        Namespace of the required topics.
    label : str, optional
        Run label (default: the bag's name).
    t0_ns : int, optional
        Time origin [ns] (default: the first ``tracking_error`` sample). A run in
        lockstep starts at simulated time 0: pass 0 to keep its own time axis.

    Raises
    ------
    ReportError
        If a required topic is missing (the message names the missing topics
        and lists what the bag holds) or holds no messages.
    """
    from rosbags.highlevel import AnyReader

    from pantograph_control.core.config import ActuatorLimits, Geometry, mapping_to_dataclass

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
            raise ReportError(
                f"{bag}: missing topic(s) {', '.join(missing)} (absent or empty); "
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
            stamp = _stamp_ns(msg)
            if key in ("desired_end_effector", "actual_end_effector", TRUE_END_EFFECTOR_TOPIC):
                value = (msg.point.x, msg.point.y, msg.point.z)
            elif key == "tracking_error":
                value = (msg.vector.x, msg.vector.y, msg.vector.z)
            elif key == "force_command":
                value = _by_name(msg.name, msg.effort, "force_command effort")
            else:
                value = _by_name(msg.name, msg.position, "joint_states position")
            data[key].append((stamp, log_ns, value))
    finally:
        reader_cm.__exit__(None, None, None)

    use_header = any(stamp != 0 for stamp, _, _ in data["tracking_error"])
    index = 0 if use_header else 1

    def arrays(key):
        rows = sorted(data[key], key=lambda r: r[index])
        t = np.array([r[index] for r in rows], dtype=np.int64)
        v = np.array([r[2] for r in rows], dtype=float).reshape(-1, 3)
        return t, v

    t_err, err = arrays("tracking_error")
    t_des, des = arrays("desired_end_effector")
    t_act, act = arrays("actual_end_effector")
    t_f, force = arrays("force_command")
    t_q, q = arrays("joint_states")
    t0 = t_err[0] if t0_ns is None else int(t0_ns)
    # Desired/actual are published with the error at the same stamps; align on the error's times.
    des_i = _align(t_err, t_des, des)
    act_i = _align(t_err, t_act, act)
    error_against = "controller actual_end_effector (measured sliders)"
    if TRUE_END_EFFECTOR_TOPIC in data:
        t_true, true_ee = arrays(TRUE_END_EFFECTOR_TOPIC)
        act_i = _align(t_err, t_true, true_ee)
        err = des_i - act_i
        error_against = f"plant {TRUE_END_EFFECTOR_TOPIC} (simulated, noise-free)"

    parameters = _bag_parameters(bag)
    try:
        geometry = mapping_to_dataclass(Geometry, parameters.get("geometry", {}), "geometry")
        limits = mapping_to_dataclass(ActuatorLimits, parameters.get("actuators", {}), "actuators")
    except Exception:
        geometry, limits = Geometry(), ActuatorLimits()
    ratio = geometry.b_m / geometry.a_m
    magnification = np.array([1.0 + ratio, -ratio, -ratio])
    return RunSeries(
        label=label or bag.name,
        t_s=(t_err - t0) * 1e-9,
        ee_desired_m=des_i,
        ee_actual_m=act_i,
        ee_error_m=err,
        force_t_s=(t_f - t0) * 1e-9,
        force_N=force,
        magnification=magnification,
        force_limit_N=tuple(limits.force_limit_N),
        joint_t_s=(t_q - t0) * 1e-9,
        joint_q_m=q,
        info={"bag": str(bag), "message_counts": {k: len(v) for k, v in data.items()},
              "time_base": "header.stamp" if use_header else "bag receive time",
              "error_against": error_against,
              "payload_kg": parameters.get("payload_kg")},
    )


def trim(run: RunSeries, end_s: float) -> RunSeries:
    """The run up to ``end_s`` [s] (a recording usually goes on after the trajectory's end)."""
    import dataclasses

    keep, f_keep, q_keep = run.t_s <= end_s + 1e-9, run.force_t_s <= end_s + 1e-9, run.joint_t_s <= end_s + 1e-9
    return dataclasses.replace(
        run, t_s=run.t_s[keep], ee_desired_m=run.ee_desired_m[keep], ee_actual_m=run.ee_actual_m[keep],
        ee_error_m=run.ee_error_m[keep], force_t_s=run.force_t_s[f_keep], force_N=run.force_N[f_keep],
        joint_t_s=run.joint_t_s[q_keep], joint_q_m=run.joint_q_m[q_keep],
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


def _align(t_ref, t, v):
    """Samples of ``v`` at the reference times (exact match of stamps, else linear interpolation)."""
    if len(t) == len(t_ref) and np.array_equal(t, t_ref):
        return v
    return np.column_stack([np.interp(t_ref, t, v[:, i]) for i in range(3)])


# --------------------------------------------------------------------- plotting
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only, no display needed
    import matplotlib.pyplot as plt

    return plt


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
    ax3.plot(*reference.ee_desired_m.T, "k--", lw=1.2, label="desired")
    ax_yz.plot(reference.ee_desired_m[:, 2], reference.ee_desired_m[:, 1], "k--", lw=1.2, label="desired")
    ax_xy.plot(reference.ee_desired_m[:, 0], reference.ee_desired_m[:, 1], "k--", lw=1.2, label="desired")
    for run in runs:
        ax3.plot(*run.ee_actual_m.T, lw=0.9, label=run.label)
        ax_yz.plot(run.ee_actual_m[:, 2], run.ee_actual_m[:, 1], lw=0.9, label=run.label)
        ax_xy.plot(run.ee_actual_m[:, 0], run.ee_actual_m[:, 1], lw=0.9, label=run.label)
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
    for run in runs:
        t, values = series(run)
        for i, ax in enumerate(axes):
            ax.plot(t, values[:, i], lw=0.9, label=run.label)
    for i, ax in enumerate(axes):
        ax.set_ylabel(ylabel.format(axis=AXES[i])), ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------- markdown
def _fmt(value: float) -> str:
    if value == 0 or not math.isfinite(value):
        return f"{value:g}"
    return f"{value:.3g}" if 1e-3 <= abs(value) < 1e4 else f"{value:.2e}"


def metrics_table(rows: Sequence[tuple[str, RunMetrics]]) -> str:
    """Markdown table, one row per (label, metrics)."""
    head = (
        "| run | max \\|e\\| [m] | RMS \\|e\\| [m] | transient max [m] | steady max [m] | steady RMS [m] "
        "| peak f x/y/z [N] | RMS df/dt x/y/z [N/s] | saturated [%] | duration [s] |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for label, m in rows:
        lines.append(
            f"| {label} | {_fmt(m.max_ee_error_m)} | {_fmt(m.rms_ee_error_m)} "
            f"| {_fmt(m.transient_max_ee_error_m)} | {_fmt(m.steady_max_ee_error_m)} "
            f"| {_fmt(m.steady_rms_ee_error_m)} | {' / '.join(f'{v:.1f}' for v in m.peak_force_N)} "
            f"| {' / '.join(_fmt(v) for v in m.force_rate_rms_N_s)} | {100 * m.saturation_share:.1f} "
            f"| {m.duration_s:.3f} |"
        )
    return head + "\n".join(lines) + "\n"


def write_report(runs: Sequence[RunSeries], out_dir, *, transient_s: float = DEFAULT_TRANSIENT_S,
                 title: str = "") -> Path:
    """Plots plus ``report.md``; returns the Markdown file's path."""
    out = Path(out_dir)
    paths = plot_runs(runs, out, title=title)
    rows = [(run.label, series_metrics(run, transient_s)) for run in runs]
    text = [f"# Pantograph tracking report{': ' + title if title else ''}", ""]
    text.append(
        "End-effector error e = E_des - E; max and RMS of its Euclidean norm. "
        f"Transient: the first {transient_s:g} s after the first sample; steady: the rest. "
        "Chatter: RMS of df/dt per axis and the share of samples with any axis at its force limit."
    )
    text += ["", metrics_table(rows)]
    text.append("Sources: " + "; ".join(
        f"{run.label}: {run.info.get('bag', '-')} ({run.info.get('time_base', '-')})" for run in runs))
    text += ["", "## Figures", ""]
    for name, path in paths.items():
        text.append(f"![{name}]({path.name})")
    report = out / "report.md"
    report.write_text("\n".join(text) + "\n", encoding="utf-8")
    return report


# ------------------------------------------------------------------------ CLI
def main(argv: Sequence[str] | None = None) -> int:
    """``pantograph_report``: plots and a Markdown summary of recorded runs."""
    parser = argparse.ArgumentParser(prog="pantograph_report", description=main.__doc__)
    parser.add_argument("bags", nargs="+", help="bag directories (or .mcap/.db3 files)")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--labels", nargs="*", help="one label per bag (default: bag names)")
    parser.add_argument("--namespace", default="/pantograph")
    parser.add_argument("--transient-s", type=float, default=DEFAULT_TRANSIENT_S,
                        help="length of the start transient [s] (default %(default)s)")
    parser.add_argument("--title", default="")
    parser.add_argument("--end-s", type=float, default=None,
                        help="ignore samples after this time [s] (e.g. the trajectory's end)")
    args = parser.parse_args(argv)
    if args.labels and len(args.labels) != len(args.bags):
        parser.error(f"--labels needs one label per bag ({len(args.bags)}), got {len(args.labels)}")
    labels = args.labels or [None] * len(args.bags)
    try:
        runs = [read_bag(b, namespace=args.namespace, label=l) for b, l in zip(args.bags, labels)]
        if args.end_s is not None:
            runs = [trim(run, args.end_s) for run in runs]
        report = write_report(runs, args.out, transient_s=args.transient_s, title=args.title)
    except ReportError as exc:
        print(f"pantograph_report: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {report} and the plots beside it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
