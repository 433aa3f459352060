"""The flat parameters of a validated settings object, from the schema's declarations: the nodes' ROS
declarations and descriptors, and the parameter tables of ``docs/ros_interface.md``."""

from __future__ import annotations

from dataclasses import dataclass, is_dataclass
from typing import Any, Iterator

from pantograph_control.core.schema import ALL_NODES, ParamInfo, plain_value, section_items

__all__ = ["ParameterSpec", "parameter_specs"]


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
