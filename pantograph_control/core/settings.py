"""The loaded configuration: the whole parameter document as one validated :class:`Settings`.

``config/pantograph.yaml`` is a ROS 2 parameter file (``/**: ros__parameters: ...``): the same
file goes to the nodes with ``--params-file`` and is read here (:func:`read_parameter_file`, dotted
and nested keys alike, as rcl reads them). :meth:`Settings.from_document` validates any nested
document (a whole file, or the parameters one node holds) against the schema
(:mod:`pantograph_control.core.schema`), the missing keys taking the defaults; :func:`load_settings`
layers files as repeated ``--params-file``. The sections defined in other modules are imported when
first used, so every module may import this one.
"""

from __future__ import annotations

import difflib
import os
import re
import sys
from dataclasses import dataclass, field, fields
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

import yaml

from pantograph_control.core.schema import (
    ALL_NODES,
    CONTROLLER_NODE,
    PLANT_NODE,
    TRAJECTORY_NODE,
    ConfigError,
    Section,
    mapping_to_dataclass,
    param,
    parameter_specs,
    require_positive,
    resolve,
    section,
)

#: Widest spacing of two window points the controller interpolates across [control periods]; a wider
#: hole (windows lost) is not covered. The trajectory node's real-time spacing is bounded by it.
MAX_SETPOINT_SPACING_PERIODS = 20

if TYPE_CHECKING:  # their modules import this one: schema.section imports them when first used
    from pantograph_control.core.commands import MotionSettings
    from pantograph_control.core.controllers import ControllerSettings
    from pantograph_control.core.estimation import EstimatorSettings
    from pantograph_control.core.mechanism import MechanismSettings, PlantSettings
    from pantograph_control.core.trajectories import TrajectorySettings

__all__ = [
    "GRAVITY_M_S2",
    "MAX_PAYLOAD_KG",
    "DEFAULT_CONFIG",
    "CLOCK_MODES",
    "REALTIME_TRIGGERS",
    "ROS_KEYS",
    "TOOL_SECTIONS",
    "require_payload_kg",
    "Geometry",
    "LumpedMasses",
    "TABLE1_MASSES",
    "Rates",
    "ActuatorLimits",
    "NominalSettings",
    "RealtimeSettings",
    "OverloadSettings",
    "SchedulingSettings",
    "TrajectoryStreamSettings",
    "VisualizationSettings",
    "InteropSettings",
    "CommandSourceSettings",
    "joint_list",
    "nominal_masses_from",
    "Settings",
    "load_settings",
    "find_share_file",
    "ALL_NODES_SECTION",
    "read_parameter_sections",
    "section_applies",
    "read_parameter_file",
    "read_parameter_files",
    "flatten_parameters",
    "check_parameter_file",
]

#: Gravity magnitude [m/s^2], acting along -y.
GRAVITY_M_S2 = 9.81
#: Largest payload the paper rates the manipulator for [kg] (the one definition).
MAX_PAYLOAD_KG = 4.0
PACKAGE_NAME = "pantograph_control"
DEFAULT_CONFIG = "config/pantograph.yaml"
_CORE = "pantograph_control.core."

#: Top-level parameters that belong to ROS itself, not to the schema.
ROS_KEYS = frozenset({"use_sim_time", "qos_overrides", "start_type_description_service"})
#: Top-level sections of the YAML that configure a tool, not a node (validated by that tool).
TOOL_SECTIONS = frozenset({"robustness", "view"})
#: Values of ``clock_mode``.
CLOCK_MODES = ("realtime", "lockstep")
#: Values of ``realtime.trigger``.
REALTIME_TRIGGERS = ("state", "timer")
#: Values of ``nominal.mass_source``.
MASS_SOURCES = ("table1", "mechanism")


def require_payload_kg(value: Any, name: str = "payload_kg") -> float:
    """Return ``value`` as a payload [kg] in ``[0, MAX_PAYLOAD_KG]``, or raise ConfigError (the one check)."""
    payload = require_positive(name, value, allow_zero=True)
    if payload > MAX_PAYLOAD_KG:
        raise ConfigError(f"{name} must be in [0, {MAX_PAYLOAD_KG}] kg, got {payload}")
    return payload


@dataclass(frozen=True)
class Geometry(Section):
    """Link lengths [m] and workspace margins (paper section 3; each key's meaning in its ``param``)."""

    key = "geometry"

    a_m: float = param(0.1, unit="m", gt=0.0, le=10.0, description="Short link length a = AC = BC = DF.")
    b_m: float = param(0.475, unit="m", gt=0.0, le=10.0, description="Long link length b = CD = BF = FE.")
    max_reach_ratio: float = param(
        0.95, unit="-", gt=0.0, lt=1.0,
        description="Workspace limit |AB| <= ratio * 2a, margin from the stretched singularity at |AB| = 2a.",
    )
    min_plane_radius_m: float = param(
        0.02, unit="m", gt=0.0, le=10.0, constraints="< 2 a max_reach_ratio",
        description="Workspace limit sqrt(xa^2 + za^2) >= this, margin from the plane angle phi undefined at 0.",
    )

    def __post_init__(self):
        super().__post_init__()
        ratio, radius = self.max_reach_ratio, self.min_plane_radius_m
        if radius >= 2.0 * ratio * self.a_m:
            raise ConfigError(
                f"geometry.min_plane_radius_m = {radius} m leaves no workspace below the reach "
                f"limit {2.0 * ratio * self.a_m} m"
            )


def _lumped_mass(point: str):
    return param(kind="float", unit="kg", ge=0.0, le=1000.0, description=f"Nominal lumped mass at {point}.")


@dataclass(frozen=True)
class LumpedMasses(Section):
    """The nominal plant's five point masses [kg] (paper section 5, Fig. 4, Table 1).

    ``A`` moves in y and z with the horizontal slider, ``A1`` in y with the
    vertical slider, ``B`` in x, ``D`` (the apex) and ``E`` (the end-effector,
    payload excluded) in x, y and z.
    """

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
        description="Control rate: controller tick and plant step in both clock modes.",
    )
    physics_hz: float = param(
        8000.0, unit="Hz", gt=0.0, le=1000000.0, constraints="integer multiple of rates.control_hz",
        description="Physics rate of the PyBullet plant.",
    )

    def __post_init__(self):
        super().__post_init__()
        control, physics = self.control_hz, self.physics_hz
        ratio = physics / control
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(
                f"rates.physics_hz ({physics}) must be an integer multiple of rates.control_hz "
                f"({control}); the ratio is {ratio}"
            )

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
        description="Per-slider force saturation |f_i| <= limit (x, y, z).",
    )


@dataclass(frozen=True)
class NominalSettings(Section):
    """The ``nominal:`` section: where the nominal plant's lumped masses come from (paper section 5)."""

    key = "nominal"

    mass_source: str = param(
        "table1", choices=MASS_SOURCES,
        description="Nominal masses: the paper's Table 1 (nominal.table1) or lumped from the real plant's "
                    "links (mechanism.*) with the section-5 rule.",
    )
    table1: LumpedMasses = section(lambda: TABLE1_MASSES)


def nominal_masses_from(nominal: NominalSettings | Mapping, geometry: Geometry, mechanism=None) -> LumpedMasses:
    """Lumped masses of the nominal plant from the ``nominal`` section.

    ``mass_source: table1`` uses ``nominal.table1`` (the paper's Table 1 unless
    overridden); ``mass_source: mechanism`` lumps the real plant's link masses
    with the paper's section-5 rule (:func:`pantograph_control.core.mechanism.lump_masses`).
    """
    if not isinstance(nominal, NominalSettings):
        nominal = NominalSettings.from_mapping(nominal)
    if nominal.mass_source == "table1":
        return nominal.table1
    if mechanism is None:
        raise ConfigError("nominal.mass_source is 'mechanism' but no 'mechanism' section was given")
    from pantograph_control.core.mechanism import lump_masses

    return lump_masses(mechanism, geometry)


@dataclass(frozen=True)
class RealtimeSettings(Section):
    """The ``realtime:`` section: the controller node's options for wall-clock operation."""

    key = "realtime"

    trigger: str = param(
        "state", choices=REALTIME_TRIGGERS,
        description="Real time only: 'state' answers each joint state at its arrival (setpoint of the state's "
                    "time; a watchdog timer checks for stale states); 'timer' computes on a wall-clock timer "
                    "at the control rate from the newest state (setpoint of the tick's time).",
    )
    watchdog_period_s: float = param(
        0.005, unit="s", ge=0.0005, le=1.0,
        description="Real time, trigger 'state': period of the stale-state watchdog.",
    )
    design_delay_periods: int = param(
        1, unit="control periods", ge=1, le=1000,
        description="Real time: the loop delay the gains were designed for (tuning --loop-delay-periods d); "
                    "diagnostics report the loop as degraded when the median state-to-command latency "
                    "exceeds d periods.",
    )
    gain_schedule: bool = param(
        True,
        description="Real time: switch bumplessly to the gains of config/delay_schedule.yaml for the loop delay "
                    "measured (p90 over 1 s) when it exceeds design_delay_periods, and back after "
                    "gain_schedule_hold_s without it. Lockstep never switches (its delay is one period).",
    )
    gain_schedule_hold_s: float = param(
        5.0, unit="s", ge=0.0, le=600.0,
        description="Real time: the gains of a smaller delay are taken back only once the measured delay stayed "
                    "below the one running for this long (hysteresis: a load that comes and goes does not make "
                    "the gains chatter).",
    )


@dataclass(frozen=True)
class SchedulingSettings(Section):
    """The ``scheduling:`` section: how the plant's and controller's processes ask the OS for real time."""

    key = "scheduling"

    thread_priority: int = param(
        0, unit="-", ge=0, le=99,
        description="Real time: scheduling of the process's loop thread (the plant's clock thread; a controller "
                    "process alone: its executor thread), as ros2_control's thread_priority. 0: normal scheduling; "
                    "1..99: SCHED_FIFO at that priority (root, CAP_SYS_NICE or an rtprio limit; refused, the node "
                    "logs why and runs with normal scheduling). config/realtime_scheduling.yaml sets 50; off by "
                    "default: a FIFO thread that falls behind takes its core from every normal process on it.",
    )
    lock_memory: bool = param(
        False,
        description="Real time: lock the process's memory (mlockall(MCL_CURRENT | MCL_FUTURE)): no page fault "
                    "or swap-in on the loop. Needs root, CAP_IPC_LOCK or an unlimited memlock limit (a bounded "
                    "limit is refused: a process that could not grow would fail later); refused, the node logs "
                    "why and runs unlocked.",
    )


@dataclass(frozen=True)
class OverloadSettings(Section):
    """The ``overload:`` section: when a real-time loop counts as overloaded (plant and controller nodes)."""

    key = "overload"

    overrun_fraction: float = param(
        0.2, unit="-", ge=0.0, le=1.0,
        description="Real time: the loop is overloaded (diagnostics ERROR, one ERROR log line) when over the "
                    "last second more than this share of its ticks overran (thread CPU or lateness above one "
                    "period). 0.2: a loop that loses a period every fifth tick no longer holds its rate, while "
                    "idle runs measure below 1 % (docs/reliability.md).",
    )
    unanswered_fraction: float = param(
        0.25, unit="-", ge=0.0, le=1.0,
        description="Real time, controller: overloaded when over the last second more than this share of the "
                    "plant's states went unanswered. 0.25: above the idle three-process layout (6-9 %) and the "
                    "composed one (< 1 %), below the collapsed runs of a loaded or slow machine (31-98 %).",
    )
    recovery_s: float = param(
        3.0, unit="s", ge=0.0, le=600.0,
        description="Real time: an overloaded loop counts as recovered (INFO log line) after this long below "
                    "both thresholds, so a load that comes and goes gives one ERROR line, not one a second.",
    )


@dataclass(frozen=True)
class TrajectoryStreamSettings(Section):
    """The ``trajectory:`` section: which trajectory is streamed, and how."""

    key = "trajectory"

    name: str = param(
        "sine_20", choices=lambda: resolve(_CORE + "trajectories:TRAJECTORIES").names(),
        nodes=(PLANT_NODE, TRAJECTORY_NODE),
        description="Trajectory to stream (its shape is in trajectories.<name>); the plant starts at its start "
                    "point when initial_position_m is all zeros. Fixed at start-up.",
    )
    window_s: float = param(
        0.2, unit="s", ge=0.01, le=10.0, read_only=False, constraints="> 2 / trajectory.publish_hz",
        description="Look-ahead of each published setpoint window; points are on the control grid.",
    )
    realtime_point_spacing_periods: int = param(
        5, unit="control periods", ge=1, le=MAX_SETPOINT_SPACING_PERIODS,
        description="Real time: one window point every this many control periods; the controller "
                    "interpolates between points with the quintic Hermite of their q, qd, qdd (exact to "
                    "degree 5), so a window costs a fifth to publish and parse at 5. Lockstep: always 1, "
                    "every tick on a point, bit for bit the in-process setpoints.",
    )
    publish_hz: float = param(
        20.0, unit="Hz", ge=1.0, le=1000.0,
        description="Real time: rate at which windows are published. Lockstep: a window is published "
                    "whenever /clock passes the middle of the previous one.",
    )
    start_delay_s: float = param(
        1.0, unit="s", ge=0.0, le=3600.0,
        description="Real time only: the trajectory's t = 0 is this long after the first subscriber (the "
                    "controller) is matched, on the ROS clock (lockstep: t = 0 is simulated time 0).",
    )

    def __post_init__(self):
        super().__post_init__()
        if self.window_s <= 2.0 / self.publish_hz:
            raise ConfigError(
                f"trajectory.window_s = {self.window_s} s must exceed two publishing periods "
                f"(2 / trajectory.publish_hz = {2.0 / self.publish_hz} s), or the controller runs dry"
            )


@dataclass(frozen=True)
class VisualizationSettings(Section):
    """The ``visualization:`` section: the plant node's live view (``markers``, visualization_msgs/MarkerArray)."""

    key = "visualization"

    rate_hz: float = param(
        30.0, unit="Hz", ge=0.0, le=1000.0,
        description="Rate of the live view on 'markers' (MarkerArray in frame world: links, sliders, E and the "
                    "last 2 s of the desired and actual E paths), on stamp time (simulated time in lockstep); "
                    "0 disables it.",
    )


def joint_list(text: str, what: str) -> tuple[str, ...]:
    """The joint names of a comma-separated list (``"a, b, c"``), or raise ConfigError naming ``what``.

    Raises
    ------
    ConfigError
        If a name is empty or repeated.
    """
    names = tuple(name.strip() for name in text.split(",")) if text.strip() else ()
    if any(not name for name in names):
        raise ConfigError(f"{what} must be joint names separated by commas, got {text!r}")
    if len(set(names)) != len(names):
        raise ConfigError(f"{what} names a joint twice: {text!r}")
    return names


@dataclass(frozen=True)
class InteropSettings(Section):
    """The ``interop:`` section: the ros2_control topics (docs/ros_interface.md, "ros2_control").

    Every topic is off (empty) by default: the nodes then speak the package's topics only. Both nodes
    declare the section (one document); each reads the keys its description starts with.
    """

    key = "interop"

    joint_names: str = param(
        "slider_x, slider_y, slider_z",
        description="The robot's names of slider_x, slider_y, slider_z (comma-separated, in this order), "
                    "as the ros2_control topics carry them (joint_states_topic, effort_commands_topic, "
                    "commands_topic, states_topic).",
    )
    joint_states_topic: str = param(
        "",
        description="Controller: read the joint states here instead of joint_states, by name (any order, "
                    "other joints ignored), e.g. '/joint_states' of a joint_state_broadcaster; empty: the "
                    "package's joint_states (slider_x/y/z in order).",
    )
    effort_commands_topic: str = param(
        "",
        description="Controller: also publish each force command here as std_msgs/Float64MultiArray in the "
                    "order of command_joints, e.g. '/effort_controller/commands' of a "
                    "JointGroupEffortController; empty: off.",
    )
    command_joints: str = param(
        "",
        description="Controller: the effort controller's 'joints' list in its order (comma-separated, the "
                    "three names of joint_names); empty: the order of joint_names.",
    )
    commands_topic: str = param(
        "",
        description="Plant: also take force commands as sensor_msgs/JointState (names of joint_names, any "
                    "order, field effort [N]) here, the topic_based_ros2_control pattern (its "
                    "joint_commands_topic, e.g. '/robot_joint_commands'); empty: off.",
    )
    states_topic: str = param(
        "",
        description="Plant: also publish the joint states with the names of joint_names here (the "
                    "topic_based_ros2_control joint_states_topic, e.g. '/robot_joint_states'); empty: off.",
    )

    def __post_init__(self):
        super().__post_init__()
        if len(self.names) != 3:
            raise ConfigError(f"interop.joint_names must name 3 joints (slider_x, slider_y, slider_z), "
                              f"got {self.joint_names!r}")
        order = joint_list(self.command_joints, "interop.command_joints")
        if order and sorted(order) != sorted(self.names):
            raise ConfigError(f"interop.command_joints must be the joints of interop.joint_names "
                              f"{list(self.names)} in any order, got {list(order)}")

    @property
    def names(self) -> tuple[str, ...]:
        """The robot's names of slider_x, slider_y, slider_z."""
        return joint_list(self.joint_names, "interop.joint_names")

    @property
    def command_order(self) -> tuple[int, ...]:
        """For each entry of the effort controller's command, the slider (0, 1, 2 for x, y, z) it drives."""
        order = joint_list(self.command_joints, "interop.command_joints") or self.names
        return tuple(self.names.index(name) for name in order)


@dataclass(frozen=True)
class CommandSourceSettings(Section):
    """The ``command_source:`` section: one source of force commands at a time (docs/reliability.md)."""

    key = "command_source"

    exclusive: bool = param(
        True,
        description="The first source whose force command reaches the plant owns the force input; another "
                    "source's commands are refused and counted (a WARN names it) until the owner goes away.",
    )
    release_s: float = param(
        0.5, unit="s", ge=0.01, le=60.0,
        description="The owner has gone away after this long without a command (or at once when its node "
                    "no longer publishes on the command topic); the next source may then take over.",
    )


_ALL = ALL_NODES
_PLANT = (PLANT_NODE,)
_CONTROLLER = (CONTROLLER_NODE,)


@dataclass(frozen=True)
class Settings(Section):
    """The validated parameter document: every section, and the node-level keys.

    Each field is one top-level key of ``config/pantograph.yaml`` (units in the
    sections' docs). ``nodes`` in the schema says which node declares a key.
    """

    geometry: Geometry = section(Geometry, read_only=True, nodes=_ALL)
    nominal: NominalSettings = section(NominalSettings, read_only=True, nodes=_CONTROLLER)
    payload_kg: float = param(
        0.0, unit="kg", ge=0.0, le=MAX_PAYLOAD_KG, read_only=False, nodes=(PLANT_NODE, CONTROLLER_NODE),
        description="Payload at the end-effector. Plant node: the real payload; controller node: the payload "
                    "the nominal model assumes. Settable at run time.",
    )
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
        description="'realtime': wall-clock timers at the control rate; 'lockstep': the plant publishes /clock "
                    "and advances one control period per received command (deterministic, may run faster "
                    "than real time). Same value on all three nodes.",
    )
    diagnostics_period_s: float = param(
        1.0, unit="s", ge=0.1, le=60.0, read_only=True, nodes=_ALL, description="Period of the /diagnostics status.",
    )
    command_timeout_s: float = param(
        0.05, unit="s", ge=0.001, le=10.0, read_only=False, nodes=_PLANT,
        description="Real time only: a force command older than this (or none at all) engages the holding "
                    "brake (sliders held where they are) until commands resume.",
    )
    clock_spin_s: float = param(
        0.0, unit="s", ge=0.0, le=0.0009, read_only=True, nodes=_PLANT,
        description="Real time only: the plant's clock thread sleeps until this long before each deadline, "
                    "then reads the clock until it is reached (a hybrid sleep: the ~0.1 ms wake-up leaves "
                    "the state's lateness, for at most this much CPU per period; 0: sleep only). Worth it "
                    "where a core is free for it: config/realtime_composed.yaml sets 0.00015.",
    )
    initial_position_m: tuple = param(
        (0.0, 0.0, 0.0), unit="m", ge=-1.0, le=1.0, read_only=True, nodes=_PLANT,
        description="Initial slider positions (xa, ya, za); all zeros: the start point of trajectory "
                    "trajectory.name (as the in-process loop does).",
    )
    lockstep_resend_s: float = param(
        0.2, unit="s", ge=0.01, le=10.0, read_only=True, nodes=_PLANT,
        description="Lockstep only: wall time after which the current state is published again if no command "
                    "for it arrived (start-up discovery; the controller answers a repeated state with its "
                    "cached command, so the run stays deterministic).",
    )
    state_timeout_s: float = param(
        0.05, unit="s", ge=0.001, le=10.0, read_only=False, nodes=_CONTROLLER,
        description="Real time only: joint states older than this stop the commanding (no force is published, "
                    "integrators are frozen) until fresh states arrive.",
    )
    monitor_decimation: int = param(
        1, unit="-", ge=1, le=1000, read_only=True, nodes=_CONTROLLER,
        description="Publish desired_end_effector, actual_end_effector and tracking_error with every N-th "
                    "command only (1: every command; lockstep runs use 1 so that runs compare sample by sample).",
    )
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
        """Validate a nested parameter document; missing keys take the schema's defaults.

        ROS's keys (:data:`ROS_KEYS`) and the tools' sections (:data:`TOOL_SECTIONS`) are passed
        over; any other unknown key is a ConfigError (a typo must not fall back to a default).
        """
        if not isinstance(document, Mapping):
            raise ConfigError(f"a parameter document must be a mapping, got {type(document).__name__}")
        known = [f.name for f in fields(cls) if f.compare]
        unknown = sorted(str(key) for key in document if key not in known and key not in ROS_KEYS | TOOL_SECTIONS)
        if unknown:
            raise ConfigError(f"unknown top-level key(s) {unknown} in {source}; expected some of {sorted(known)} "
                              f"(or ROS's {sorted(ROS_KEYS)}, or a tool section {sorted(TOOL_SECTIONS)})")
        return mapping_to_dataclass(cls, {k: v for k, v in document.items() if k in known}, source=source)


def load_settings(*paths: str | os.PathLike | None, node_name: str | None = None) -> Settings:
    """Load and validate parameter files layered as repeated ``--params-file`` (later ones win key by key).

    No path (or ``None``) is the package's ``config/pantograph.yaml``; with ``node_name``
    every section that applies to that node is merged in too.
    """
    paths = tuple(p for p in paths if p is not None)
    if not paths:
        return Settings.from_document(read_parameter_file(None, node_name=node_name), source="package default")
    document = read_parameter_files(paths, node_name=node_name)
    return Settings.from_document(document, source=" + ".join(str(p) for p in paths))


# ----------------------------------------------------------------- file access
def _source_tree_root() -> Path:
    return Path(__file__).resolve().parents[2]


def find_share_file(relative: str) -> Path:
    """Locate a data file of the package (``config/...``, ``urdf/...``, ``launch/...``).

    Looked up in ``$PANTOGRAPH_CONTROL_SHARE``, the ament index (a colcon install),
    ``<prefix>/share/pantograph_control`` (a pip install), then the source tree; FileNotFoundError
    lists every place searched.
    """
    candidates: list[Path] = []
    env = os.environ.get("PANTOGRAPH_CONTROL_SHARE")
    if env:
        candidates.append(Path(env))
    try:  # a colcon/ament install; absent on a plain checkout
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            candidates.append(Path(get_package_share_directory(PACKAGE_NAME)))
        except (PackageNotFoundError, ValueError, LookupError, OSError):  # OSError: AMENT_PREFIX_PATH unset
            pass
    except ImportError:
        pass
    candidates.append(Path(sys.prefix) / "share" / PACKAGE_NAME)
    candidates.append(_source_tree_root())
    for base in candidates:
        path = base / relative
        if path.is_file():
            return path
    searched = ", ".join(str(c / relative) for c in candidates)
    raise FileNotFoundError(f"{relative} of {PACKAGE_NAME} not found; searched: {searched}")


#: The section of a parameter file that applies to every node.
ALL_NODES_SECTION = "/**"


def read_parameter_sections(path: str | os.PathLike | None = None) -> dict[str, dict]:
    """Each section of a ROS 2 parameter file: ``{node pattern: nested parameters}``, in file order.

    A dotted key (``controller.ffopid.Ki``) is split into its levels as rcl's parser does; a plain
    mapping without ``ros__parameters`` is the ``/**`` section. ConfigError if the file is not a
    YAML mapping of such sections or gives a parameter twice (dotted and nested, say).
    """
    path = Path(path) if path is not None else find_share_file(DEFAULT_CONFIG)
    try:
        with open(path, encoding="utf-8") as stream:
            document = yaml.safe_load(stream)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path} is not valid YAML: {exc}") from exc
    if not isinstance(document, dict):
        raise ConfigError(f"{path} must hold a mapping at the top level")
    if not any(isinstance(v, dict) and "ros__parameters" in v for v in document.values()):
        return {ALL_NODES_SECTION: _undotted(document, f"{path}")}
    sections: dict[str, dict] = {}
    for key, body in document.items():
        if not isinstance(body, dict) or not isinstance(body.get("ros__parameters", {}), dict):
            raise ConfigError(f"section '{key}' of {path} must be a mapping with a 'ros__parameters' mapping "
                              f"(node: {{ros__parameters: {{name: value}}}}), got {body!r}")
        sections[str(key)] = _undotted(body.get("ros__parameters") or {}, f"{path} [{key}]")
    return sections


def _undotted(mapping: Mapping, where: str) -> dict:
    """``mapping`` with every dotted key split into nested levels (``a.b: v`` is ``a: {b: v}``)."""
    result: dict = {}
    for key, value in mapping.items():
        parts = str(key).split(".") if isinstance(key, str) else [key]
        if any(part == "" for part in parts):
            raise ConfigError(f"parameter name {key!r} in {where} has an empty level; expected names like a.b.c")
        node, name = result, ".".join(map(str, parts))
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"{name!r} in {where}: {part!r} is a value, not a section")
            node = child
        value = _undotted(value, where) if isinstance(value, Mapping) else value
        leaf = parts[-1]
        if leaf in node and not (isinstance(node[leaf], dict) and isinstance(value, dict)):
            raise ConfigError(f"{name!r} in {where} is given twice (a dotted and a nested spelling?); "
                              "expected each parameter once")
        if leaf in node:
            _merge_disjoint(node[leaf], value, name, where)
        else:
            node[leaf] = value
    return result


def _merge_disjoint(target: dict, source: dict, name: str, where: str) -> None:
    for key, value in source.items():
        if key in target and not (isinstance(target[key], dict) and isinstance(value, dict)):
            raise ConfigError(f"'{name}.{key}' in {where} is given twice (a dotted and a nested spelling?); "
                              "expected each parameter once")
        if key in target:
            _merge_disjoint(target[key], value, f"{name}.{key}", where)
        else:
            target[key] = value


def section_applies(pattern: str, node_name: str) -> bool:
    """Whether section ``pattern`` of a parameter file applies to ``node_name``, as rcl matches them.

    ``node_name`` is a plain name (``controller_node``: any namespace) or a fully
    qualified one (``/pantograph/controller_node``). In ``pattern`` ``*`` stands
    for one name token and ``**`` for any number; a pattern without a leading
    ``/`` is absolute (``controller_node`` is ``/controller_node``).
    """
    tokens = [t for t in pattern.strip().split("/") if t]
    wanted = [t for t in node_name.split("/") if t]
    if not node_name.startswith("/"):  # namespace unknown: the last tokens decide
        if tokens == ["**"]:
            return True
        return bool(tokens) and tokens[-1] in (wanted[-1], "*", "**")
    regex = "".join("(?:/[^/]+)*" if t == "**" else "/[^/]+" if t == "*" else "/" + re.escape(t) for t in tokens)
    return re.fullmatch(regex, "/" + "/".join(wanted)) is not None


def read_parameter_file(path: str | os.PathLike | None = None, node_name: str | None = None) -> dict:
    """Read a ROS 2 parameter YAML file into one nested dict.

    Without ``node_name``, the ``/**`` (all nodes) section; with it, every
    section that applies to the node (:func:`section_applies`) merged in file
    order, as ``--params-file`` does. Dotted and nested keys are the same
    (:func:`read_parameter_sections`).
    """
    merged: dict = {}
    for key, params in read_parameter_sections(path).items():
        if key == ALL_NODES_SECTION or (node_name and section_applies(key, node_name)):
            _deep_merge(merged, params)
    return merged


def read_parameter_files(paths, node_name: str | None = None) -> dict:
    """Several parameter files layered in order, later ones winning key by key (as repeated ``--params-file``)."""
    merged: dict = {}
    for path in paths:
        _deep_merge(merged, read_parameter_file(path, node_name=node_name))
    return merged


def _deep_merge(target: dict, source: Mapping) -> None:
    for key, value in source.items():
        if isinstance(value, Mapping) and isinstance(target.get(key), dict):
            _deep_merge(target[key], value)
        else:
            target[key] = dict(value) if isinstance(value, Mapping) else value


def flatten_parameters(nested: Mapping, prefix: str = "") -> dict[str, Any]:
    """Flatten a nested mapping to dotted ROS parameter names (``a.b.c``)."""
    flat: dict[str, Any] = {}
    for key, value in nested.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten_parameters(value, prefix=name + "."))
        else:
            flat[name] = value
    return flat


def check_parameter_file(path: str | os.PathLike) -> None:
    """Validate every section of a parameter file as each node it applies to will read it.

    ``/**`` alone, each node's section merged over it; a key a node's section gives but the node
    does not declare is refused (ROS would drop it silently). Another package's node (the view, a
    bridge) is left to it, unless its name is a near miss of ours. ConfigError names the file, the
    section, the key and what was expected.
    """
    sections = read_parameter_sections(path)
    settings = Settings.from_document(sections.get(ALL_NODES_SECTION, {}),
                                      source=f"{path} (section '{ALL_NODES_SECTION}')")
    kinds = {spec.name: spec.info.kind for spec in parameter_specs(settings)}
    for key, params in sections.items():
        _check_ros_types(params, kinds, f"{path} (section '{key}')")
        if key == ALL_NODES_SECTION:
            continue
        nodes = [node for node in ALL_NODES if section_applies(key, node)]
        if not nodes:
            near = difflib.get_close_matches(key.rstrip("/").rsplit("/", 1)[-1], ALL_NODES, n=1, cutoff=0.8)
            if near:
                raise ConfigError(f"section '{key}' of {path} names no node of pantograph_control (did you mean "
                                  f"'/**/{near[0]}'?); expected '/**' or a section of one of {list(ALL_NODES)}")
            continue
        where = f"{path} (section '{key}', over '{ALL_NODES_SECTION}')"
        for node in nodes:
            settings = Settings.from_document(read_parameter_file(path, node_name=node), source=where)
        declared = {spec.name for spec in parameter_specs(settings) if set(spec.nodes) & set(nodes)}
        ours = {k: v for k, v in params.items() if k not in ROS_KEYS | TOOL_SECTIONS}
        stray = sorted(set(flatten_parameters(ours)) - declared)
        if stray:
            owners = {spec.name: "/".join(spec.nodes) for spec in parameter_specs(settings)}
            raise ConfigError(f"{where}: {', '.join(f'{n} (declared by {owners[n]})' for n in stray)} "
                              f"not declared by {' or '.join(nodes)}, which would ignore it; expected it under "
                              f"'{ALL_NODES_SECTION}' or the section of a node that declares it")


def _whole(value) -> bool:
    """Whether YAML (and so rcl) reads ``value`` as an integer."""
    return isinstance(value, int) and not isinstance(value, bool)


def _check_ros_types(params: Mapping, kinds: Mapping[str, str], where: str) -> None:
    """Refuse a whole number where a node declares a double (``payload_kg: 4``): rcl types it an
    integer and the node would refuse it at start-up."""
    for name, value in flatten_parameters({k: v for k, v in params.items() if k not in TOOL_SECTIONS}).items():
        kind = kinds.get(name)
        if (kind == "float" and _whole(value)) or (kind == "float_array" and isinstance(value, list)
                                                   and value and all(_whole(v) for v in value)):
            written = f"{float(value)!r}" if kind == "float" else str([float(v) for v in value])
            raise ConfigError(f"{name}: {value!r} in {where} is an integer to ROS, but {name} is a double; "
                              f"expected a number with a decimal point: {name}: {written}")
