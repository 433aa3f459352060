"""The trajectory registry: ``TRAJECTORIES[name] = (trajectory class, settings class, preset)``.

A trajectory module registers its class with :func:`register_trajectory`, once per
name (the three multi-sine presets share one class); the ``trajectories.<name>``
YAML section is validated by the settings class, starting from the preset.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from pantograph_control.core.registry import Registry

__all__ = ["TRAJECTORIES", "TrajectoryEntry", "register_trajectory"]


@dataclass(frozen=True)
class TrajectoryEntry:
    """One registered trajectory: ``name`` (``trajectory.name`` and section), a
    :class:`~pantograph_control.core.trajectories.base.Trajectory` subclass built as
    ``trajectory_class(settings, kinematics, start_time_s, name)``, the settings class of
    ``trajectories.<name>`` and the ``preset`` of this name (what differs from the class defaults)."""

    name: str
    trajectory_class: type
    settings_class: type
    preset: Mapping[str, Any] = field(default_factory=dict)

    def default_settings(self, **changes):
        """The preset settings of this name (what a missing YAML section means), with ``changes``."""
        return self.settings_class(**{**self.preset, "key": f"trajectories.{self.name}", **changes})


#: Every trajectory, in registration order (the order of the YAML sections).
TRAJECTORIES: Registry[TrajectoryEntry] = Registry("trajectory")


def register_trajectory(name: str, settings_class: type, **preset):
    """Class decorator: register a trajectory class as ``name`` with its settings class and preset."""

    def decorator(cls):
        TRAJECTORIES.add(name, TrajectoryEntry(name, cls, settings_class, dict(preset)))
        return cls

    return decorator
