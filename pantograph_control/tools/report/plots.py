"""The paper's figures of recorded runs: end-effector path, slider-space error, forces."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from pantograph_control.tools.report.series import AXES, RunSeries


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only, no display needed
    import matplotlib.pyplot as plt

    return plt


def _broken(t: np.ndarray, values: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(t, values)`` with a NaN row wherever samples are missing, so a plotted line breaks there."""
    if len(t) < 2:
        return t, values
    from pantograph_control.tools.recording.lost import GAP_SPACING

    cut = np.flatnonzero(np.diff(t) > GAP_SPACING * period_s) + 1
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
