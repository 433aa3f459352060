"""One source of truth: the project YAML loaded into validated dataclasses.

The file ``config/pantograph.yaml`` is written in the ROS 2 parameter-file
format (``/**: ros__parameters: ...``) so that the very same file is passed to
the nodes with ``--ros-args --params-file`` and read here by the core, the
benchmarks and the experiment scripts. Nested mappings become dotted ROS
parameter names (``geometry.a_m``), exactly as rcl's YAML parser flattens them.

This module imports nothing from the rest of the package at import time (the
section loaders of the controllers, trajectories and plant are imported
lazily), so every other module may import it.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from pantograph_control.core.schema import (
    ConfigError,
    Section,
    mapping_to_dataclass,
    param,
    require_finite,
)

__all__ = [
    "GRAVITY_M_S2",
    "MAX_PAYLOAD_KG",
    "require_int",
    "require_payload_kg",
    "ConfigError",
    "Geometry",
    "LumpedMasses",
    "TABLE1_MASSES",
    "Rates",
    "ActuatorLimits",
    "find_share_file",
    "ALL_NODES_SECTION",
    "read_parameter_file",
    "read_parameter_sections",
    "section_applies",
    "read_parameter_files",
    "flatten_parameters",
    "require_positive",
    "require_finite",
    "mapping_to_dataclass",
    "finite_vector3",
    "finite_floats3",
]

#: Gravity magnitude [m/s^2], acting along -y.
GRAVITY_M_S2 = 9.81

#: Largest payload the paper rates the manipulator for [kg] (the one definition).
MAX_PAYLOAD_KG = 4.0

PACKAGE_NAME = "pantograph_control"
DEFAULT_CONFIG = "config/pantograph.yaml"


# ------------------------------------------------------------------ validation
def require_positive(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float, or raise ConfigError unless it is > 0 (>= 0)."""
    number = require_finite(name, value)
    if number < 0.0 or (number == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name} must be {bound}, got {number!r}")
    return number


def finite_vector3(value: Any, name: str) -> np.ndarray:
    """Return ``value`` as a float array of shape (3,), or raise ValueError unless it is 3 finite numbers.

    For run-time inputs (states, forces) in the hot paths; configuration values are checked by
    the schema, which raises :class:`ConfigError` naming the key.
    """
    array = np.asarray(value, dtype=float)
    if array.shape != (3,) or not np.isfinite(array).all():
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return array


def finite_floats3(value: Any, name: str) -> tuple[float, float, float]:
    """Return ``value`` as three Python floats, or raise ValueError unless it is 3 finite numbers.

    :func:`finite_vector3` for the scalar hot paths (the controllers' tick): plain floats
    compute about three times faster than numpy scalars or 3-element arrays, with the
    same IEEE operations, so results stay bit for bit those of the array arithmetic.
    """
    values = value.tolist() if isinstance(value, np.ndarray) else value
    try:
        x, y, z = values
        x, y, z = float(x), float(y), float(z)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}") from None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return x, y, z


def require_payload_kg(value: Any, name: str = "payload_kg") -> float:
    """Return ``value`` as a payload [kg] in ``[0, MAX_PAYLOAD_KG]``, or raise ConfigError (the one check)."""
    payload = require_positive(name, value, allow_zero=True)
    if payload > MAX_PAYLOAD_KG:
        raise ConfigError(f"{name} must be in [0, {MAX_PAYLOAD_KG}] kg, got {payload}")
    return payload


def require_int(name: str, value: Any, minimum: int) -> int:
    """Return ``value`` as an int >= ``minimum``, or raise ConfigError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


# ---------------------------------------------------------------- dataclasses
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
    import re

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
