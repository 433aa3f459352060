"""The ``results.json`` record (:class:`RunRecord`) and its validator (docs/reproducing.md)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from pantograph_control.core.controllers import CONTROLLERS
from pantograph_control.tools.study.plan import COMMANDED_TRAJECTORY, VELOCITY_SOURCES

__all__ = ["SCHEMA_VERSION", "BACKENDS", "SchemaError", "RunRecord", "validate_record", "validate_results",
           "json_safe"]

SCHEMA_VERSION = 4
BACKENDS = ("in-process", "nodes", "synthetic")


class SchemaError(ValueError):
    """A results record does not match :class:`RunRecord`; the message names the field."""


@dataclass
class RunRecord:
    """One record of ``results.json`` (docs/reproducing.md), units in the field names; ``status``: ``ok``,
    ``failed`` (left the workspace or diverged: metrics up to then) or ``error`` (no metrics; ``message``)."""

    run_id: str
    controller: str
    trajectory: str
    payload_kg: float
    noise: bool
    noise_variance_m2: float
    velocity_source: str
    payload_estimation: bool
    backend: str
    status: str
    message: str
    max_ee_error_m: float
    rms_ee_error_m: float
    max_ee_error_axis_m: list
    peak_force_N: list
    transient: dict
    steady: dict
    chatter: dict
    start: str
    gains: dict
    paper_max_ee_error_m: float | None
    duration_s: float
    wall_time_s: float
    gains_file: str = ""
    payload_change: dict | None = None
    noise_seed: int | None = None
    cell_id: str = ""
    command: str | None = None
    schema_version: int = SCHEMA_VERSION

    def as_dict(self) -> dict:
        """JSON-able dict (NaN becomes None, as JSON has no NaN)."""
        return json_safe(dataclasses.asdict(self))


def json_safe(value):
    """``value`` with numpy scalars as Python numbers and non-finite floats as None (nested dicts and lists)."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


_NUMBER = (int, float)
#: The checked kind of each field: ``str``, ``bool``, ``metric`` (a number >= 0; None in an ``error`` record),
#: ``amount`` (a number >= 0, whatever the status), ``vector`` (3 metrics) or a sub-object ``{key: kind}``;
#: ``number`` (any number) only inside one.
_KINDS = {
    **dict.fromkeys(("run_id", "controller", "trajectory", "velocity_source", "backend", "message", "start",
                     "gains_file", "cell_id"), "str"),
    **dict.fromkeys(("noise", "payload_estimation"), "bool"),
    **dict.fromkeys(("max_ee_error_m", "rms_ee_error_m", "duration_s", "wall_time_s"), "metric"),
    **dict.fromkeys(("max_ee_error_axis_m", "peak_force_N"), "vector"),
    "transient": {"window_s": "number", "max_ee_error_m": "metric"},
    "steady": {"max_ee_error_m": "metric", "rms_ee_error_m": "metric"},
    "chatter": {"force_rate_rms_N_s": "vector", "saturation_share": "metric"},
    **dict.fromkeys(("payload_kg", "noise_variance_m2"), "amount"),
}
_CHOICES = {"controller": CONTROLLERS, "velocity_source": VELOCITY_SOURCES, "backend": BACKENDS,
            "status": ("ok", "failed", "error")}


def _check(name: str, value, kind, status: str) -> None:
    if isinstance(kind, dict):
        if not isinstance(value, dict) or set(value) != set(kind):
            raise SchemaError(f"{name} must be an object with exactly {sorted(kind)}, got {value!r}")
        for key, sub in kind.items():
            _check(f"{name}.{key}", value[key], sub, status)
    elif kind == "str" and not isinstance(value, str):
        raise SchemaError(f"{name} must be a string, got {value!r}")
    elif kind == "bool" and not isinstance(value, bool):
        raise SchemaError(f"{name} must be true or false, got {value!r}")
    elif kind == "number" and (isinstance(value, bool) or not isinstance(value, _NUMBER)):
        raise SchemaError(f"{name} must be a number, got {value!r}")
    elif kind in ("metric", "amount") and not (value is None and status == "error" and kind == "metric") and (
            isinstance(value, bool) or not isinstance(value, _NUMBER) or value < 0):
        raise SchemaError(f"{name} must be a number >= 0, got {value!r}")
    elif kind == "vector":
        if not isinstance(value, list) or len(value) != 3:
            raise SchemaError(f"{name} must be a list of 3 numbers (x, y, z), got {value!r}")
        for axis, v in zip("xyz", value):
            _check(f"{name}[{axis}]", v, "metric", status)


def validate_record(record: dict) -> None:
    """Check one ``results.json`` record against :class:`RunRecord`; a :class:`SchemaError` names the first
    field that is missing, unknown or of the wrong type or range."""
    if not isinstance(record, dict):
        raise SchemaError(f"a record must be an object, got {type(record).__name__}")
    expected = {f.name for f in dataclasses.fields(RunRecord)}
    if missing := sorted(expected - set(record)):
        raise SchemaError(f"record {record.get('run_id', '?')}: missing field(s) {missing}")
    if unknown := sorted(set(record) - expected):
        raise SchemaError(f"record {record.get('run_id')}: unknown field(s) {unknown}")
    status = record["status"]
    for name, choices in _CHOICES.items():
        if record[name] not in choices:
            raise SchemaError(f"{name} must be one of {list(choices)}, got {record[name]!r}")
    for name, kind in _KINDS.items():
        _check(name, record[name], kind, status)
    if record["noise"] != (record["noise_variance_m2"] > 0):
        raise SchemaError("noise must be true exactly when noise_variance_m2 > 0")
    if not isinstance(record["gains"], dict):
        raise SchemaError(f"gains must be an object, got {record['gains']!r}")
    if (change := record["payload_change"]) is not None:
        if not isinstance(change, dict) or set(change) != {"at_s", "before_kg"}:
            raise SchemaError(f"payload_change must be null or an object with exactly ['at_s', 'before_kg'], "
                              f"got {change!r}")
        _check("payload_change", change, {"at_s": "metric", "before_kg": "metric"}, "ok")
    seed = record["noise_seed"]
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise SchemaError(f"noise_seed must be null or an integer >= 0, got {seed!r}")
    if not record["run_id"].startswith(record["cell_id"]):
        raise SchemaError(f"cell_id must be a prefix of run_id {record['run_id']!r}, got {record['cell_id']!r}")
    command = record["command"]
    if command is not None and not (isinstance(command, str) and command):
        raise SchemaError(f"command must be null or a non-empty string, got {command!r}")
    if (command is not None) != (record["trajectory"] == COMMANDED_TRAJECTORY):
        raise SchemaError(f"command must be set exactly when trajectory is '{COMMANDED_TRAJECTORY}', got trajectory "
                          f"{record['trajectory']!r}, command {command!r}")
    if record["paper_max_ee_error_m"] is not None:
        _check("paper_max_ee_error_m", record["paper_max_ee_error_m"], "metric", "ok")
    if record["schema_version"] != SCHEMA_VERSION:
        raise SchemaError(f"schema_version must be {SCHEMA_VERSION}, got {record['schema_version']!r}")


def validate_results(document: dict) -> None:
    """Check a whole ``results.json`` document (``{"schema_version", "runs": [...], ...}``)."""
    if not isinstance(document, dict) or not isinstance(document.get("runs"), list):
        raise SchemaError("results.json must be an object with a list 'runs'")
    for record in document["runs"]:
        validate_record(record)
