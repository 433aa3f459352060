"""One parameter schema for the three nodes: declaration, descriptors, validation.

Where the parameters come from
------------------------------
The names, types and defaults are those of ``config/pantograph.yaml`` (the one
source of truth), flattened to dotted names (``controller.ffopid.K``); a
section the file does not (yet) hold is filled from the defaults of the core
dataclass that owns it. A few node-level parameters (clock mode, timeouts,
trajectory choice) are declared in :data:`NODE_PARAMETERS`. Every parameter
gets a :class:`~rcl_interfaces.msg.ParameterDescriptor` with a description
carrying its unit, a range where one applies, and ``read_only=True`` where a
change at run time makes no sense (geometry, masses, rates, clock mode).

Validate, then commit
---------------------
:class:`ParameterManager` follows the pattern of ``demo_nodes_py``: the
on-set callback builds the *complete* new node configuration from the current
values plus the requested changes with the node's ``build`` function, which
runs the core's own validation (``ConfigError`` with a reason). A failure is
answered with ``SetParametersResult(successful=False, reason=...)`` and the
running loop is left untouched. On success the candidate is kept, and the
post-set callback (called only once the values are stored) hands it to the
node's ``commit`` function, which swaps it in with one reference assignment,
so a 1 kHz loop that reads ``self.snapshot`` once per tick always sees a
consistent configuration. Parameters the node does not own (``use_sim_time``
and friends) pass through unchanged.
"""

from __future__ import annotations

import array
import copy
import fnmatch
import math
from dataclasses import dataclass, fields, is_dataclass
from typing import Any, Callable, Iterable, Mapping

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.parameter import Parameter

from pantograph_control.core.config import (
    ConfigError,
    find_share_file,
    flatten_parameters,
    read_parameter_file,
)

__all__ = [
    "ParameterSpec",
    "NODE_PARAMETERS",
    "NODE_SECTIONS",
    "schema_for",
    "nest",
    "ParameterManager",
]


@dataclass(frozen=True)
class ParameterSpec:
    """Declaration of one ROS parameter.

    Attributes
    ----------
    name : str
        Dotted parameter name.
    default : Any
        Default value (its Python type fixes the ROS type).
    description : str
        What it is, with its unit.
    read_only : bool
        Refuse changes after declaration.
    range : tuple or None
        ``(low, high)`` inclusive, for a scalar double or integer.
    """

    name: str
    default: Any
    description: str
    read_only: bool = False
    range: tuple | None = None

    def descriptor(self) -> ParameterDescriptor:
        """The ``ParameterDescriptor`` of this parameter."""
        descriptor = ParameterDescriptor(
            name=self.name, description=self.description, read_only=self.read_only
        )
        if self.range is not None:
            low, high = self.range
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
            elif isinstance(self.default, float):
                descriptor.floating_point_range = [
                    FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
                ]
        return descriptor


# --------------------------------------------------------------- node-level
#: Parameters that are not in the YAML sections, per node.
NODE_PARAMETERS: dict[str, list[ParameterSpec]] = {
    "common": [
        ParameterSpec(
            "clock_mode", "realtime",
            "'realtime': wall-clock timers at the control rate; 'lockstep': the plant publishes "
            "/clock and advances one control period per received command (deterministic, may run "
            "faster than real time). Same value on all three nodes.",
            read_only=True,
        ),
        ParameterSpec(
            "diagnostics_period_s", 1.0, "Period of the /diagnostics status [s].",
            read_only=True, range=(0.1, 60.0),
        ),
    ],
    "plant_node": [
        ParameterSpec(
            "command_timeout_s", 0.05,
            "Real time only: a force command older than this [s] (or none at all) engages the "
            "holding brake (sliders held where they are) until commands resume.",
            range=(0.001, 10.0),
        ),
        ParameterSpec(
            "initial_position_m", [0.0, 0.0, 0.0],
            "Initial slider positions (xa, ya, za) [m]; all zeros means: the start point of "
            "trajectory 'trajectory.name' (as the in-process loop does).",
            read_only=True,
        ),
        ParameterSpec(
            "trajectory.name", "sine_20",
            "Trajectory whose start point is the initial configuration when "
            "initial_position_m is all zeros.",
            read_only=True,
        ),
        ParameterSpec(
            "lockstep_resend_s", 0.2,
            "Lockstep only: wall time [s] after which the current state is published again if no "
            "command for it arrived (covers start-up discovery; the controller answers a repeated "
            "state with its cached command, so the run stays deterministic).",
            read_only=True, range=(0.01, 10.0),
        ),
        ParameterSpec(
            "visualization.rate_hz", 30.0,
            "Rate of the live view [Hz] on 'markers' (visualization_msgs/MarkerArray in frame world: links, "
            "sliders, E and the last 2 s of the desired and actual E paths), on stamp time (simulated time "
            "in lockstep); 0 disables it.",
            read_only=True, range=(0.0, 1000.0),
        ),
    ],
    "controller_node": [
        ParameterSpec(
            "state_timeout_s", 0.05,
            "Real time only: joint states older than this [s] stop the commanding (no force is "
            "published, integrators are frozen) until fresh states arrive.",
            range=(0.001, 10.0),
        ),
        ParameterSpec(
            "realtime.trigger", "state",
            "Real time only: 'state' answers each joint state at its arrival (setpoint of the state's "
            "time; a watchdog timer checks for stale states); 'timer' computes on a wall-clock timer at "
            "the control rate from the newest state (setpoint of the tick's time).",
            read_only=True,
        ),
        ParameterSpec(
            "realtime.watchdog_period_s", 0.005,
            "Real time, trigger 'state': period of the stale-state watchdog [s].",
            read_only=True, range=(0.0005, 1.0),
        ),
        ParameterSpec(
            "monitor_decimation", 1,
            "Publish desired_end_effector, actual_end_effector and tracking_error with every N-th "
            "command only [-] (1: every command; lockstep runs use 1 so that runs compare sample by sample).",
            read_only=True, range=(1, 1000),
        ),
        ParameterSpec(
            "realtime.design_delay_periods", 1,
            "Real time: the loop delay [control periods] the gains were designed for "
            "(python -m pantograph_control.tools.tuning --loop-delay-periods d); diagnostics report the "
            "loop as degraded when the median state-to-command latency exceeds max(d - 1, 1) periods.",
            read_only=True, range=(1, 1000),
        ),
    ],
    "trajectory_node": [
        ParameterSpec(
            "trajectory.name", "sine_20",
            "Trajectory to stream: quintic, sine_2, sine_6, sine_20 or pick_and_place "
            "(its shape, duration and repetitions are in trajectories.<name>). Fixed at start-up: "
            "a new trajectory needs a restart of the trajectory node.",
            read_only=True,
        ),
        ParameterSpec(
            "trajectory.window_s", 0.2,
            "Look-ahead of each published setpoint window [s]; points are on the control grid.",
            range=(0.01, 10.0),
        ),
        ParameterSpec(
            "trajectory.publish_hz", 20.0,
            "Real time: rate at which windows are published [Hz]. Lockstep: a window is published "
            "whenever /clock passes the middle of the previous one.",
            read_only=True, range=(1.0, 1000.0),
        ),
        ParameterSpec(
            "trajectory.start_delay_s", 1.0,
            "Real time only: the trajectory's t = 0 is this long [s] after the first subscriber "
            "(the controller) is matched, on the ROS clock (lockstep: t = 0 is simulated time 0).",
            read_only=True, range=(0.0, 3600.0),
        ),
    ],
}

#: YAML sections each node declares.
NODE_SECTIONS: dict[str, tuple[str, ...]] = {
    "plant_node": ("geometry", "payload_kg", "rates", "mechanism", "plant", "trajectories"),
    "controller_node": ("geometry", "nominal", "payload_kg", "rates", "actuators", "controller",
                        "estimator"),
    "trajectory_node": ("geometry", "rates", "trajectories"),
}

#: Patterns of YAML parameters that are fixed once the node runs.
READ_ONLY_PATTERNS = (
    "geometry.*", "nominal.*", "rates.*", "mechanism.*", "actuators.*", "estimator.*",
    "plant.*",
    # A new shape mid-stream would make the setpoints jump: trajectories are fixed at start-up.
    "trajectories.*",
)

#: Descriptions of known names; first match wins (fnmatch patterns).
DESCRIPTIONS: tuple[tuple[str, str], ...] = (
    ("geometry.a_m", "Short link length a = AC = BC = DF [m]."),
    ("geometry.b_m", "Long link length b = CD = BF = FE [m]."),
    ("geometry.max_reach_ratio", "Workspace limit |AB| <= ratio * 2a [-], margin from the stretched singularity."),
    ("geometry.min_plane_radius_m", "Workspace limit sqrt(xa^2 + za^2) >= this [m] (phi undefined at 0)."),
    ("nominal.mass_source", "Nominal masses: 'table1' (paper Table 1) or 'mechanism' (lumped from the links)."),
    ("nominal.table1.*", "Lumped mass of the nominal plant [kg] (paper Table 1)."),
    ("payload_kg", "Payload at the end-effector [kg], 0..4. Plant node: the real payload (settable at run "
                   "time); controller node: the payload assumed by the nominal model."),
    ("rates.control_hz", "Control rate [Hz]: controller tick and plant step in both clock modes."),
    ("rates.physics_hz", "Physics rate of the PyBullet plant [Hz], an integer multiple of the control rate."),
    ("actuators.force_limit_N", "Per-slider force saturation |f_i| <= limit [N] (x, y, z)."),
    ("controller.type", "Active controller: ffopid, ipid or nric. A change hands over bumplessly "
                        "(integrators reset, no force jump)."),
    ("controller.*.K", "IPID gain K per axis (x, y, z) [N s/m], > 0."),
    ("controller.*.Kp", "IPID gain Kp per axis (x, y, z) [1/s], > 0, Kp^2 > 2 Ki."),
    ("controller.*.Ki", "IPID gain Ki per axis (x, y, z) [1/s^2], > 0, Ki < Kp^2 / 2."),
    ("controller.*.gamma", "L2 gain gamma [sqrt(m/(N s))], > 0; effective Kd = K + 1/gamma^2."),
    ("controller.*.integral_limit_N", "Clamp of the integral action per axis [N], >= 0 (0: no integral)."),
    ("controller.nric.k1", "NRIC internal loop velocity gain per axis [1/s], > 0."),
    ("controller.nric.k2", "NRIC internal loop position gain per axis [1/s^2], > 0."),
    ("trajectories.start_time_s", "Global trajectory time at which the motion begins [s]; start point held before."),
    ("trajectories.*.repetitions", "Number of strokes (back and forth) [-]."),
)

_UNIT_SUFFIXES = (
    ("_rad_s", "rad/s"), ("_m_s2", "m/s^2"), ("_m_s", "m/s"), ("_m2", "m^2"), ("_hz", "Hz"),
    ("_kg", "kg"), ("_N", "N"), ("_s", "s"), ("_m", "m"), ("_ratio", "-"), ("_ratios", "-"),
)

#: Ranges of YAML scalars (inclusive), by name.
RANGES = {"payload_kg": (0.0, 4.0)}


def _describe(name: str) -> str:
    for pattern, text in DESCRIPTIONS:
        if fnmatch.fnmatchcase(name, pattern):
            return text
    leaf = name.rsplit(".", 1)[-1]
    for suffix, unit in _UNIT_SUFFIXES:
        if leaf.endswith(suffix):
            return f"{name} [{unit}] (see config/pantograph.yaml and the owning core dataclass)."
    return f"{name} (see config/pantograph.yaml and the owning core dataclass)."


def _plain(value: Any) -> Any:
    """YAML/dataclass value -> a value rclpy can type (tuples become lists)."""
    if isinstance(value, (tuple, list, array.array)):
        return [_plain(v) for v in value]
    return value


def _dataclass_mapping(obj: Any) -> Any:
    """Nested YAML-like mapping of a settings dataclass (skipping ``key`` fields)."""
    if hasattr(obj, "to_mapping"):
        return obj.to_mapping()
    if is_dataclass(obj):
        return {f.name: _dataclass_mapping(getattr(obj, f.name)) for f in fields(obj) if f.repr and f.name != "key"}
    return _plain(obj)


def _section_defaults(section: str) -> Mapping | None:
    """Defaults of a section the YAML does not hold, from the owning dataclass."""
    try:
        if section == "controller":
            from pantograph_control.core.controllers.gains import ControllerSettings

            return ControllerSettings().to_mapping()
        if section == "trajectories":
            from pantograph_control.core.trajectories import TrajectorySettings

            return _dataclass_mapping(TrajectorySettings())
        if section == "estimator":
            from pantograph_control.core.estimation import EstimatorSettings

            return _dataclass_mapping(EstimatorSettings())
        if section == "plant":
            from pantograph_control.core.mechanism import PlantSettings

            return _dataclass_mapping(PlantSettings())
    except (ImportError, TypeError):
        return None
    return None


def load_defaults(path=None) -> dict:
    """The nested YAML document used as the defaults of every node."""
    return read_parameter_file(path if path is not None else find_share_file("config/pantograph.yaml"))


def schema_for(node_kind: str, defaults: Mapping | None = None) -> list[ParameterSpec]:
    """Every :class:`ParameterSpec` of one node.

    Parameters
    ----------
    node_kind : str
        ``"plant_node"``, ``"controller_node"`` or ``"trajectory_node"``.
    defaults : mapping, optional
        Nested YAML document (default: the package's ``config/pantograph.yaml``).
    """
    document = load_defaults() if defaults is None else defaults
    flat: dict[str, Any] = {}
    for section in NODE_SECTIONS[node_kind]:
        value = document.get(section)
        if value is None:
            value = _section_defaults(section)
            if value is None:
                continue
        if isinstance(value, Mapping):
            flat.update(flatten_parameters({section: value}))
        else:
            flat[section] = value
    specs = [spec for spec in NODE_PARAMETERS["common"]]
    own = {spec.name for spec in NODE_PARAMETERS[node_kind]}
    specs += NODE_PARAMETERS[node_kind]
    for name, value in flat.items():
        if name in own:
            continue
        value = _plain(value)
        if isinstance(value, list) and not value:
            continue  # an empty list has no ROS type; the dataclass default applies
        specs.append(
            ParameterSpec(
                name=name,
                default=value,
                description=_describe(name),
                read_only=any(fnmatch.fnmatchcase(name, p) for p in READ_ONLY_PATTERNS),
                range=RANGES.get(name),
            )
        )
    return specs


def nest(flat: Mapping[str, Any]) -> dict:
    """Dotted names -> nested mapping (inverse of ``flatten_parameters``)."""
    nested: dict = {}
    for name, value in flat.items():
        parts = name.split(".")
        node = nested
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return nested


def parameter_value(parameter: Parameter) -> Any:
    """The Python value of an rclpy ``Parameter`` (arrays as lists)."""
    value = parameter.value
    if isinstance(value, (array.array, tuple)):
        return list(value)
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


def _check_finite(name: str, value: Any) -> None:
    values = value if isinstance(value, list) else [value]
    for v in values:
        if isinstance(v, float) and not math.isfinite(v):
            raise ConfigError(f"{name} must be finite, got {value!r}")


class ParameterManager:
    """Declares a node's parameters and runs its validate/commit cycle.

    Parameters
    ----------
    node : rclpy.node.Node
        The node to declare on.
    specs : iterable of ParameterSpec
        From :func:`schema_for`.
    build : callable
        ``build(document: dict) -> snapshot`` builds the node's complete
        configuration from the nested parameter document, running the core
        validation; raises ``ConfigError``/``ValueError`` with a reason.
    commit : callable
        ``commit(snapshot, changed_names)`` swaps a validated snapshot in.

    Attributes
    ----------
    snapshot : Any
        The configuration built at start-up (the node owns it afterwards).
    """

    def __init__(
        self,
        node,
        specs: Iterable[ParameterSpec],
        build: Callable[[dict], Any],
        commit: Callable[[Any, list[str]], None],
    ):
        self._node = node
        self._specs = {spec.name: spec for spec in specs}
        self._build = build
        self._commit = commit
        self._pending: Any = None
        node.declare_parameters(
            "", [(spec.name, spec.default, spec.descriptor()) for spec in self._specs.values()]
        )
        # Built once before the callbacks exist: a bad --params-file fails the start-up.
        self.snapshot = build(self.document())
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._commit_pending)

    @property
    def names(self) -> list[str]:
        """Names of the parameters this manager owns."""
        return list(self._specs)

    def values(self) -> dict[str, Any]:
        """Current values of the owned parameters, by dotted name."""
        return {
            name: parameter_value(self._node.get_parameter(name)) for name in self._specs
        }

    def document(self, changes: Mapping[str, Any] | None = None) -> dict:
        """Nested document of the current values, with ``changes`` applied."""
        flat = self.values()
        if changes:
            flat.update(changes)
        return nest(copy.deepcopy(flat))

    # -- callbacks
    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        changes = {}
        for parameter in parameters:
            if parameter.name not in self._specs:
                continue  # not ours (use_sim_time, ...): pass through
            if parameter.type_ == Parameter.Type.NOT_SET:
                return SetParametersResult(successful=False, reason=f"{parameter.name} cannot be undeclared")
            changes[parameter.name] = parameter_value(parameter)
        if not changes:
            self._pending = None
            return SetParametersResult(successful=True)
        try:
            for name, value in changes.items():
                _check_finite(name, value)
            candidate = self._build(self.document(changes))
        except (ConfigError, ValueError, TypeError) as exc:
            reason = str(exc) or type(exc).__name__
            self._node.get_logger().warning(f"refused parameter change {sorted(changes)}: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        self._pending = (candidate, sorted(changes))
        return SetParametersResult(successful=True)

    def _commit_pending(self, parameters: list[Parameter]) -> None:
        pending, self._pending = self._pending, None
        if pending is not None:
            candidate, names = pending
            self._commit(candidate, names)


def markdown_table(node_kind: str, defaults: Mapping | None = None) -> str:
    """The parameters of one node as a Markdown table (for docs/ros_interface.md)."""
    lines = ["| parameter | default | settable | range | description |", "|---|---|---|---|---|"]
    for spec in schema_for(node_kind, defaults):
        default = spec.default
        text = f"`{default!r}`" if not isinstance(default, list) else f"`{default}`"
        rng = "" if spec.range is None else f"[{spec.range[0]}, {spec.range[1]}]"
        description = spec.description.replace("|", "\\|")
        lines.append(f"| `{spec.name}` | {text} | {'no' if spec.read_only else 'yes'} | {rng} | {description} |")
    return "\n".join(lines)


if __name__ == "__main__":  # python -m pantograph_control.nodes.parameters > tables.md
    for kind in NODE_SECTIONS:
        print(f"### {kind}\n\n{markdown_table(kind)}\n")
