"""What the live views draw (links, sliders, E and its recent paths), as plain arrays in the world frame [m];
``nodes/conversions.py`` and :mod:`pantograph_sim.foxglove_view` turn them into markers and scenes."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pantograph_control.core.kinematics import PantographKinematics, WorkspaceError

__all__ = ["LINK_SEGMENTS", "SLIDER_POINTS", "PART_STYLES", "StampGrid", "PathHistory", "MechanismFrame", "MechanismView"]

#: The bars as point pairs: link A-C-D, link B-C, link D-F-E, link B-F.
LINK_SEGMENTS = (("A", "C"), ("C", "D"), ("B", "C"), ("D", "F"), ("F", "E"), ("B", "F"))
#: The slider carriages: A (y and z sliders), A1 (the y slider's foot at z = 0), B (x slider).
SLIDER_POINTS = ("A", "A1", "B")
#: How each part is drawn in RViz and Foxglove: (size [m]: line width in x, or box/sphere edges; colour RGBA).
PART_STYLES = {
    "links": ((0.008, 0.0, 0.0), (0.6, 0.6, 0.65, 1.0)),
    "sliders": ((0.03, 0.03, 0.03), (0.2, 0.4, 0.9, 1.0)),
    "end_effector": ((0.03, 0.03, 0.03), (0.9, 0.2, 0.2, 1.0)),
    "actual_path": ((0.004, 0.0, 0.0), (0.1, 0.8, 0.2, 1.0)),
    "desired_path": ((0.004, 0.0, 0.0), (1.0, 0.6, 0.0, 1.0)),
}


class StampGrid:
    """True once per ``1 / rate_hz`` of stamp time, on an absolute grid (the same samples on any machine);
    a stamp going backwards (a restarted run) starts it anew."""

    def __init__(self, rate_hz: float):
        if not rate_hz > 0.0:
            raise ValueError(f"rate_hz must be > 0 [Hz], got {rate_hz}")
        self.period_ns = int(round(1e9 / rate_hz))
        self._next_ns: int | None = None

    def due(self, stamp_ns: int) -> bool:
        """Whether a sample at ``stamp_ns`` [ns] is kept."""
        if self._next_ns is not None and self._next_ns - self.period_ns <= stamp_ns < self._next_ns:
            return False
        self._next_ns = (stamp_ns // self.period_ns + 1) * self.period_ns
        return True


class PathHistory:
    """The newest ``duration_s`` of a path, one point per ``sample_period_s`` at most, in a fixed ring buffer."""

    def __init__(self, duration_s: float, sample_period_s: float):
        if not (duration_s > 0.0 and sample_period_s > 0.0):
            raise ValueError(f"duration_s and sample_period_s must be > 0 [s], got {duration_s}, {sample_period_s}")
        self.duration_ns = int(round(duration_s * 1e9))
        self.sample_period_ns = int(round(sample_period_s * 1e9))
        capacity = int(math.ceil(duration_s / sample_period_s)) + 1
        self._points = np.zeros((capacity, 3))
        self._stamps = np.zeros(capacity, dtype=np.int64)
        self._count = 0
        self._next = 0  # row written next
        self._next_stamp_ns: int | None = None

    def add(self, stamp_ns: int, point) -> None:
        """Record ``point`` [m] at ``stamp_ns`` if a sample period passed since the last kept one."""
        if self._next_stamp_ns is not None and stamp_ns < self._next_stamp_ns:
            if stamp_ns >= self._next_stamp_ns - self.sample_period_ns:
                return
            self.clear()  # time went backwards (a restarted run): start a new path
        self._points[self._next] = point
        self._stamps[self._next] = stamp_ns
        self._next = (self._next + 1) % len(self._stamps)
        self._count = min(self._count + 1, len(self._stamps))
        self._next_stamp_ns = stamp_ns + self.sample_period_ns

    def clear(self) -> None:
        """Forget every point."""
        self._count = 0
        self._next = 0
        self._next_stamp_ns = None

    def points(self, now_ns: int) -> np.ndarray:
        """The kept points of the last ``duration_s`` before ``now_ns``, oldest first, shape (n, 3) [m]."""
        order = (np.arange(self._next - self._count, self._next)) % len(self._stamps)
        keep = self._stamps[order] >= now_ns - self.duration_ns
        return self._points[order[keep]]


@dataclass(frozen=True)
class MechanismFrame:
    """One picture of the mechanism, world frame [m]: ``segments`` (end points in pairs, a LINE_LIST),
    ``sliders`` (carriages), ``end_effector`` (E), ``actual_path`` and ``desired_path`` (oldest first)."""

    segments: np.ndarray
    sliders: np.ndarray
    end_effector: np.ndarray
    actual_path: np.ndarray
    desired_path: np.ndarray


class MechanismView:
    """Pictures of the mechanism, ``rate_hz`` per second of stamp time, and E's paths of the last
    ``history_s`` [s], one point per ``path_sample_s`` [s]."""

    def __init__(self, kinematics: PantographKinematics, rate_hz: float, history_s: float = 2.0,
                 path_sample_s: float = 0.02):
        self.kinematics = kinematics
        self.grid = StampGrid(rate_hz)
        self.actual = PathHistory(history_s, path_sample_s)
        self.desired = PathHistory(history_s, path_sample_s)

    def add_desired(self, stamp_ns: int, point) -> None:
        """Record a desired E [m] (from the controller's ``desired_end_effector``)."""
        self.desired.add(stamp_ns, point)

    def observe_answered(self, stamp_ns: int, q_m, error_m=None) -> MechanismFrame | None:
        """:meth:`observe` of an answered state ``q_m`` [m]: E by forward kinematics, the desired E as
        ``E + error_m`` (the tracking error ``E_des - E`` [m], if known); None outside the workspace."""
        try:
            actual = self.kinematics.forward(q_m)
        except ValueError:  # outside the workspace: nothing to draw
            return None
        if error_m is not None:
            self.add_desired(stamp_ns, actual + error_m)
        return self.observe(stamp_ns, q_m, actual)

    def observe(self, stamp_ns: int, q_m, end_effector_m) -> MechanismFrame | None:
        """Record the plant's E at ``stamp_ns``; a picture at slider positions ``q_m`` when one is due
        (:class:`StampGrid`), None otherwise or outside the workspace."""
        self.actual.add(stamp_ns, end_effector_m)
        if not self.grid.due(stamp_ns):
            return None
        try:
            points = self.kinematics.points(q_m)
        except WorkspaceError:
            return None
        return MechanismFrame(
            segments=np.array([getattr(points, name) for pair in LINK_SEGMENTS for name in pair]),
            sliders=np.array([getattr(points, name) for name in SLIDER_POINTS]),
            end_effector=points.E.copy(),
            actual_path=self.actual.points(stamp_ns),
            desired_path=self.desired.points(stamp_ns),
        )
