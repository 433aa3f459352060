"""The paper's figures of recorded runs (end-effector path, slider-space error, forces) and an animated GIF."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.tools.recording.lost import GAP_SPACING
from pantograph_control.tools.report.bag import AXES, ReportError, RunSeries
from pantograph_sim.live_view import LINK_SEGMENTS


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (files only)."""
    import matplotlib

    matplotlib.use("Agg")  # files only, no display needed
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, dpi: int) -> None:
    """Lay ``fig`` out tightly, write it to ``path`` at ``dpi`` [dots per inch] and close it."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)


def _broken(t: np.ndarray, values: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(t, values)`` with a NaN row wherever samples are missing, so a plotted line breaks there."""
    if len(t) < 2:
        return t, values
    cut = np.flatnonzero(np.diff(t) > GAP_SPACING * period_s) + 1
    nan = np.full((len(cut),) + values.shape[1:], np.nan)
    return np.insert(t.astype(float), cut, np.nan), np.insert(values.astype(float), cut, nan, axis=0)


def plot_runs(runs: Sequence[RunSeries], out_dir, *, title: str = "") -> dict[str, Path]:
    """Write ``ee_path.png``, ``joint_error.png`` and ``forces.png``; return their paths."""
    plt = pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    suffix = f" ({title})" if title else ""

    # End-effector path: 3D and the yz / xy projections (the paper draws pick-and-place in yz).
    fig = plt.figure(figsize=(15, 4.8))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    planes = ((fig.add_subplot(1, 3, 2), 2, 1, "yz"), (fig.add_subplot(1, 3, 3), 0, 1, "xy"))
    curves = [(runs[0], runs[0].ee_desired_m, dict(color="k", ls="--", lw=1.2, label="desired"))]
    for run in runs:
        gaps = f" ({len(run.gaps_s)} gaps)" if run.gaps_s else ""
        curves.append((run, run.ee_actual_m, dict(lw=0.9, label=run.label + gaps)))
    for run, values, style in curves:
        _, xyz = _broken(run.t_s, values, run.period_s)
        ax3.plot(*xyz.T, **style)
        for ax, h, v, _ in planes:
            ax.plot(xyz[:, h], xyz[:, v], **style)
    ax3.set_xlabel("x [m]"), ax3.set_ylabel("y [m]"), ax3.set_zlabel("z [m]")
    ax3.set_title("end-effector path")
    for ax, h, v, name in planes:
        ax.set_xlabel(f"{AXES[h]} [m]"), ax.set_ylabel(f"{AXES[v]} [m]")
        ax.set_title(f"{name} projection"), ax.grid(True, alpha=0.3)
        ax.set_aspect("equal", adjustable="datalim")
    planes[0][0].legend(fontsize=8)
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
            for first, last in run.gaps_s:  # shaded, one legend entry per axis
                ax.axvspan(first - 0.5 * run.period_s, last + 0.5 * run.period_s, color="red", alpha=0.25, lw=0,
                           label=None if labelled[i] else "samples missing (not recorded)")
                labelled[i] = True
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
    """A GIF of the mechanism's links (:meth:`PantographKinematics.points` of the recorded ``joint_states``)
    and the desired and actual end-effector paths; at most ``max_frames`` frames, at about the run's speed."""
    from matplotlib.animation import PillowWriter

    plt = pyplot()
    if len(run.joint_t_s) == 0:
        raise ReportError(f"{run.label}: no joint_states samples to animate")
    kinematics = PantographKinematics(run.geometry)
    frames = np.unique(np.linspace(0, len(run.joint_t_s) - 1, min(max_frames, len(run.joint_t_s))).astype(int))
    links = (*LINK_SEGMENTS, ("A1", "A"))
    # A recorded pose outside the workspace is drawn as a missing frame.
    points = [kinematics.points(q) if kinematics.in_workspace(q) else None for q in run.joint_q_m[frames]]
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
