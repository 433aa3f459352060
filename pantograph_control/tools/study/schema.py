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
    """One record of ``results.json``; every field carries its unit in its name.

    docs/reproducing.md ("results.json") describes each field. ``status``: ``ok``; ``failed`` (the
    plant left the workspace or diverged: the metrics cover the samples up to then); ``error`` (no
    metrics, ``message`` says why).
    """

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
_SUBFIELDS = {
    "transient": {"window_s": "number", "max_ee_error_m": "metric"},
    "steady": {"max_ee_error_m": "metric", "rms_ee_error_m": "metric"},
    "chatter": {"force_rate_rms_N_s": "vector", "saturation_share": "metric"},
}


def _check(name: str, value, kind: str, status: str) -> None:
    if kind == "number":
        if isinstance(value, bool) or not isinstance(value, _NUMBER):
            raise SchemaError(f"{name} must be a number, got {value!r}")
    elif kind == "metric":  # None only when the run produced no samples
        if value is None and status == "error":
            return
        if isinstance(value, bool) or not isinstance(value, _NUMBER) or value < 0:
            raise SchemaError(f"{name} must be a number >= 0, got {value!r}")
    elif kind == "vector":
        if not isinstance(value, list) or len(value) != 3:
            raise SchemaError(f"{name} must be a list of 3 numbers (x, y, z), got {value!r}")
        for i, v in enumerate(value):
            _check(f"{name}[{'xyz'[i]}]", v, "metric", status)


def validate_record(record: dict) -> None:
    """Check one ``results.json`` record against :class:`RunRecord`; a :class:`SchemaError` names the first
    field that is missing, unknown or of the wrong type or range."""
    if not isinstance(record, dict):
        raise SchemaError(f"a record must be an object, got {type(record).__name__}")
    expected = {f.name for f in dataclasses.fields(RunRecord)}
    missing = sorted(expected - set(record))
    unknown = sorted(set(record) - expected)
    if missing:
        raise SchemaError(f"record {record.get('run_id', '?')}: missing field(s) {missing}")
    if unknown:
        raise SchemaError(f"record {record.get('run_id')}: unknown field(s) {unknown}")
    status = record["status"]
    if status not in ("ok", "failed", "error"):
        raise SchemaError(f"status must be ok, failed or error, got {status!r}")
    for name in ("run_id", "controller", "trajectory", "velocity_source", "backend", "message", "start",
                 "gains_file"):
        if not isinstance(record[name], str):
            raise SchemaError(f"{name} must be a string, got {record[name]!r}")
    if record["controller"] not in CONTROLLERS:
        raise SchemaError(f"controller must be one of {list(CONTROLLERS)}, got {record['controller']!r}")
    if record["velocity_source"] not in VELOCITY_SOURCES:
        raise SchemaError(f"velocity_source must be one of {VELOCITY_SOURCES}, got {record['velocity_source']!r}")
    if record["backend"] not in BACKENDS:
        raise SchemaError(f"backend must be one of {BACKENDS}, got {record['backend']!r}")
    for name in ("noise", "payload_estimation"):
        if not isinstance(record[name], bool):
            raise SchemaError(f"{name} must be true or false, got {record[name]!r}")
    for name in ("payload_kg", "noise_variance_m2"):
        _check(name, record[name], "metric", "ok")
    if record["noise"] != (record["noise_variance_m2"] > 0):
        raise SchemaError("noise must be true exactly when noise_variance_m2 > 0")
    for name, kind in (("max_ee_error_m", "metric"), ("rms_ee_error_m", "metric"), ("duration_s", "metric"),
                       ("wall_time_s", "metric"), ("max_ee_error_axis_m", "vector"), ("peak_force_N", "vector")):
        _check(name, record[name], kind, status)
    for name, sub in _SUBFIELDS.items():
        value = record[name]
        if not isinstance(value, dict) or set(value) != set(sub):
            raise SchemaError(f"{name} must be an object with exactly {sorted(sub)}, got {value!r}")
        for key, kind in sub.items():
            _check(f"{name}.{key}", value[key], kind, status)
    if not isinstance(record["gains"], dict):
        raise SchemaError(f"gains must be an object, got {record['gains']!r}")
    change = record["payload_change"]
    if change is not None:
        if not isinstance(change, dict) or set(change) != {"at_s", "before_kg"}:
            raise SchemaError(f"payload_change must be null or an object with exactly ['at_s', 'before_kg'], "
                              f"got {change!r}")
        for key in ("at_s", "before_kg"):
            _check(f"payload_change.{key}", change[key], "metric", "ok")
    seed = record["noise_seed"]
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise SchemaError(f"noise_seed must be null or an integer >= 0, got {seed!r}")
    if not isinstance(record["cell_id"], str) or not record["run_id"].startswith(record["cell_id"]):
        raise SchemaError(f"cell_id must be a prefix of run_id {record['run_id']!r}, got {record['cell_id']!r}")
    command = record["command"]
    if command is not None and not (isinstance(command, str) and command):
        raise SchemaError(f"command must be null or a non-empty string, got {command!r}")
    if (command is not None) != (record["trajectory"] == COMMANDED_TRAJECTORY):
        raise SchemaError(f"command must be set exactly when trajectory is '{COMMANDED_TRAJECTORY}', got trajectory "
                          f"{record['trajectory']!r}, command {command!r}")
    paper = record["paper_max_ee_error_m"]
    if paper is not None:
        _check("paper_max_ee_error_m", paper, "metric", "ok")
    if record["schema_version"] != SCHEMA_VERSION:
        raise SchemaError(f"schema_version must be {SCHEMA_VERSION}, got {record['schema_version']!r}")


def validate_results(document: dict) -> None:
    """Check a whole ``results.json`` document (``{"schema_version", "runs": [...], ...}``)."""
    if not isinstance(document, dict) or not isinstance(document.get("runs"), list):
        raise SchemaError("results.json must be an object with a list 'runs'")
    for record in document["runs"]:
        validate_record(record)
