"""The end of a run in a few lines: each node's run-summary line (``<node>: run summary: <phrase>; ...``), written by
:func:`phrase` and read by :func:`parse_summaries` with the same templates (:data:`PHRASES`), and
``pantograph_launch``'s summary of them (:func:`launch_summary`)."""

from __future__ import annotations

import math
import re
from typing import Iterable, Mapping

__all__ = ["PHRASES", "phrase", "parse_summaries", "TrackingErrorStats", "launch_summary", "NOT_RECORDED"]

#: The phrases of the nodes' run-summary lines; each ``{field}`` is a number.
PHRASES = {
    "commands": "{commands} commands",
    "unanswered": "{unanswered} of {states} states unanswered",
    "tracking": "tracking error max {max_mm} mm, RMS {rms_mm} mm over {samples} samples",
    "simulated": "{simulated_s} s simulated",
    "brake": "brake engaged {brake_engaged} time(s), released {brake_released}",
    "second_source": "{second_source_refused} command(s) of a second source refused",
    "goals": "{goals_accepted} command(s) accepted, {goals_refused} refused",
    "windows": "{windows_refused} window(s) refused",
    "overloaded": "OVERLOADED {overloads} time(s)",
    "behind": "fell behind real time {real_time_losses} time(s)"}
#: The bag and report line of a run without ``--record``.
NOT_RECORDED = "not recorded (use --record DIR)"

_NUMBER = r"(?P<{}>-?\d+(?:\.\d+)?)"


def _pattern(template: str) -> re.Pattern:
    parts = re.split(r"\{(\w+)\}", template)
    return re.compile("".join(re.escape(p) if i % 2 == 0 else _NUMBER.format(p) for i, p in enumerate(parts)))


_PATTERNS = {kind: _pattern(template) for kind, template in PHRASES.items()}


def phrase(kind: str, **values) -> str:
    """One phrase of a run-summary line, ``kind`` a key of :data:`PHRASES`, its numbers as ``values``."""
    return PHRASES[kind].format(**values)


def parse_summaries(lines: Iterable[str], marker: str = "run summary:") -> dict[str, dict[str, float]]:
    """The numbers (floats) of the run-summary lines ``<anything><node>: <marker> <phrases>`` in ``lines``, by node."""
    found: dict[str, dict[str, float]] = {}
    for line in lines:
        if marker not in line:
            continue
        head, text = line.split(marker, 1)
        node = head.strip().rstrip(":").split()[-1] if head.strip() else "node"
        values = found.setdefault(node, {})
        for pattern in _PATTERNS.values():
            match = pattern.search(text)
            if match:
                values.update({key: float(value) for key, value in match.groupdict().items()})
    return found


class TrackingErrorStats:
    """Max and RMS of the end-effector tracking error ``|E_des - E|`` over a run [m] (the monitoring samples')."""

    def __init__(self):
        self.samples = 0
        self.max_m = 0.0
        self._sum_sq = 0.0

    def add(self, error_m) -> None:
        """One error vector ``E_des - E`` [m] (3 values)."""
        x, y, z = (float(v) for v in error_m)
        sq = x * x + y * y + z * z
        if not math.isfinite(sq):
            raise ValueError(f"tracking error must be finite [m], got {error_m!r}")
        self.samples += 1
        self._sum_sq += sq
        if sq > self.max_m * self.max_m:
            self.max_m = math.sqrt(sq)

    @property
    def rms_m(self) -> float:
        """Root mean square of ``|E_des - E|`` [m] (0 before the first sample)."""
        return math.sqrt(self._sum_sq / self.samples) if self.samples else 0.0

    def phrase(self) -> str:
        """The controller's run-summary phrase (``PHRASES["tracking"]``), in mm."""
        return phrase("tracking", max_mm=f"{self.max_m * 1e3:.4f}", rms_mm=f"{self.rms_m * 1e3:.4f}",
                      samples=self.samples)


def _count(value: float | None) -> str:
    return "?" if value is None else f"{value:.0f}"


def _sum(*values: float | None) -> float | None:
    known = [v for v in values if v is not None]
    return sum(known) if known else None


def launch_summary(node_values: Mapping[str, Mapping[str, float]], what: str, elapsed_s: float, lockstep: bool,
                   bag: str | None = None, report: str | None = None, prefix: str = "[pantograph_launch]") -> list[str]:
    """The launcher's aligned summary lines from :func:`parse_summaries`'s ``{node name: {field: value}}`` (a node
    found by the end of its name), ``what`` ran for ``elapsed_s`` [s] of wall time, where ``bag`` and ``report`` are."""
    def node(kind: str) -> Mapping[str, float]:
        return next((v for name, v in node_values.items() if name.endswith(kind)), {})

    plant, controller, trajectory = node("plant_node"), node("controller_node"), node("trajectory_node")
    duration = f"{elapsed_s:.1f} s of wall time"
    if "simulated_s" in plant:
        duration += f", {plant['simulated_s']:.1f} s simulated"
    no_summary = "not reported (no controller summary)"
    tracking = (f"max {controller['max_mm']:.3f} mm, RMS {controller['rms_mm']:.3f} mm "
                f"(|E_des - E|, {controller['samples']:.0f} samples)" if "max_mm" in controller else no_summary)
    if "unanswered" in controller:
        states = controller["states"]
        unanswered = (f"{controller['unanswered']:.0f} of {states:.0f} states"
                      + (f" ({100.0 * controller['unanswered'] / states:.1f} %)" if states else ""))
    elif lockstep and controller:
        unanswered = "none (lockstep answers every state)"
    else:
        unanswered = no_summary
    brake = (f"engaged {plant['brake_engaged']:.0f} time(s), released {plant['brake_released']:.0f}"
             if "brake_engaged" in plant else "not reported (no plant summary)")
    goals = trajectory.get("goals_refused")
    sources = plant.get("second_source_refused", 0.0 if plant else None)
    windows = _sum(trajectory.get("windows_refused"), controller.get("windows_refused"))
    refused = (f"{_count(_sum(goals, sources))} command(s): {_count(goals)} goal(s) or waypoint(s) "
               f"of {_count(_sum(goals, trajectory.get('goals_accepted')))}, {_count(sources)} of a second "
               f"source; {_count(windows)} setpoint window(s)")
    overloaded = [f"{name} {values['overloads']:.0f} time(s)" for name, values in node_values.items()
                  if values.get("overloads")]
    overloaded += [f"{name} fell behind real time {values['real_time_losses']:.0f} time(s)"
                   for name, values in node_values.items() if values.get("real_time_losses")]
    rows = [("ran", what), ("for", duration), ("tracking", tracking), ("unanswered", unanswered), ("brake", brake),
            ("refused", refused), ("overloaded", ", ".join(overloaded) if overloaded else "never"),
            ("bag", bag or NOT_RECORDED), ("report", report or NOT_RECORDED)]
    width = max(len(key) for key, _ in rows)
    return [f"{prefix} summary:"] + [f"{prefix}   {key:<{width}}  {value}" for key, value in rows]
