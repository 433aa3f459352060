"""The loaded configuration: the parameter document (``config/pantograph.yaml``, a ROS 2 ``--params-file``) as one
validated :class:`Settings`. Sections of other modules are imported when first used: any module may import this.
"""

from __future__ import annotations

import difflib
import os
from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import TYPE_CHECKING, Any, Mapping

from pantograph_control.core.parameter_file import (ALL_NODES_SECTION, flatten_parameters, read_parameter_file,
                                                    read_parameter_files, read_parameter_sections, section_applies)
from pantograph_control.core.node_settings import (CommandSourceSettings, InteropSettings, OverloadSettings,
                                                   RealtimeSettings, SchedulingSettings, TrajectoryStreamSettings,
                                                   VisualizationSettings)
from pantograph_control.core.schema import (ALL_NODES, CONTROLLER_NODE, PLANT_NODE, TRAJECTORY_NODE, ConfigError,
                                            Section, mapping_to_dataclass, param, param_info, parameter_specs,
                                            section)

if TYPE_CHECKING:  # their modules import this one: schema.section imports them when first used
    from pantograph_control.core.commands import MotionSettings
    from pantograph_control.core.controllers import ControllerSettings
    from pantograph_control.core.estimation import EstimatorSettings
    from pantograph_control.core.mechanism import MechanismSettings, PlantSettings
    from pantograph_control.core.trajectories import TrajectorySettings

__all__ = ["GRAVITY_M_S2", "MAX_PAYLOAD_KG", "CLOCK_MODES", "ROS_KEYS", "TOOL_SECTIONS", "require_payload_kg",
           "Geometry", "LumpedMasses", "TABLE1_MASSES", "Rates", "ActuatorLimits", "NominalSettings",
           "nominal_masses_from", "Settings", "load_settings", "check_parameter_file"]

#: Gravity magnitude [m/s^2], acting along -y.
GRAVITY_M_S2 = 9.81
#: Largest payload the paper rates the manipulator for [kg] (the one definition).
MAX_PAYLOAD_KG = 4.0
_CORE = "pantograph_control.core."

#: Top-level parameters that belong to ROS itself, not to the schema.
ROS_KEYS = frozenset({"use_sim_time", "qos_overrides", "start_type_description_service"})
#: Top-level sections of the YAML that configure a tool, not a node (validated by that tool).
TOOL_SECTIONS = frozenset({"robustness", "view"})
#: Values of ``clock_mode``.
CLOCK_MODES = ("realtime", "lockstep")
#: Values of ``nominal.mass_source``.
MASS_SOURCES = ("table1", "mechanism")


def require_payload_kg(value: Any, name: str = "payload_kg") -> float:
    """Return ``value`` as a payload [kg], checked as the ``payload_kg`` key is (``[0, MAX_PAYLOAD_KG]``),
    or raise ConfigError naming ``name``."""
    return _PAYLOAD_KG.check(name, value)


@dataclass(frozen=True)
class Geometry(Section):
    """Link lengths [m] and workspace margins (paper section 3; each key's meaning in its ``param``)."""

    key = "geometry"

    a_m: float = param(0.1, unit="m", gt=0.0, le=10.0, description="Short link length a = AC = BC = DF.")
    b_m: float = param(0.475, unit="m", gt=0.0, le=10.0, description="Long link length b = CD = BF = FE.")
    max_reach_ratio: float = param(
        0.95, unit="-", gt=0.0, lt=1.0,
        description="Workspace limit |AB| <= ratio * 2a, margin from the stretched singularity at |AB| = 2a.")
    min_plane_radius_m: float = param(
        0.02, unit="m", gt=0.0, le=10.0, constraints="< 2 a max_reach_ratio",
        description="Workspace limit sqrt(xa^2 + za^2) >= this, margin from the plane angle phi undefined at 0.")

    def __post_init__(self):
        super().__post_init__()
        ratio, radius = self.max_reach_ratio, self.min_plane_radius_m
        if radius >= 2.0 * ratio * self.a_m:
            raise ConfigError(f"geometry.min_plane_radius_m = {radius} m leaves no workspace below the reach "
                              f"limit {2.0 * ratio * self.a_m} m")


def _lumped_mass(point: str):
    return param(kind="float", unit="kg", ge=0.0, le=1000.0, description=f"Nominal lumped mass at {point}.")


@dataclass(frozen=True)
class LumpedMasses(Section):
    """The nominal plant's five point masses [kg] (paper section 5, Fig. 4, Table 1)."""

    key = "nominal.table1"

    A_kg: float = _lumped_mass("A (moves in y and z with the horizontal slider)")
    A1_kg: float = _lumped_mass("A1 (moves in y with the vertical slider)")
    B_kg: float = _lumped_mass("B (moves in x with the x slider)")
    D_kg: float = _lumped_mass("the apex D (moves in x, y and z)")
    E_kg: float = _lumped_mass("the end-effector E, payload excluded")

    @property
    def total_kg(self) -> float:
        """Sum of the five lumped masses [kg]."""
        return self.A_kg + self.A1_kg + self.B_kg + self.D_kg + self.E_kg


#: Table 1 of the paper: the preset the paper's nominal plant uses.
TABLE1_MASSES = LumpedMasses(A_kg=2.6889, A1_kg=1.232, B_kg=1.4683, D_kg=5.2628, E_kg=2.886)


@dataclass(frozen=True)
class Rates(Section):
    """Loop rates [Hz]. The physics rate is an integer multiple of the control rate."""

    key = "rates"

    control_hz: float = param(
        1000.0, unit="Hz", gt=0.0, le=100000.0,
        description="Control rate: controller tick and plant step in both clock modes.")
    physics_hz: float = param(
        8000.0, unit="Hz", gt=0.0, le=1000000.0, constraints="integer multiple of rates.control_hz",
        description="Physics rate of the PyBullet plant.")

    def __post_init__(self):
        super().__post_init__()
        control, physics = self.control_hz, self.physics_hz
        ratio = physics / control
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(f"rates.physics_hz ({physics}) must be an integer multiple of rates.control_hz "
                              f"({control}); the ratio is {ratio}")

    @property
    def control_period_s(self) -> float:
        """Control period [s]."""
        return 1.0 / self.control_hz

    @property
    def physics_substeps(self) -> int:
        """Physics steps per control period [-]."""
        return int(round(self.physics_hz / self.control_hz))


@dataclass(frozen=True)
class ActuatorLimits(Section):
    """Per-slider force saturation ``|f_i| <= force_limit_N[i]`` [N] (x, y, z)."""

    key = "actuators"

    force_limit_N: tuple[float, float, float] = param(
        (1500.0, 1500.0, 1500.0), unit="N", gt=0.0, le=1.0e6,
        description="Per-slider force saturation |f_i| <= limit (x, y, z).")


@dataclass(frozen=True)
class NominalSettings(Section):
    """The ``nominal:`` section: where the nominal plant's lumped masses come from (paper section 5)."""

    key = "nominal"

    mass_source: str = param(
        "table1", choices=MASS_SOURCES,
        description="Nominal masses: the paper's Table 1 (nominal.table1) or lumped from the real plant's links "
                    "(mechanism.*) with the section-5 rule.")
    table1: LumpedMasses = section(lambda: TABLE1_MASSES)


def nominal_masses_from(nominal: NominalSettings | Mapping, geometry: Geometry, mechanism=None) -> LumpedMasses:
    """Lumped masses of the nominal plant: ``nominal.table1``, or the real plant's links lumped by the
    section-5 rule (:func:`pantograph_control.core.mechanism.lump_masses`) as ``nominal.mass_source`` says."""
    if not isinstance(nominal, NominalSettings):
        nominal = NominalSettings.from_mapping(nominal)
    if nominal.mass_source == "table1":
        return nominal.table1
    if mechanism is None:
        raise ConfigError("nominal.mass_source is 'mechanism' but no 'mechanism' section was given")
    from pantograph_control.core.mechanism import lump_masses

    return lump_masses(mechanism, geometry)


_ALL = ALL_NODES
_PLANT = (PLANT_NODE,)
_CONTROLLER = (CONTROLLER_NODE,)


@dataclass(frozen=True)
class Settings(Section):
    """The validated parameter document: each field is one top-level key of ``config/pantograph.yaml``."""

    geometry: Geometry = section(Geometry, read_only=True, nodes=_ALL)
    nominal: NominalSettings = section(NominalSettings, read_only=True, nodes=_CONTROLLER)
    payload_kg: float = param(
        0.0, unit="kg", ge=0.0, le=MAX_PAYLOAD_KG, read_only=False, nodes=(PLANT_NODE, CONTROLLER_NODE),
        description="Payload at the end-effector. Plant node: the real payload; controller node: the payload the "
                    "nominal model assumes. Settable at run time.")
    rates: Rates = section(Rates, read_only=True, nodes=_ALL)
    actuators: ActuatorLimits = section(ActuatorLimits, read_only=True, nodes=_CONTROLLER)
    controller: ControllerSettings = section(_CORE + "controllers:ControllerSettings", read_only=False,
                                             nodes=_CONTROLLER)
    estimator: EstimatorSettings = section(_CORE + "estimation:EstimatorSettings", read_only=True, nodes=_CONTROLLER)
    # A new shape mid-stream would make the setpoints jump: trajectories are fixed at start-up.
    trajectories: TrajectorySettings = section(_CORE + "trajectories:TrajectorySettings", read_only=True,
                                               nodes=(PLANT_NODE, TRAJECTORY_NODE))
    # The controller holds the links too, so that nominal.mass_source 'mechanism' lumps the same bodies.
    mechanism: MechanismSettings = section(_CORE + "mechanism:MechanismSettings", read_only=True,
                                           nodes=(PLANT_NODE, CONTROLLER_NODE))
    plant: PlantSettings = section(_CORE + "mechanism:PlantSettings", read_only=True, nodes=_PLANT)
    # ---- node-level keys
    clock_mode: str = param(
        "realtime", choices=CLOCK_MODES, read_only=True, nodes=_ALL,
        description="'realtime': wall-clock timers at the control rate; 'lockstep': the plant publishes /clock and "
                    "advances one control period per received command (deterministic, may run faster than real time). "
                    "Same value on all three nodes.")
    diagnostics_period_s: float = param(
        1.0, unit="s", ge=0.1, le=60.0, read_only=True, nodes=_ALL, description="Period of the /diagnostics status.")
    command_timeout_s: float = param(
        0.05, unit="s", ge=0.001, le=10.0, read_only=False, nodes=_PLANT,
        description="Real time only: a force command older than this (or none at all) engages the holding brake "
                    "(sliders held where they are) until commands resume.")
    clock_spin_s: float = param(
        0.0, unit="s", ge=0.0, le=0.0009, read_only=True, nodes=_PLANT,
        description="Real time only: the plant's clock thread sleeps until this long before each deadline, then reads "
                    "the clock until it is reached (a hybrid sleep: the ~0.1 ms wake-up leaves the state's lateness, "
                    "for at most this much CPU per period; 0: sleep only). Worth it where a core is free for it: "
                    "config/realtime_composed.yaml sets 0.00015.")
    initial_position_m: tuple = param(
        (0.0, 0.0, 0.0), unit="m", ge=-1.0, le=1.0, read_only=True, nodes=_PLANT,
        description="Initial slider positions (xa, ya, za); all zeros: the start point of trajectory trajectory.name "
                    "(as the in-process loop does).")
    lockstep_resend_s: float = param(
        0.2, unit="s", ge=0.01, le=10.0, read_only=True, nodes=_PLANT,
        description="Lockstep only: wall time after which the current state is published again if no command for it "
                    "arrived (start-up discovery; the controller answers a repeated state with its cached command, so "
                    "the run stays deterministic).")
    state_timeout_s: float = param(
        0.05, unit="s", ge=0.001, le=10.0, read_only=False, nodes=_CONTROLLER,
        description="Real time only: joint states older than this stop the commanding (no force is published, "
                    "integrators are frozen) until fresh states arrive.")
    monitor_decimation: int = param(
        1, unit="-", ge=1, le=1000, read_only=True, nodes=_CONTROLLER,
        description="Publish desired_end_effector, actual_end_effector and tracking_error with every N-th command only "
                    "(1: every command; lockstep runs use 1 so that runs compare sample by sample).")
    realtime: RealtimeSettings = section(RealtimeSettings, read_only=True, nodes=_CONTROLLER)
    overload: OverloadSettings = section(OverloadSettings, read_only=True, nodes=(PLANT_NODE, CONTROLLER_NODE))
    scheduling: SchedulingSettings = section(SchedulingSettings, read_only=True, nodes=(PLANT_NODE, CONTROLLER_NODE))
    trajectory: TrajectoryStreamSettings = section(TrajectoryStreamSettings, read_only=True,
                                                   nodes=(TRAJECTORY_NODE,))
    visualization: VisualizationSettings = section(VisualizationSettings, read_only=True, nodes=_PLANT)
    motion: MotionSettings = section(_CORE + "commands:MotionSettings", read_only=True, nodes=(TRAJECTORY_NODE,))
    interop: InteropSettings = section(InteropSettings, read_only=True, nodes=(PLANT_NODE, CONTROLLER_NODE))
    command_source: CommandSourceSettings = section(CommandSourceSettings, read_only=True, nodes=_PLANT)
    source: str = field(default="package default", compare=False)

    @cached_property
    def nominal_masses(self) -> LumpedMasses:
        """Lumped masses of the nominal plant [kg] (``nominal.mass_source``)."""
        return nominal_masses_from(self.nominal, self.geometry, self.mechanism)

    @classmethod
    def from_document(cls, document: Mapping[str, Any], source: str = "document") -> "Settings":
        """Validate a nested parameter document, missing keys taking the defaults; ROS's keys and the tools'
        sections are passed over, any other unknown key is a ConfigError (a typo must not fall back to a default)."""
        if not isinstance(document, Mapping):
            raise ConfigError(f"a parameter document must be a mapping, got {type(document).__name__}")
        known = [f.name for f in fields(cls) if f.compare]
        unknown = sorted(str(key) for key in document if key not in known and key not in ROS_KEYS | TOOL_SECTIONS)
        if unknown:
            raise ConfigError(f"unknown top-level key(s) {unknown} in {source}; expected some of {sorted(known)} "
                              f"(or ROS's {sorted(ROS_KEYS)}, or a tool section {sorted(TOOL_SECTIONS)})")
        return mapping_to_dataclass(cls, {k: v for k, v in document.items() if k in known}, source=source)


#: The ``payload_kg`` key's declaration, the one payload check (:func:`require_payload_kg`).
_PAYLOAD_KG = param_info(Settings, "payload_kg")


def load_settings(*paths: str | os.PathLike | None, node_name: str | None = None) -> Settings:
    """Load and validate parameter files layered as repeated ``--params-file`` (later ones win key by key; none:
    the package's ``config/pantograph.yaml``); with ``node_name`` the sections that apply to it are merged in."""
    paths = tuple(p for p in paths if p is not None)
    return Settings.from_document(read_parameter_files(paths or [None], node_name=node_name),
                                  source=" + ".join(map(str, paths)) or "package default")


def check_parameter_file(path: str | os.PathLike) -> None:
    """Validate every section of a parameter file as each node it applies to will read it; a key the node does not
    declare is refused (ROS would drop it), another package's node left alone unless a near miss of ours."""
    sections = read_parameter_sections(path)
    specs = {spec.name: spec for spec in parameter_specs(Settings.from_document(
        sections.get(ALL_NODES_SECTION, {}), source=f"{path} (section '{ALL_NODES_SECTION}')"))}
    for key, params in sections.items():
        _check_ros_types(params, specs, f"{path} (section '{key}')")
        nodes = [node for node in ALL_NODES if section_applies(key, node)]
        if key == ALL_NODES_SECTION:
            continue
        if not nodes:
            near = difflib.get_close_matches(key.rstrip("/").rsplit("/", 1)[-1], ALL_NODES, n=1, cutoff=0.8)
            if near:
                raise ConfigError(f"section '{key}' of {path} names no node of pantograph_control (did you mean "
                                  f"'/**/{near[0]}'?); expected '/**' or a section of one of {list(ALL_NODES)}")
            continue
        where = f"{path} (section '{key}', over '{ALL_NODES_SECTION}')"
        for node in nodes:
            Settings.from_document(read_parameter_file(path, node_name=node), source=where)
        ours = {k: v for k, v in params.items() if k not in ROS_KEYS | TOOL_SECTIONS}
        stray = [f"{name} (declared by {'/'.join(specs[name].nodes)})" for name in sorted(flatten_parameters(ours))
                 if not set(specs[name].nodes) & set(nodes)]
        if stray:
            raise ConfigError(f"{where}: {', '.join(stray)} "
                              f"not declared by {' or '.join(nodes)}, which would ignore it; expected it under "
                              f"'{ALL_NODES_SECTION}' or the section of a node that declares it")


def _whole(value) -> bool:
    """Whether YAML (and so rcl) reads ``value`` as an integer."""
    return isinstance(value, int) and not isinstance(value, bool)


def _check_ros_types(params: Mapping, specs: Mapping, where: str) -> None:
    """Refuse a whole number where a node declares a double (``payload_kg: 4``): rcl types it an
    integer and the node would refuse it at start-up."""
    for name, value in flatten_parameters({k: v for k, v in params.items() if k not in TOOL_SECTIONS}).items():
        kind = specs[name].info.kind if name in specs else None
        if (kind == "float" and _whole(value)) or (kind == "float_array" and isinstance(value, list)
                                                   and value and all(_whole(v) for v in value)):
            written = f"{float(value)!r}" if kind == "float" else str([float(v) for v in value])
            raise ConfigError(f"{name}: {value!r} in {where} is an integer to ROS, but {name} is a double; "
                              f"expected a number with a decimal point: {name}: {written}")
