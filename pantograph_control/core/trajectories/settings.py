"""The ``trajectories:`` YAML section: the common start time and one subsection per registered trajectory."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from pantograph_control.core.schema import Section, entries, init_with_entries, param
from pantograph_control.core.trajectories.registry import TRAJECTORIES

__all__ = ["TrajectorySettings"]


@dataclass(frozen=True, init=False)
class TrajectorySettings(Section):
    """YAML section ``trajectories``: one subsection per entry of :data:`TRAJECTORIES` (missing keys: the preset)."""

    key = "trajectories"

    start_time_s: float = param(
        0.0, unit="s", ge=0.0, le=1.0e6,
        description="Global time at which the motion begins; the start point is held at rest before it.")
    sections: Mapping[str, Any] = entries(TRAJECTORIES)

    __init__ = init_with_entries
