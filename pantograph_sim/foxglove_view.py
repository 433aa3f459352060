"""The Foxglove live view's plain logic (no rclpy): its settings, the 3D scene, the JSON series and the
parameter map, for ``nodes/view_node.py``. Only :class:`SceneBuilder` imports the Foxglove SDK.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import numpy as np

from pantograph_control.core.schema import ConfigError, Section, param
from pantograph_sim.live_view import PART_STYLES, MechanismFrame

__all__ = ["ViewSettings", "SceneBuilder", "TakePacer", "error_sample", "force_sample", "payload_sample",
           "health_sample", "diagnostic_log_level", "ParameterMap", "READ_ONLY_SUFFIX", "JSON_SCHEMAS"]

#: Appended to the Foxglove name of a read-only ROS parameter (the protocol has no read-only flag).
READ_ONLY_SUFFIX = " (read-only)"

#: Payload drawn as a cube at E: edge [m] per cube root of kilograms (a 1 kg payload: 4 cm).
PAYLOAD_EDGE_M_PER_CBRT_KG = 0.04
PAYLOAD_RGBA = (0.55, 0.35, 0.2, 0.9)


@dataclass(frozen=True)
class ViewSettings(Section):
    """The ``view:`` section of ``config/pantograph.yaml``: the Foxglove live view (``pantograph_view``)."""

    key = "view"

    host: str = param(
        "127.0.0.1",
        description="Address the view's Foxglove WebSocket server binds to. The default serves this machine "
                    "only; 0.0.0.0 (every interface, said so in the log) lets other machines connect.",
    )
    port: int = param(8765, unit="-", ge=0, le=65535,
                      description="Port of the WebSocket server (0: any free port, logged).")
    rate_hz: float = param(30.0, unit="Hz", gt=0.0, le=200.0,
                           description="Scene updates per second of stamp time (simulated time in lockstep).")
    series_hz: float = param(
        50.0, unit="Hz", gt=0.0, le=1000.0,
        description="Samples per second of stamp time of the error and force series, and of the states the "
                    "scene is drawn from (at least rate_hz). Each sample is one take of the newest "
                    "answered_state and tracking_error messages.")
    trail_s: float = param(2.0, unit="s", gt=0.0, le=60.0, description="Length of the desired and actual E trails.")
    parameter_timeout_s: float = param(
        2.0, unit="s", gt=0.0, le=30.0,
        description="Wait for a node's parameter service (get, describe, set) before the request is answered "
                    "as failed.")

    def __post_init__(self):
        super().__post_init__()
        if self.series_hz < self.rate_hz:
            raise ConfigError(f"view.series_hz = {self.series_hz} Hz must be >= view.rate_hz = {self.rate_hz} Hz: "
                              "the scene is drawn from the sampled states")


class TakePacer:
    """The view input thread's wait between two takes [s]: one period of ``series_hz`` of *stamp* time,
    divided by the run's speed (stamp per wall time), within [``min_wait_s``, period]."""

    def __init__(self, series_hz: float, min_wait_s: float = 0.001):
        if not series_hz > 0.0:
            raise ValueError(f"series_hz must be > 0 [Hz], got {series_hz}")
        self.period_s = 1.0 / series_hz
        self.min_wait_s = min(min_wait_s, self.period_s)
        self._last: tuple[float, int] | None = None  # (wall [s], stamp [ns]) of the previous take
        self.wait_s = self.period_s

    def next_wait(self, now_s: float, newest_stamp_ns: int | None) -> float:
        """The wait after a take at wall time ``now_s`` [s] whose newest stamp was ``newest_stamp_ns``."""
        if newest_stamp_ns is None:
            return self.wait_s
        if self._last is not None and newest_stamp_ns > self._last[1] and now_s > self._last[0]:
            speed = (newest_stamp_ns - self._last[1]) * 1e-9 / (now_s - self._last[0])
            self.wait_s = min(self.period_s, max(self.min_wait_s, self.period_s / max(speed, 1e-9)))
        elif self._last is not None and newest_stamp_ns < self._last[1]:  # a restarted run
            self.wait_s = self.period_s
        self._last = (now_s, newest_stamp_ns)
        return self.wait_s


def _stamp(stamp_ns: int) -> dict:
    return {"sec": int(stamp_ns // 1_000_000_000), "nsec": int(stamp_ns % 1_000_000_000)}


def error_sample(stamp_ns: int, error_m) -> dict:
    """The tracking error ``E_des - E`` per axis and its norm, in mm (what the plots show)."""
    x, y, z = (float(v) * 1e3 for v in error_m)
    return {"timestamp": _stamp(stamp_ns), "x_mm": x, "y_mm": y, "z_mm": z, "norm_mm": math.sqrt(x * x + y * y + z * z)}


def force_sample(stamp_ns: int, force_N) -> dict:
    """The slider forces applied over the last period [N]."""
    x, y, z = (float(v) for v in force_N)
    return {"timestamp": _stamp(stamp_ns), "x_N": x, "y_N": y, "z_N": z}


def payload_sample(stamp_ns: int, estimate_kg: float, std_kg: float, model_kg: float) -> dict:
    """The controller's payload estimate, its standard deviation and the payload in its model [kg]."""
    return {"timestamp": _stamp(stamp_ns), "estimate_kg": float(estimate_kg), "std_kg": float(std_kg),
            "model_kg": float(model_kg)}


def _number(text: Any) -> float | None:
    try:  # a bool too: True is 1.0
        value = float(text)
    except (TypeError, ValueError):
        return {"true": 1.0, "false": 0.0}.get(str(text).strip().lower())
    return value if math.isfinite(value) else None


def health_sample(stamp_ns: int, plant: Mapping[str, str] | None, controller: Mapping[str, str] | None,
                  period_s: float) -> dict:
    """The ``loop_health`` series sample from the newest plant and controller diagnostics (docs/view.md);
    keys not known yet are left out."""
    sample: dict[str, Any] = {"timestamp": _stamp(stamp_ns)}
    plant = plant or {}
    controller = controller or {}
    sim_time, commands = _number(plant.get("sim_time_s")), _number(plant.get("commands"))
    if sim_time is not None and commands is not None and period_s > 0.0:
        sample["unanswered_states"] = max(0.0, round(sim_time / period_s) + 1 - commands)
    for key in ("latency_p50_ms", "latency_max_ms", "braking", "brake_engagements", "refused_stale"):
        if (value := _number(plant.get(key))) is not None:
            sample[key] = value
    if (value := _number(controller.get("stale_ticks"))) is not None:
        sample["stale_ticks"] = value
    if "degraded" in controller:
        sample["degraded"] = 0.0 if controller["degraded"] == "no" else 1.0
    return sample


def diagnostic_log_level(level: int | bytes) -> str:
    """The Foxglove ``LogLevel`` name of a ``DiagnosticStatus`` level (0 OK ... 3 STALE; int or one byte)."""
    number = level[0] if isinstance(level, (bytes, bytearray)) else int(level)
    return {0: "Info", 1: "Warning", 2: "Error", 3: "Warning"}.get(number, "Unknown")


def _series_schema(title: str, keys: Iterable[str]) -> dict:
    stamp = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
    return {"title": title, "type": "object",
            "properties": {"timestamp": stamp, **{key: {"type": "number"} for key in keys}}}


#: JSON schemas of the series channels, by topic suffix.
JSON_SCHEMAS = {
    "tracking_error": _series_schema("pantograph.TrackingError", ("x_mm", "y_mm", "z_mm", "norm_mm")),
    "slider_force": _series_schema("pantograph.SliderForce", ("x_N", "y_N", "z_N")),
    "payload_estimate": _series_schema("pantograph.PayloadEstimate", ("estimate_kg", "std_kg", "model_kg")),
    "loop_health": _series_schema("pantograph.LoopHealth", (
        "unanswered_states", "latency_p50_ms", "latency_max_ms", "braking", "brake_engagements", "refused_stale",
        "stale_ticks", "degraded")),
}


class _PathPoints:
    """The ``Point3`` list of a sliding path, reusing the points it shares with the previous call."""

    def __init__(self, point3):
        self._point3 = point3
        self._rows: list = []
        self._points: list = []

    def __call__(self, rows: np.ndarray) -> list:
        new = rows.tolist()
        old, kept = self._rows, []
        if old and new:
            try:
                first = old.index(new[0])
            except ValueError:
                first = -1
            if first >= 0 and old[first:] == new[:len(old) - first]:
                kept = self._points[first:]
        point = self._point3
        points = kept + [point(x=x, y=y, z=z) for x, y, z in new[len(kept):]]
        self._rows, self._points = new, points
        return points


class SceneBuilder:
    """``foxglove.SceneUpdate`` messages of the mechanism (entity ``mechanism``: links, sliders, E, the
    payload cube) and of E's desired and actual paths (entity ``trails``), as the RViz markers."""

    def __init__(self, frame_id: str = "world"):
        from foxglove import messages as fm  # the SDK only where the scene is built

        self._fm = fm
        self.frame_id = frame_id

        def color(part):
            r, g, b, a = PART_STYLES[part][1] if isinstance(part, str) else part
            return fm.Color(r=r, g=g, b=b, a=a)

        self._colors = {part: color(part) for part in PART_STYLES}
        self._payload_color = color(PAYLOAD_RGBA)
        self._identity = fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        self._trail_points = {part: _PathPoints(fm.Point3) for part in ("desired_path", "actual_path")}

    def _points(self, rows: np.ndarray) -> list:
        point = self._fm.Point3
        return [point(x=x, y=y, z=z) for x, y, z in rows.tolist()]

    def _pose(self, position) -> Any:
        x, y, z = (float(v) for v in position)
        return self._fm.Pose(position=self._fm.Vector3(x=x, y=y, z=z), orientation=self._identity)

    def _box(self, part: str, position, edge=None, color=None) -> Any:
        sx, sy, sz = PART_STYLES[part][0] if edge is None else (edge, edge, edge)
        return self._fm.CubePrimitive(pose=self._pose(position), size=self._fm.Vector3(x=sx, y=sy, z=sz),
                                      color=color or self._colors[part])

    def _line(self, part: str, kind, rows: np.ndarray) -> Any:
        points = self._trail_points[part](rows) if part in self._trail_points else self._points(rows)
        return self._fm.LinePrimitive(type=kind, thickness=PART_STYLES[part][0][0], points=points,
                                      color=self._colors[part])

    def scene(self, stamp_ns: int, frame: MechanismFrame, payload_kg: float = 0.0) -> Any:
        """The update of one picture, stamped ``stamp_ns`` [ns]; ``payload_kg`` > 0 draws the payload."""
        fm = self._fm
        kind = fm.LinePrimitiveLineType
        stamp = fm.Timestamp(int(stamp_ns // 1_000_000_000), int(stamp_ns % 1_000_000_000))
        cubes = [self._box("sliders", point) for point in frame.sliders]
        if payload_kg > 0.0:
            edge = PAYLOAD_EDGE_M_PER_CBRT_KG * payload_kg ** (1.0 / 3.0)
            below = frame.end_effector - np.array([0.0, 0.0, 0.5 * edge + 0.5 * PART_STYLES["end_effector"][0][2]])
            cubes.append(self._box("end_effector", below, edge, self._payload_color))
        sx, sy, sz = PART_STYLES["end_effector"][0]
        mechanism = fm.SceneEntity(
            timestamp=stamp, frame_id=self.frame_id, id="mechanism",
            lines=[self._line("links", kind.LineList, frame.segments)],
            cubes=cubes,
            spheres=[fm.SpherePrimitive(pose=self._pose(frame.end_effector), size=fm.Vector3(x=sx, y=sy, z=sz),
                                        color=self._colors["end_effector"])],
        )
        trails = [self._line(part, kind.LineStrip, rows)
                  for part, rows in (("desired_path", frame.desired_path), ("actual_path", frame.actual_path))
                  if len(rows) > 1]
        return fm.SceneUpdate(entities=[
            mechanism, fm.SceneEntity(timestamp=stamp, frame_id=self.frame_id, id="trails", lines=trails)])


class ParameterMap:
    """Foxglove parameter names (``<node>/<ROS name>``, plus :data:`READ_ONLY_SUFFIX` when read-only)
    <-> the nodes' ROS parameters."""

    def __init__(self):
        self._entries: dict[str, tuple[str, str, bool]] = {}  # Foxglove name -> (node, ROS name, read-only)
        self._by_ros: dict[tuple[str, str], str] = {}

    def add(self, node: str, name: str, read_only: bool) -> str:
        """Register one ROS parameter; returns its Foxglove name."""
        key = f"{node.rstrip('/')}/{name}{READ_ONLY_SUFFIX if read_only else ''}"
        self._entries[key] = (node, name, bool(read_only))
        self._by_ros[(node, name)] = key
        return key

    def __len__(self) -> int:
        return len(self._entries)

    def names(self) -> list[str]:
        """Every Foxglove name, node by node in the order added."""
        return list(self._entries)

    def nodes(self) -> list[str]:
        """The nodes with registered parameters."""
        return list(dict.fromkeys(node for node, _, _ in self._entries.values()))

    def ros_names(self, node: str) -> list[str]:
        """The registered ROS names of ``node``."""
        return [name for owner, name, _ in self._entries.values() if owner == node]

    def foxglove_name(self, node: str, name: str) -> str | None:
        """The Foxglove name of a ROS parameter, or None if not registered."""
        return self._by_ros.get((node, name))

    def resolve(self, foxglove_name: str) -> tuple[str, str]:
        """``(node, ROS name)`` of a settable Foxglove name; KeyError if unknown, PermissionError if read-only."""
        if foxglove_name not in self._entries:
            raise KeyError(f"unknown parameter {foxglove_name!r}: not one of the nodes' parameters")
        node, name, read_only = self._entries[foxglove_name]
        if read_only:
            raise PermissionError(f"{node} {name} is read-only (fixed once the node runs): not changed")
        return node, name

    def by_node(self, foxglove_names: list[str]) -> tuple[dict[str, list[tuple[str, str]]], list[str]]:
        """One request per node, ``{node: [(Foxglove name, ROS name), ...]}`` in the order given, and the
        reasons of the names refused (unknown or read-only)."""
        requests: dict[str, list[tuple[str, str]]] = {}
        refused = []
        for name in foxglove_names:
            try:
                node, ros_name = self.resolve(name)
            except (KeyError, PermissionError) as exc:
                refused.append(str(exc).strip("'\""))
                continue
            requests.setdefault(node, []).append((name, ros_name))
        return requests, refused

    @staticmethod
    def to_ros(value: Any, current: Any) -> Any:
        """A value from Foxglove in the type of the parameter's ``current`` value (Foxglove sends whole
        floats as integers); anything else unchanged, for the node's validation to refuse."""
        if isinstance(current, bool) or isinstance(value, bool):
            return value
        if isinstance(current, float) and isinstance(value, int):
            return float(value)
        if isinstance(current, (list, tuple)) and isinstance(value, (list, tuple)) and current \
                and isinstance(current[0], float):
            return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
        return value

    @staticmethod
    def to_foxglove(value: Any) -> Any:
        """A ROS parameter value as a native value Foxglove can carry (arrays as lists)."""
        if isinstance(value, (tuple, np.ndarray)) or type(value).__name__ == "array":
            return [v.item() if hasattr(v, "item") else v for v in value]
        return value
