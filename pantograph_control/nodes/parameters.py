"""The nodes' parameters from the schema: declaration, descriptors, validate and commit (docs/ros_interface.md,
"Parameters"). A change is checked as the node's complete new configuration, so one atomic set is checked as a
whole (Choi's condition sees ``Kp`` and ``Ki`` together); a refusal leaves the loop untouched.
"""

from __future__ import annotations

import array
import copy
from typing import Any, Callable, Iterable, Mapping

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rcl_interfaces.srv import SetParameters
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter, parameter_value_to_python

from pantograph_control.core.schema import ALL_NODES, ConfigError, ParameterSpec, parameter_specs
from pantograph_control.core.settings import ROS_KEYS, TOOL_SECTIONS, Settings
from pantograph_control.core.parameter_file import nest, read_parameter_file

__all__ = ["schema_for", "descriptor", "load_defaults", "nest", "unknown_overrides", "ParameterManager"]


def load_defaults(path=None) -> dict:
    """The nested YAML document used as the defaults of every node (None: the package's)."""
    return read_parameter_file(path)


def schema_for(node_kind: str, defaults: Mapping | None = None) -> list[ParameterSpec]:
    """The parameters node ``node_kind`` declares, their defaults those of the nested document ``defaults``
    (validated; None: the package's ``config/pantograph.yaml``)."""
    if node_kind not in ALL_NODES:
        raise ValueError(f"unknown node {node_kind!r}; expected one of {list(ALL_NODES)}")
    settings = Settings.from_document(load_defaults() if defaults is None else defaults)
    return [spec for spec in parameter_specs(settings) if node_kind in spec.nodes]


def unknown_overrides(node_name: str, overrides: Iterable[str], declared: Iterable[str]) -> None:
    """ConfigError for the overrides (file, ``-p``, ``parameter_overrides=``) no node of the package declares
    (rclpy would drop a typo silently); ``declared``, another node's, ROS's and a tool section's pass."""
    import difflib

    declared = set(declared)
    known = declared | {spec.name for spec in parameter_specs(Settings())}  # every node's, registered entries too
    unknown = sorted(name for name in overrides
                     if name not in known and name.split(".", 1)[0] not in ROS_KEYS | TOOL_SECTIONS)
    if not unknown:
        return
    near = {name: difflib.get_close_matches(name, sorted(known), n=1, cutoff=0.6) for name in unknown}
    hints = [f"{match[0]!r}" + (f" (for {name!r})" if len(unknown) > 1 else "")
             for name, match in near.items() if match]
    sections = sorted({name.split(".", 1)[0] for name in declared} - ROS_KEYS)
    raise ConfigError(f"unknown parameter(s) {unknown} for {node_name}; expected some of its parameters under "
                      f"{sections} (docs/ros_interface.md, 'Parameters', lists them)"
                      + (f", did you mean {', '.join(hints)}?" if hints else ""))


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """The ``ParameterDescriptor`` of one parameter (range per entry for an array)."""
    result = ParameterDescriptor(name=spec.name, description=spec.description,
                                 additional_constraints=spec.constraints_text(), read_only=spec.read_only)
    if spec.range is not None:
        low, high = spec.range
        if spec.info.kind == "int":
            result.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
        else:
            result.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    return result


def answered_values(names: Iterable[str], answer) -> dict:
    """A ``GetParameters`` answer as ``{name: native value}``, the names the node does not have left out."""
    return {name: parameter_value_to_python(value) for name, value in zip(names, answer.values)
            if value.type != ParameterType.PARAMETER_NOT_SET}


def parameter_value(parameter: Parameter) -> Any:
    """The Python value of an rclpy ``Parameter`` (arrays as lists)."""
    value = parameter.value
    if isinstance(value, (array.array, tuple)):
        return list(value)
    return value.tolist() if hasattr(value, "tolist") else value


class ParameterManager:
    """Declares a node's parameters (``specs`` of :func:`schema_for`) and runs its validate/commit cycle: the
    complete configuration is validated once into ``Settings``, ``build(settings) -> snapshot`` adds the cross-field
    rules (None: the snapshot is the settings), ``commit(snapshot, changed_names)`` swaps it in. ``settings``: the
    start-up values (the read-only keys); ``snapshot``: the start-up configuration."""

    def __init__(self, node, specs: Iterable[ParameterSpec], build: Callable[[Settings], Any] | None,
                 commit: Callable[[Any, list[str]], None] | None):
        self._node = node
        self._specs = {spec.name: spec for spec in specs}
        self._build = build or (lambda settings: settings)
        self._source = f"{node.get_name()} parameters"
        self._commit = commit
        self._pending: Any = None
        node.declare_parameters("", [(spec.name, spec.default, descriptor(spec)) for spec in self._specs.values()])
        # rclpy (Jazzy) has no public accessor for the overrides it kept: its Node's own dict.
        overrides = list(getattr(node, "_parameter_overrides", {}))
        if overrides:
            unknown_overrides(node.get_name(), overrides, [*self._specs, *filter(node.has_parameter, overrides)])
        # Before the callbacks exist: a bad --params-file fails the start-up.
        self.settings = Settings.from_document(self.document(), source=self._source)
        self.snapshot = self._build(self.settings)
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._commit_pending)
        for service in getattr(node, "services", ()):  # a node started without parameter services has none
            if service.srv_type is SetParameters:
                service.callback = self._set_parameters_in_any_order

    def values(self) -> dict[str, Any]:
        """Current values of the owned parameters, by dotted name."""
        return {name: parameter_value(self._node.get_parameter(name)) for name in self._specs}

    def document(self, changes: Mapping[str, Any] | None = None) -> dict:
        """Nested document of the current values, with ``changes`` applied."""
        return nest(copy.deepcopy({**self.values(), **(changes or {})}))

    def build(self, changes: Mapping[str, Any] | None = None) -> Any:
        """The configuration of the current values with ``changes``: every value validated once by the schema,
        then the build's cross-field rules (ConfigError, ValueError)."""
        return self._build(Settings.from_document(self.document(changes), source=self._source))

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
            candidate = self.build(changes)
        except (ConfigError, ValueError, TypeError) as exc:
            reason = str(exc) or type(exc).__name__
            self._node.get_logger().warning(f"refused parameter change {sorted(changes)}: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        self._pending = (candidate, sorted(changes))
        return SetParametersResult(successful=True)

    def _set_parameters_in_any_order(self, request, response):
        """The ``set_parameters`` service: one by one (as rclpy), a refused one tried again once another
        succeeded, so a file's order (Ki before Kp) does not matter; every intermediate configuration is valid."""
        parameters = [Parameter.from_parameter_msg(message) for message in request.parameters]
        results: list[SetParametersResult] = [SetParametersResult(successful=False)] * len(parameters)
        pending = list(range(len(parameters)))
        while pending:
            refused = []
            for i in pending:
                try:
                    results[i] = self._node.set_parameters_atomically([parameters[i]])
                except ParameterNotDeclaredException as exc:
                    results[i] = SetParametersResult(successful=False, reason=str(exc))
                if not results[i].successful:
                    refused.append(i)
            if len(refused) == len(pending):
                break
            pending = refused
        response.results = results
        return response

    def _commit_pending(self, parameters: list[Parameter]) -> None:
        pending, self._pending = self._pending, None
        if pending is not None:
            candidate, names = pending
            self._commit(candidate, names)
