"""The ``trajectories:`` YAML section: the common start time and one subsection per registered trajectory."""

from __future__ import annotations

from typing import Any, Mapping

from pantograph_control.core.config import ConfigError
from pantograph_control.core.registry import RegistrySections
from pantograph_control.core.schema import param, schema_info
from pantograph_control.core.trajectories.base import build_section, section_mapping
from pantograph_control.core.trajectories.registry import TRAJECTORIES

__all__ = ["TrajectorySettings"]


class TrajectorySettings(RegistrySections):
    """YAML section ``trajectories``: one subsection per entry of :data:`TRAJECTORIES`.

    Parameters
    ----------
    start_time_s : float
        Global time at which every trajectory's motion begins [s]; the start
        point is held at rest before it.
    **sections : settings
        ``name=settings`` for some registered trajectories; the others get their preset.
    """

    __slots__ = ("start_time_s",)
    scalars = ("start_time_s",)
    #: The schema of the scalar fields (the sections bring theirs).
    scalar_fields = {
        "start_time_s": param(
            0.0, unit="s", ge=0.0, le=1.0e6,
            description="Global time at which the motion begins; the start point is held at rest before it.",
        )
    }

    def __init__(self, start_time_s: float = 0.0, **sections):
        full = self._fill_sections(TRAJECTORIES, sections, "trajectories",
                                   lambda name, entry: entry.default_settings(),
                                   lambda entry: entry.settings_class)
        start = schema_info(self.scalar_fields["start_time_s"]).check("trajectories.start_time_s", start_time_s)
        self._freeze({"start_time_s": start}, full)

    @classmethod
    def from_mapping(cls, mapping: Mapping | None) -> "TrajectorySettings":
        """Build from the ``trajectories`` YAML mapping; unknown keys are an error.

        A missing subsection or key keeps the preset of that trajectory.
        """
        if mapping is None:
            mapping = {}
        if not isinstance(mapping, Mapping):
            raise ConfigError(f"section 'trajectories' must be a mapping, got {type(mapping).__name__}")
        known = {"start_time_s", *TRAJECTORIES}
        unknown = sorted(set(mapping) - known)
        if unknown:
            raise ConfigError(
                f"unknown key(s) {unknown} in section 'trajectories'; expected some of {sorted(known)}"
            )
        sections = {name: build_section(entry.default_settings(), mapping.get(name), f"trajectories.{name}")
                    for name, entry in TRAJECTORIES.items()}
        return cls(mapping.get("start_time_s", 0.0), **sections)

    def to_mapping(self) -> dict[str, Any]:
        """The YAML form, inverse of :meth:`from_mapping`."""
        return {"start_time_s": self.start_time_s,
                **{name: section_mapping(section) for name, section in self.sections.items()}}
