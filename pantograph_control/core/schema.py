"""The declarative parameter schema: dataclass field metadata, in the style of generate_parameter_library.

A settings dataclass (a :class:`Section`) declares its keys with :func:`param`, its sub-sections with
:func:`section` and a registry's with :func:`entries`; validation, mapping in and out and the flat ROS
parameters (:func:`parameter_specs`: the nodes' declarations, the tables of ``docs/ros_interface.md``)
all come from that. Errors name the key, the value and what was expected.
"""

from __future__ import annotations

import importlib
import math
import operator
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field, fields, is_dataclass, replace
from functools import lru_cache, partial
from typing import Any, Callable, Iterator

import numpy as np

__all__ = ["ConfigError", "require_finite", "require_positive", "require_int", "finite_vector3",
           "finite_floats3", "PLANT_NODE", "CONTROLLER_NODE", "TRAJECTORY_NODE", "ALL_NODES", "ParamInfo",
           "Section", "param", "section", "entries", "check_fields", "init_with_entries",
           "mapping_to_dataclass", "dataclass_to_mapping", "resolve", "param_info", "section_items",
           "plain_value", "ParameterSpec", "parameter_specs"]

PLANT_NODE = "plant_node"
CONTROLLER_NODE = "controller_node"
TRAJECTORY_NODE = "trajectory_node"
#: The nodes, in the order of the generated documentation.
ALL_NODES = (PLANT_NODE, CONTROLLER_NODE, TRAJECTORY_NODE)

_PARAM = "pantograph.param"
_SECTION = "pantograph.section"
_ENTRIES = "pantograph.entries"
_KINDS = {bool: "bool", int: "int", float: "float", str: "str"}


class ConfigError(ValueError):
    """A configuration value is missing, malformed or out of range (the message names key, value, expected)."""


def require_finite(name: str, value: Any) -> float:
    """Return ``value`` as a float or raise ConfigError if it is not a finite number."""
    if isinstance(value, bool):
        raise ConfigError(f"{name} must be a number, got the boolean {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    return number


def require_positive(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float, or raise ConfigError unless it is > 0 (>= 0)."""
    number = require_finite(name, value)  # plain floats: the payload setter calls this on every tick
    if number < 0.0 or (number == 0.0 and not allow_zero):
        raise ConfigError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {number!r}")
    return number


def finite_vector3(value: Any, name: str) -> np.ndarray:
    """Return ``value`` as a float array of shape (3,), or raise ValueError (run-time inputs, not config)."""
    array = np.asarray(value, dtype=float)
    if array.shape != (3,) or not np.isfinite(array).all():
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return array


def finite_floats3(value: Any, name: str) -> tuple[float, float, float]:
    """:func:`finite_vector3` as three Python floats (the same IEEE results, faster on the controllers' tick)."""
    values = value.tolist() if isinstance(value, np.ndarray) else value
    try:
        x, y, z = values
        x, y, z = float(x), float(y), float(z)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}") from None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return x, y, z


def require_int(name: str, value: Any, minimum: int) -> int:
    """Return ``value`` as an int >= ``minimum``, or raise ConfigError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _number_text(value: float) -> str:
    return f"{value:g}"


_BOUNDS = (("gt", operator.gt, ">"), ("ge", operator.ge, ">="), ("lt", operator.lt, "<"), ("le", operator.le, "<="))


@dataclass(frozen=True)
class ParamInfo:
    """What the schema says about one key (see :func:`param`)."""

    kind: str  # 'bool', 'int', 'float', 'str' or 'float_array'
    description: str
    unit: str = ""
    length: int | None = None  # entries of a 'float_array'
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple | Callable[[], tuple] | None = None  # a callable: the names of a registry, read when used
    read_only: bool | None = None  # None: as the enclosing section
    nodes: tuple | None = None  # None: as the enclosing section
    constraints: str = ""  # cross-field rules, for the descriptor's additional_constraints

    @property
    def options(self) -> tuple | None:
        """The valid values of a string (a registry's names as they are now), or None."""
        return tuple(self.choices()) if callable(self.choices) else self.choices

    @property
    def low(self) -> float | None:
        """Lower end of the inclusive range a ROS descriptor can carry (None for non-numbers)."""
        return self.gt if self.gt is not None else self.ge

    @property
    def high(self) -> float | None:
        """Upper end of the inclusive range a ROS descriptor can carry."""
        return self.lt if self.lt is not None else self.le

    def bounds_text(self) -> str:
        """The bounds as a reader writes them, e.g. ``(0, 1e+08]`` (empty without bounds)."""
        if self.low is None and self.high is None:
            return ""
        low = "-inf" if self.low is None else _number_text(self.low)
        high = "inf" if self.high is None else _number_text(self.high)
        return f"{'(' if self.gt is not None else '['}{low}, {high}{')' if self.lt is not None else ']'}"

    # ------------------------------------------------------------- validation
    def check(self, name: str, value: Any) -> Any:
        """Return ``value`` normalised (floats, tuples), or raise ConfigError naming ``name``."""
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise ConfigError(f"{name} must be true or false, got {value!r}")
            return value
        if self.kind == "str":
            if not isinstance(value, str):
                raise ConfigError(f"{name} must be a string, got {value!r}")
            options = self.options
            if options is not None and value not in options:
                raise ConfigError(f"{name} must be one of {list(options)}, got {value!r}")
            return value
        if self.kind == "int":
            return self._check_int(name, value)
        if self.kind == "float":
            return self._check_bounds(name, require_finite(name, value))
        return self._check_array(name, value)

    def _check_int(self, name: str, value: Any) -> int:
        integral = (not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
                    and value == int(value)) or (hasattr(value, "dtype") and getattr(value.dtype, "kind", "") in "iu")
        low, high = self.low, self.high
        if not integral or (low is not None and value < low):
            bound = f" >= {_number_text(low)}" if low is not None else ""
            raise ConfigError(f"{name} must be an integer{bound}, got {value!r}")
        if high is not None and value > high:
            raise ConfigError(f"{name} must be an integer <= {_number_text(high)}, got {value!r}")
        return int(value)

    def _check_bounds(self, name: str, number: float) -> float:
        for bound, holds, text in _BOUNDS:
            limit = getattr(self, bound)
            if limit is not None and not holds(number, limit):
                raise ConfigError(f"{name} must be {text} {_number_text(limit)}, got {number!r}")
        return number

    def _check_array(self, name: str, value: Any) -> tuple:
        n = self.length
        axes = " (x, y, z)" if n == 3 else ""
        if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__"):
            raise ConfigError(f"{name} must be a list of {n} numbers{axes}, got {value!r}")
        if len(value) != n:
            raise ConfigError(f"{name} must have {n} entries{axes}, got {len(value)}: {list(value)!r}")
        labels = "xyz" if n == 3 else [str(i) for i in range(n)]
        return tuple(self._check_bounds(f"{name}[{label}]", require_finite(f"{name}[{label}]", v))
                     for label, v in zip(labels, value))


def param(default: Any = MISSING, *, kind: str | None = None, length: int | None = None,
          choices: tuple | Callable[[], tuple] | None = None, nodes: tuple | None = None, **details):
    """A dataclass field that is one parameter of the schema.

    The type is the default's (a tuple: an array of doubles; no default: give ``kind``, ``length``).
    In ``description`` ``{owner}`` / ``{OWNER}`` stand for the holding section's name. ``unit`` and the
    bounds ``ge``, ``gt``, ``le``, ``lt`` apply per entry. ``choices``: a string's valid values, or a
    function returning them (``CONTROLLERS.names``: an entry registered later is valid too).
    ``read_only`` and ``nodes`` default to the enclosing :func:`section`'s; ``constraints`` words the
    cross-field rules the dataclass checks. ``details``: the other :class:`ParamInfo` fields.
    """
    if kind is None:
        if isinstance(default, (tuple, list)):
            kind, length = "float_array", len(default)
        else:
            kind = _KINDS.get(type(default))
        if kind is None:
            raise TypeError(f"param(): give kind= for a default of type {type(default).__name__}")
    if isinstance(default, list):
        default = tuple(default)
    if choices is not None and not callable(choices):
        choices = tuple(choices)
    nodes = None if nodes is None else tuple(nodes)
    info = ParamInfo(kind, length=length, choices=choices, nodes=nodes, **details)
    return field(default=default, metadata={_PARAM: info})


@dataclass(frozen=True)
class SectionInfo:
    """What the schema says about a sub-section (see :func:`section`)."""

    read_only: bool | None = None
    nodes: tuple | None = None
    path: str | None = None  # "package.module:Class" of a class imported when first used


def section(default_factory, *, read_only: bool | None = None, nodes: tuple | None = None):
    """A dataclass field holding a sub-section; ``read_only`` and ``nodes`` apply to every key inside
    unless a key says otherwise. ``default_factory`` may be a path ``"package.module:Class"`` (a module
    that imports the declaring one), imported when first used."""
    path = default_factory if isinstance(default_factory, str) else None
    info = SectionInfo(read_only, None if nodes is None else tuple(nodes), path)
    factory = (lambda: resolve(path)()) if path else default_factory
    return field(default_factory=factory, metadata={_SECTION: info})


def resolve(path: str):
    """The object ``"package.module:name"`` names (importing the module)."""
    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


def entries(registry):
    """The ``sections`` field: one sub-section per entry of ``registry``, beside the section's other keys
    (``controller.ffopid.K``); a missing one is ``entry.default_settings()``, a given one a ``settings_class``."""
    return field(default_factory=dict, hash=False, metadata={_ENTRIES: registry})


@lru_cache(maxsize=None)
def _declared(cls) -> tuple:
    """``(name, kind, info)`` of each key field of ``cls`` (kind None: undeclared; a section's info is its
    factory, the entries' their registry), cached per class."""
    declared = []
    for f in (f for f in fields(cls) if f.compare):
        kind = next((k for k in (_PARAM, _SECTION, _ENTRIES) if k in f.metadata), None)
        info = f.metadata.get(kind)
        if kind == _SECTION:
            info = resolve(info.path) if info.path else f.default_factory
        declared.append((f.name, kind, info))
    return tuple(declared)


def check_fields(obj: Any, prefix: str = "") -> None:
    """Validate and normalise the declared fields of the frozen dataclass ``obj`` in place (``prefix``,
    ``controller.ffopid``, names errors); :func:`entries` are completed with the registry's defaults."""
    for key, kind, info in _declared(type(obj)):
        name = f"{prefix}.{key}" if prefix else key
        value = getattr(obj, key)
        if kind == _PARAM:
            object.__setattr__(obj, key, info.check(name, value))
        elif kind == _SECTION and not is_dataclass(value):
            raise ConfigError(f"section '{name}' must be a settings dataclass, got {type(value).__name__}")
        elif kind == _ENTRIES:
            object.__setattr__(obj, key, _complete(info, dict(value), prefix))


def _complete(registry, given: dict, prefix: str) -> dict:
    unknown = sorted(set(given) - set(registry))
    if unknown:
        raise ConfigError(f"unknown {registry.kind} section(s) {unknown}; registered: {list(registry)}")
    full = {}
    for name, entry in registry.items():
        value = given[name] if name in given else entry.default_settings()
        if not isinstance(value, entry.settings_class):
            raise ConfigError(f"{prefix}.{name} must be {entry.settings_class.__name__}, got {type(value).__name__}")
        full[name] = value
    return full


class Section:
    """Base of a settings dataclass: validation, mapping in and out, from its declared fields. ``key``: the dotted
    name in errors (a field where one class serves several sections); entries read as attributes too."""

    key = ""

    def __post_init__(self):
        check_fields(self, self.key)

    def __getattr__(self, name: str):
        entries = self.__dict__.get("sections")
        if name.startswith("__") or not isinstance(entries, dict) or name not in entries:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        return entries[name]

    @classmethod
    def from_mapping(cls, mapping: Mapping | None, key: str | None = None):
        """The section of a nested mapping (see :func:`mapping_to_dataclass`)."""
        return mapping_to_dataclass(cls, mapping, cls.key if key is None else key)

    def to_mapping(self) -> dict:
        """The nested mapping of this section (see :func:`dataclass_to_mapping`)."""
        return dataclass_to_mapping(self)


def init_with_entries(self, *args, **values) -> None:
    """``__init__`` of a section with :func:`entries`, which may be given by name too (``nric=gains``)."""
    own = [f for f in fields(self) if f.init]
    given = dict(zip((f.name for f in own), args))
    names = {f.name for f in own}
    given.update((k, v) for k, v in values.items() if k in names)
    given["sections"] = {**given.get("sections", {}), **{k: v for k, v in values.items() if k not in names}}
    for f in own:
        default = f.default_factory() if f.default is MISSING else f.default
        object.__setattr__(self, f.name, given.get(f.name, default))
    self.__post_init__()


def mapping_to_dataclass(cls, mapping: Mapping | None, key: str = "", build: Callable | None = None,
                         **bookkeeping):
    """Settings dataclass ``cls`` from a nested mapping, sub-sections and registry entries included.

    ``build(**values)`` makes the result (default ``cls``, whose defaults fill the missing keys); a sub-section
    is built over its ``section()`` default, a registry entry over its preset. ``bookkeeping``: fields that are
    not keys (``source``); a field ``key`` gets the section's name. ConfigError for a non-mapping, an
    undeclared key (naming the keys expected) or a value refused.
    """
    mapping = {} if mapping is None else mapping
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"section '{key}' must be a mapping, got {type(mapping).__name__}")
    declared = {name: (kind, info) for name, kind, info in _declared(cls)}
    registry = next((info for kind, info in declared.values() if kind == _ENTRIES), ())
    known = [name for name, (kind, _) in declared.items() if kind != _ENTRIES] + list(registry)
    unknown = sorted(str(k) for k in mapping if k not in known)
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in section '{key}'; expected some of {known}")
    values, named = dict(bookkeeping), {}
    for name, value in mapping.items():
        kind, info = declared.get(name, (_ENTRIES, None))
        if kind == _SECTION:  # a class, or a factory of a preset (nominal.table1) the values replace
            sub, make = (info, info) if isinstance(info, type) else (type(preset := info()), partial(replace, preset))
        elif kind == _ENTRIES:
            sub, make = registry.entry(name).settings_class, registry.entry(name).default_settings
        else:
            values[name] = value
            continue
        built = mapping_to_dataclass(sub, value, f"{key}.{name}" if key else name, make)
        (values if kind == _SECTION else named)[name] = built
    if named:
        values["sections"] = named
    if any(f.name == "key" and f.init for f in fields(cls)):
        values["key"] = key
    return (build or cls)(**values)


def dataclass_to_mapping(obj: Any) -> dict:
    """The nested mapping of a settings dataclass (arrays as lists), inverse of :func:`mapping_to_dataclass`."""
    return {key: dataclass_to_mapping(value) if is_dataclass(value) else plain_value(value)
            for key, value, _ in section_items(obj)}


def plain_value(value: Any) -> Any:
    """``value`` with tuples (arrays) as lists, as YAML and ROS parameters hold them."""
    return [plain_value(v) for v in value] if isinstance(value, (tuple, list)) else value


def param_info(cls, name: str) -> ParamInfo:
    """The :func:`param` declaration of key ``name`` of the settings class ``cls``."""
    return cls.__dataclass_fields__[name].metadata[_PARAM]


def section_items(obj: Any) -> Iterator[tuple[str, Any, "ParamInfo | SectionInfo"]]:
    """``(key, value, declaration)`` of a settings dataclass in declaration order, entries inline (a sub-section
    or entry without its own :func:`section` inherits; ``compare=False`` fields are bookkeeping, not keys)."""
    for f in fields(obj):
        if f.compare:
            value = getattr(obj, f.name)
            if _ENTRIES in f.metadata:
                yield from ((name, entry, SectionInfo()) for name, entry in value.items())
            else:
                yield f.name, value, f.metadata.get(_PARAM) or f.metadata.get(_SECTION) or SectionInfo()


@dataclass(frozen=True)
class ParameterSpec:
    """One flat parameter of a document: dotted ``name`` (``controller.ffopid.K``), ``default`` (arrays
    as lists), the schema's ``info``, the ``description`` ``ros2 param describe`` shows (owner, unit and
    choices filled in), ``read_only`` and the ``nodes`` that declare it."""

    name: str
    default: Any
    info: ParamInfo
    description: str
    read_only: bool
    nodes: tuple

    @property
    def range(self) -> tuple | None:
        """``(low, high)`` of a number or of each entry of an array (None for other types)."""
        return (self.info.low, self.info.high) if self.info.kind in ("int", "float", "float_array") else None

    def constraints_text(self) -> str:
        """Bounds and cross-field rules in words (the descriptor's ``additional_constraints``)."""
        bounds = self.info.bounds_text()
        parts = [("each entry in " if self.info.kind == "float_array" else "in ") + bounds] if bounds else []
        return "; ".join(parts + ([self.info.constraints] if self.info.constraints else []))


def _description(info: ParamInfo, owner: str) -> str:
    text = info.description.replace("{owner}", owner).replace("{OWNER}", owner.upper())
    if info.unit:
        text = f"{text.rstrip('.')} [{info.unit}]."
    if info.options:
        text += f" One of: {', '.join(info.options)}."
    return text


def parameter_specs(document: Any, prefix: str = "", *, read_only: bool = False,
                    nodes: tuple = ALL_NODES) -> Iterator[ParameterSpec]:
    """Every flat parameter of a validated settings object (its values as defaults), in field order."""
    owner = prefix.rsplit(".", 1)[-1]
    for key, value, info in section_items(document):
        name = f"{prefix}.{key}" if prefix else key
        own_read_only = read_only if info.read_only is None else info.read_only
        own_nodes = nodes if info.nodes is None else info.nodes
        if isinstance(info, ParamInfo):
            yield ParameterSpec(name, plain_value(value), info, _description(info, owner), own_read_only, own_nodes)
        elif is_dataclass(value):
            yield from parameter_specs(value, name, read_only=own_read_only, nodes=own_nodes)
        else:
            raise TypeError(f"{name} = {value!r} has no schema: declare it with param(...) "
                            "(type, unit, description, bounds) in its settings class")
