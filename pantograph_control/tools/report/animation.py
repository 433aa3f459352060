"""An animated GIF of the mechanism's links moving along a recorded run."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.tools.report.plots import _broken, _pyplot
from pantograph_control.tools.report.series import ReportError, RunSeries


def animate_run(run: RunSeries, path, *, max_frames: int = 40) -> Path:
    """A GIF of the mechanism's links (:meth:`PantographKinematics.points` of the recorded ``joint_states``)
    and the desired and actual end-effector paths; at most ``max_frames`` frames, at about the run's speed."""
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
