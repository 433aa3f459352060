"""ROS 2 parameter files: found in the package's share, read as rcl reads them, layered as ``--params-file``.

Plain nested dicts come out; :func:`pantograph_control.core.settings.load_settings` validates them.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path
from typing import Any, Mapping

import yaml

from pantograph_control.core.schema import ConfigError

__all__ = ["PACKAGE_NAME", "DEFAULT_CONFIG", "ALL_NODES_SECTION", "find_share_file", "read_parameter_sections",
           "section_applies", "read_parameter_file", "read_parameter_files", "flatten_parameters", "nest"]

PACKAGE_NAME = "pantograph_control"
DEFAULT_CONFIG = "config/pantograph.yaml"


def find_share_file(relative: str) -> Path:
    """Locate a data file of the package (``config/...``) in ``$PANTOGRAPH_CONTROL_SHARE``, the ament index, the pip
    install's ``<prefix>/share/pantograph_control``, then the source tree; FileNotFoundError lists them."""
    env = os.environ.get("PANTOGRAPH_CONTROL_SHARE")
    candidates = [Path(env)] if env else []
    try:  # a colcon/ament install; absent on a plain checkout (OSError: AMENT_PREFIX_PATH unset)
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(PACKAGE_NAME)))
    except (ImportError, LookupError, ValueError, OSError):  # PackageNotFoundError is a KeyError
        pass
    candidates += [Path(sys.prefix) / "share" / PACKAGE_NAME, Path(__file__).resolve().parents[2]]  # pip, source
    for path in (base / relative for base in candidates):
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
        return {ALL_NODES_SECTION: nest(document, f"{path}")}
    sections: dict[str, dict] = {}
    for key, body in document.items():
        if not isinstance(body, dict) or not isinstance(body.get("ros__parameters", {}), dict):
            raise ConfigError(f"section '{key}' of {path} must be a mapping with a 'ros__parameters' mapping "
                              f"(node: {{ros__parameters: {{name: value}}}}), got {body!r}")
        sections[str(key)] = nest(body.get("ros__parameters") or {}, f"{path} [{key}]")
    return sections


def nest(mapping: Mapping, where: str = "the parameters") -> dict:
    """``mapping`` with every dotted key split into nested levels (``a.b: v`` is ``a: {b: v}``), as rcl does;
    ConfigError naming ``where`` for an empty level or a parameter given twice (dotted and nested)."""
    result: dict = {}
    for key, value in mapping.items():
        parts = str(key).split(".") if isinstance(key, str) else [key]
        if "" in parts:
            raise ConfigError(f"parameter name {key!r} in {where} has an empty level; expected names like a.b.c")
        node = result
        for part in parts[:-1]:  # a dotted name must not run through a value
            node = node.get(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"{key!r} in {where}: {part!r} is a value, not a section")
        value = nest(value, where) if isinstance(value, Mapping) else value
        for part in reversed(parts[1:]):
            value = {part: value}
        _merge(result, {parts[0]: value}, where)
    return result


def _merge(target: dict, source: Mapping, where: str | None = None, prefix: str = "") -> None:
    """Merge ``source`` into ``target`` level by level, later values winning; with ``where``, a parameter both
    give (dotted name ``prefix`` + key) is a ConfigError naming ``where`` instead."""
    for key, value in source.items():
        if isinstance(value, Mapping) and isinstance(target.get(key), dict):
            _merge(target[key], value, where, f"{prefix}{key}.")
        elif where is not None and key in target:
            raise ConfigError(f"'{prefix}{key}' in {where} is given twice (a dotted and a nested spelling?); "
                              "expected each parameter once")
        else:
            target[key] = dict(value) if isinstance(value, Mapping) else value


def section_applies(pattern: str, node_name: str) -> bool:
    """Whether section ``pattern`` of a parameter file applies to ``node_name``, as rcl matches them.

    ``node_name`` is plain (``controller_node``: any namespace) or fully qualified (``/ns/controller_node``).
    In ``pattern`` ``*`` is one name token, ``**`` any number; no leading ``/`` is absolute all the same.
    """
    tokens = [t for t in pattern.strip().split("/") if t]
    wanted = [t for t in node_name.split("/") if t]
    if not node_name.startswith("/"):  # namespace unknown: the last tokens decide
        if tokens == ["**"]:
            return True
        return bool(tokens) and tokens[-1] in (wanted[-1], "*", "**")
    regex = "".join("(?:/[^/]+)*" if t == "**" else "/[^/]+" if t == "*" else "/" + re.escape(t) for t in tokens)
    return re.fullmatch(regex, "/" + "/".join(wanted)) is not None


def read_parameter_files(paths, node_name: str | None = None) -> dict:
    """Parameter files (None: the package's) as one nested dict, layered as repeated ``--params-file``: of
    each, its ``/**`` section and with ``node_name`` every section that applies (:func:`section_applies`)."""
    merged: dict = {}
    for path in paths:
        for key, params in read_parameter_sections(path).items():
            if key == ALL_NODES_SECTION or (node_name and section_applies(key, node_name)):
                _merge(merged, params)
    return merged


def read_parameter_file(path: str | os.PathLike | None = None, node_name: str | None = None) -> dict:
    """One parameter file as :func:`read_parameter_files` reads it."""
    return read_parameter_files([path], node_name)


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


