"""One declarative parameter schema: dataclass field metadata, in the style of generate_parameter_library.

Every section dataclass of the configuration declares its keys with :func:`param`
(type from the default, unit, description, bounds, choices, read-only flag) and
its sub-sections with :func:`section`. From that one declaration come

- the validation of every value (:func:`check_fields`, called by each dataclass's
  ``__post_init__`` before its cross-field rules), with errors naming the key, the
  value and what was expected;
- the list of flat parameters of a whole document (:func:`parameter_specs`), from
  which the ROS shell makes its declarations and descriptors
  (``pantograph_control.nodes.parameters``) and the tools the parameter tables of
  ``docs/ros_interface.md`` (``python -m pantograph_control.tools.gen_docs``).

The walk is generic: a new controller or trajectory whose settings dataclass uses
:func:`param` joins the schema through the section that holds it, with no table to edit.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from functools import lru_cache
from typing import Any, Callable, Iterator, Mapping

__all__ = [
    "ConfigError",
    "require_finite",
    "PLANT_NODE",
    "CONTROLLER_NODE",
    "TRAJECTORY_NODE",
    "ALL_NODES",
    "ParamInfo",
    "ParameterSpec",
    "param",
    "section",
    "check_fields",
    "schema_info",
    "parameter_specs",
]

PLANT_NODE = "plant_node"
CONTROLLER_NODE = "controller_node"
TRAJECTORY_NODE = "trajectory_node"
#: The nodes, in the order of the generated documentation.
ALL_NODES = (PLANT_NODE, CONTROLLER_NODE, TRAJECTORY_NODE)

_PARAM = "pantograph.param"
_SECTION = "pantograph.section"
_KINDS = {bool: "bool", int: "int", float: "float", str: "str"}


class ConfigError(ValueError):
    """A configuration value is missing, malformed or out of range.

    The message names the offending key, what was found and what was expected.
    """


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


def _number_text(value: float) -> str:
    return f"{value:g}"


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
        integral = (
            not isinstance(value, bool)
            and isinstance(value, (int, float))
            and math.isfinite(value)
            and value == int(value)
        ) or (hasattr(value, "dtype") and getattr(value.dtype, "kind", "") in "iu")
        low, high = self.low, self.high
        if not integral or (low is not None and value < low):
            bound = f" >= {_number_text(low)}" if low is not None else ""
            raise ConfigError(f"{name} must be an integer{bound}, got {value!r}")
        if high is not None and value > high:
            raise ConfigError(f"{name} must be an integer <= {_number_text(high)}, got {value!r}")
        return int(value)

    def _check_bounds(self, name: str, number: float) -> float:
        if self.gt is not None and not number > self.gt:
            raise ConfigError(f"{name} must be > {_number_text(self.gt)}, got {number!r}")
        if self.ge is not None and not number >= self.ge:
            raise ConfigError(f"{name} must be >= {_number_text(self.ge)}, got {number!r}")
        if self.lt is not None and not number < self.lt:
            raise ConfigError(f"{name} must be < {_number_text(self.lt)}, got {number!r}")
        if self.le is not None and not number <= self.le:
            raise ConfigError(f"{name} must be <= {_number_text(self.le)}, got {number!r}")
        return number

    def _check_array(self, name: str, value: Any) -> tuple:
        n = self.length
        axes = " (x, y, z)" if n == 3 else ""
        if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__"):
            raise ConfigError(f"{name} must be a list of {n} numbers{axes}, got {value!r}")
        if len(value) != n:
            raise ConfigError(f"{name} must have {n} entries{axes}, got {len(value)}: {list(value)!r}")
        labels = "xyz" if n == 3 else [str(i) for i in range(n)]
        checked = []
        for label, v in zip(labels, value):
            entry = f"{name}[{label}]"
            checked.append(self._check_bounds(entry, require_finite(entry, v)))
        return tuple(checked)


def param(
    default: Any = MISSING,
    *,
    description: str,
    unit: str = "",
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: tuple | Callable[[], tuple] | None = None,
    read_only: bool | None = None,
    nodes: tuple | None = None,
    constraints: str = "",
    kind: str | None = None,
    length: int | None = None,
):
    """A dataclass field that is one parameter of the schema.

    Parameters
    ----------
    default : bool, int, float, str or tuple of float, optional
        Default value; its type is the parameter's type (a tuple: an array of
        doubles of that length). Without a default, give ``kind`` (and ``length``).
    description : str
        What it is and why, in a sentence or two; ``{owner}`` / ``{OWNER}`` stand for
        the name of the section that holds it (``ffopid`` / ``FFOPID``).
    unit : str
        Unit of the value (of each entry of an array), ``-`` for a ratio, empty for
        names and flags.
    ge, gt, le, lt : float, optional
        Bounds (per entry of an array): ``>= ge``, ``> gt``, ``<= le``, ``< lt``.
    choices : tuple of str or callable, optional
        The valid values of a string, or a function returning them (``CONTROLLERS.names``,
        so that an entry registered later is valid too).
    read_only : bool, optional
        Fixed once a node runs; default: as the enclosing :func:`section`.
    nodes : tuple of str, optional
        Nodes that declare it; default: as the enclosing section.
    constraints : str
        Cross-field rules the owning dataclass checks (for the descriptor and docs).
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
    info = ParamInfo(
        kind=kind, description=description, unit=unit, length=length, ge=ge, gt=gt, le=le, lt=lt,
        choices=choices if choices is None or callable(choices) else tuple(choices), read_only=read_only,
        nodes=None if nodes is None else tuple(nodes), constraints=constraints,
    )
    return field(default=default, metadata={_PARAM: info})


@dataclass(frozen=True)
class SectionInfo:
    """What the schema says about a sub-section (see :func:`section`)."""

    description: str = ""
    read_only: bool | None = None
    nodes: tuple | None = None


def section(default_factory, *, description: str = "", read_only: bool | None = None,
            nodes: tuple | None = None):
    """A dataclass field holding a sub-section (another schema dataclass).

    ``read_only`` and ``nodes`` apply to every key inside unless a key says otherwise.
    """
    info = SectionInfo(description, read_only, None if nodes is None else tuple(nodes))
    return field(default_factory=default_factory, metadata={_SECTION: info})


def check_fields(obj: Any, prefix: str = "") -> None:
    """Validate and normalise every :func:`param` field of the frozen dataclass ``obj``.

    Called first in ``__post_init__``; the dataclass then checks its cross-field rules.
    ``prefix`` is the dotted key of the section (``controller.ffopid``), named in errors.
    """
    for key, info in _param_fields(type(obj)):
        name = f"{prefix}.{key}" if prefix else key
        object.__setattr__(obj, key, info.check(name, getattr(obj, key)))


def schema_info(declared) -> ParamInfo:
    """The :class:`ParamInfo` of a :func:`param` field (e.g. of a registry section's ``scalar_fields``)."""
    return declared.metadata[_PARAM]


@lru_cache(maxsize=None)
def _param_fields(cls) -> tuple[tuple[str, ParamInfo], ...]:
    """The :func:`param` fields of a dataclass, once per class (validation runs on every parameter set)."""
    return tuple((f.name, f.metadata[_PARAM]) for f in fields(cls) if _PARAM in f.metadata)


@dataclass(frozen=True)
class ParameterSpec:
    """One flat parameter of a document: dotted name, default and what the schema says.

    Attributes
    ----------
    name : str
        Dotted name (``controller.ffopid.K``).
    default : bool, int, float, str or list of float
        Default value (arrays as lists).
    info : ParamInfo
        Type, unit, bounds, choices.
    description : str
        ``info.description`` with the owning section filled in, its unit and its choices
        (what ``ros2 param describe`` shows).
    read_only : bool
        Fixed once a node runs.
    nodes : tuple of str
        Nodes that declare it.
    """

    name: str
    default: Any
    info: ParamInfo
    description: str
    read_only: bool
    nodes: tuple

    @property
    def range(self) -> tuple | None:
        """``(low, high)`` of a number or of each entry of an array (None for other types)."""
        if self.info.kind not in ("int", "float", "float_array"):
            return None
        return (self.info.low, self.info.high)

    def constraints_text(self) -> str:
        """Bounds and cross-field rules in words (the descriptor's ``additional_constraints``)."""
        parts = []
        bounds = self.info.bounds_text()
        if bounds:
            parts.append(("each entry in " if self.info.kind == "float_array" else "in ") + bounds)
        if self.info.constraints:
            parts.append(self.info.constraints)
        return "; ".join(parts)


def _description(info: ParamInfo, owner: str) -> str:
    text = info.description.replace("{owner}", owner).replace("{OWNER}", owner.upper())
    if info.unit:
        text = f"{text.rstrip('.')} [{info.unit}]."
    if info.options:
        text += f" One of: {', '.join(info.options)}."
    return text


def _plain(value: Any) -> Any:
    return [_plain(v) for v in value] if isinstance(value, (tuple, list)) else value


def _items(document: Any) -> list[tuple[str, Any, Mapping]]:
    """``(key, value, field metadata)`` of a settings object, in declaration order."""
    if is_dataclass(document):
        # compare=False marks bookkeeping fields (the ``key`` of error messages, the source file), not keys
        return [(f.name, getattr(document, f.name), f.metadata) for f in fields(document) if f.compare]
    sections = getattr(document, "sections", None)
    if isinstance(sections, Mapping):  # a registry section
        declared = getattr(type(document), "scalar_fields", {})
        scalars = [(name, getattr(document, name), declared[name].metadata if name in declared else {})
                   for name in getattr(document, "scalars", ())]
        return scalars + [(str(k), v, {}) for k, v in sections.items()]
    return [(str(k), v, {}) for k, v in document.items()]


def parameter_specs(document: Any, prefix: str = "", *, read_only: bool = False,
                    nodes: tuple = ALL_NODES) -> Iterator[ParameterSpec]:
    """Every flat parameter of a validated settings object, its values as defaults.

    Walks :func:`param` fields and recurses into :func:`section` fields, nested
    dataclasses and mappings of dataclasses (a registry of settings), in field order.
    A registry section that is not a dataclass (scalars plus one sub-section per
    registered entry) is walked through its ``scalars`` names, declared by
    :func:`param` in its class attribute ``scalar_fields``, then its ``sections`` mapping.
    """
    owner = prefix.rsplit(".", 1)[-1]
    for key, value, metadata in _items(document):
        name = f"{prefix}.{key}" if prefix else key
        info = metadata.get(_PARAM)
        if info is not None:
            yield ParameterSpec(
                name=name,
                default=_plain(value),
                info=info,
                description=_description(info, owner),
                read_only=read_only if info.read_only is None else info.read_only,
                nodes=nodes if info.nodes is None else info.nodes,
            )
            continue
        sub = metadata.get(_SECTION, SectionInfo())
        registry = isinstance(value, Mapping) and value and all(is_dataclass(v) for v in value.values())
        if not (is_dataclass(value) or registry or isinstance(getattr(value, "sections", None), Mapping)):
            raise TypeError(f"{name} = {value!r} has no schema: declare it with param(...) "
                            "(type, unit, description, bounds) in its settings class")
        yield from parameter_specs(
            value, name,
            read_only=read_only if sub.read_only is None else sub.read_only,
            nodes=nodes if sub.nodes is None else sub.nodes,
        )
