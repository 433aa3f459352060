"""The trajectory registry ``TRAJECTORIES`` and its YAML section ``trajectories:`` (:class:`TrajectorySettings`).

A trajectory module registers its class once per name (the three multi-sine presets share one class); the
``trajectories.<name>`` section is validated by the settings class, starting from the preset.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from pantograph_control.core.registry import Entry, Registry
from pantograph_control.core.schema import Section, entries, init_with_entries, param

__all__ = ["TRAJECTORIES", "TrajectoryEntry", "TrajectorySettings", "register_trajectory"]


class TrajectoryEntry(Entry):
    """A registered trajectory: a :class:`~pantograph_control.core.trajectories.base.Trajectory` subclass, built as
    ``trajectory_class(settings, kinematics, start_time_s, name)``, and its settings class and preset."""

    trajectory_class = property(lambda self: self.cls)


#: Every trajectory, in registration order (the order of the YAML sections).
TRAJECTORIES: Registry[TrajectoryEntry] = Registry("trajectory", "trajectories", TrajectoryEntry)
#: Class decorator ``register_trajectory(name, settings_class, **preset)``.
register_trajectory = TRAJECTORIES.register


@dataclass(frozen=True, init=False)
class TrajectorySettings(Section):
    """YAML section ``trajectories``: one subsection per entry of :data:`TRAJECTORIES` (missing keys: the preset)."""

    key = "trajectories"

    start_time_s: float = param(
        0.0, unit="s", ge=0.0, le=1.0e6,
        description="Global time at which the motion begins; the start point is held at rest before it.")
    sections: Mapping[str, Any] = entries(TRAJECTORIES)

    __init__ = init_with_entries
