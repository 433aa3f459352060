"""The whole project configuration, composed from its validated sections.

``load_settings()`` reads ``config/pantograph.yaml`` (or any file in the same
format) and returns a frozen :class:`Settings`. Each section is validated by
the dataclass of the module that owns it, so an error names the section, the
key and what was expected. Nodes build the same dataclasses from their ROS
parameters, so a value means the same thing everywhere.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Mapping

from pantograph_control.core.config import (
    ActuatorLimits,
    ConfigError,
    Geometry,
    LumpedMasses,
    Rates,
    TABLE1_MASSES,
    mapping_to_dataclass,
    read_parameter_file,
    require_payload_kg,
)

__all__ = ["Settings", "load_settings", "nominal_masses_from"]



def _section(document: Mapping, name: str) -> Mapping:
    value = document.get(name, {})
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ConfigError(f"section '{name}' must be a mapping, got {type(value).__name__}")
    return value


def nominal_masses_from(nominal: Mapping, geometry: Geometry, mechanism=None) -> LumpedMasses:
    """Lumped masses for the nominal plant from the ``nominal`` section.

    ``mass_source: table1`` uses the paper's Table 1 (or ``nominal.table1``
    overrides); ``mass_source: mechanism`` lumps the real plant's link masses
    with the paper's section-5 rule (``pantograph_control.core.mechanism.lump_masses``).
    """
    source = nominal.get("mass_source", "table1")
    if source == "table1":
        override = nominal.get("table1")
        if override:
            return mapping_to_dataclass(LumpedMasses, override, "nominal.table1")
        return TABLE1_MASSES
    if source == "mechanism":
        if mechanism is None:
            raise ConfigError("nominal.mass_source is 'mechanism' but the file has no 'mechanism' section")
        from pantograph_control.core.mechanism import lump_masses

        return lump_masses(mechanism, geometry)
    raise ConfigError(f"nominal.mass_source must be 'table1' or 'mechanism', got {source!r}")


@dataclass(frozen=True)
class Settings:
    """Validated project configuration. Field units are in each section's docs."""

    geometry: Geometry
    nominal_masses: LumpedMasses
    payload_kg: float
    rates: Rates
    actuators: ActuatorLimits
    controller: Any  # pantograph_control.core.controllers.gains.ControllerSettings
    estimator: Any  # pantograph_control.core.estimation.EstimatorSettings
    trajectories: Any  # pantograph_control.core.trajectories.TrajectorySettings
    mechanism: Any  # pantograph_control.core.mechanism.MechanismSettings, or None
    plant: Any  # pantograph_sim.plant.PlantSettings, or None
    source: str  # the file it came from

    def __post_init__(self):
        require_payload_kg(self.payload_kg)


def load_settings(path: str | os.PathLike | None = None, node_name: str | None = None) -> Settings:
    """Load and validate the project YAML (default: the package's ``config/pantograph.yaml``)."""
    from pantograph_control.core.controllers.gains import ControllerSettings
    from pantograph_control.core.estimation import EstimatorSettings
    from pantograph_control.core.trajectories import TrajectorySettings

    document = read_parameter_file(path, node_name=node_name)
    geometry = mapping_to_dataclass(Geometry, _section(document, "geometry"), "geometry")

    mechanism = None
    plant = None
    if "mechanism" in document:
        from pantograph_control.core.mechanism import MechanismSettings

        mechanism = MechanismSettings.from_mapping(_section(document, "mechanism"))
    if "plant" in document:
        from pantograph_control.core.mechanism import PlantSettings

        plant = PlantSettings.from_mapping(_section(document, "plant"))

    return Settings(
        geometry=geometry,
        nominal_masses=nominal_masses_from(_section(document, "nominal"), geometry, mechanism),
        payload_kg=document.get("payload_kg", 0.0),
        rates=mapping_to_dataclass(Rates, _section(document, "rates"), "rates"),
        actuators=mapping_to_dataclass(ActuatorLimits, _section(document, "actuators"), "actuators"),
        controller=ControllerSettings.from_mapping(_section(document, "controller")),
        estimator=EstimatorSettings.from_mapping(_section(document, "estimator")),
        trajectories=TrajectorySettings.from_mapping(_section(document, "trajectories")),
        mechanism=mechanism,
        plant=plant,
        source=str(path) if path is not None else "package default",
    )
