"""The Foxglove live view node (``pantograph_view``): ``answered_state``, ``tracking_error``, ``payload_estimate``
and ``/diagnostics`` (best effort) served as a scene, JSON series and a log (docs/view.md); a Foxglove parameter
get or set goes to the viewed node's parameter services. The logic: :mod:`pantograph_sim.foxglove_view`."""

from __future__ import annotations

import sys
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import ParameterEvent
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState

from pantograph_control.core.kinematics import SLIDER_JOINTS, PantographKinematics
from pantograph_control.core.setpoints import control_period_ns
from pantograph_control.core.schema import parameter_specs
from pantograph_control.nodes import conversions as cv
from pantograph_control.nodes.parameters import ParameterManager, answered_values, load_defaults, schema_for
from pantograph_control.nodes.qos import topic_qos
from pantograph_control.nodes.runtime import log_at, run_node
from pantograph_sim.cdr import cdr_joint_state, cdr_stamp_ns, cdr_vector3_stamped
from pantograph_sim.foxglove_view import (
    JSON_SCHEMAS,
    ParameterMap,
    SceneBuilder,
    TakePacer,
    ViewSettings,
    diagnostic_log_level,
    error_sample,
    force_sample,
    health_sample,
    payload_sample,
)
from pantograph_sim.live_view import MechanismView, StampGrid

__all__ = ["ViewNode", "main", "VIEWED_NODES"]
#: The nodes whose parameters the view maps (relative to its namespace).
VIEWED_NODES = ("plant_node", "controller_node", "trajectory_node")
#: Every input best effort (a reliable keep-all writer never waits for the view); the fast ones (answered_state,
#: tracking_error) depth 1: DDS keeps the newest sample for the next take. The same in either clock mode.
_QOS = topic_qos("realtime")


def _wait(future, timeout_s: float):
    """The result of an rclpy future completed by the executor thread, or None after ``timeout_s``."""
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    if not done.wait(timeout_s):
        return None
    return future.result()


class ViewNode(Node):
    """Serves the live view and maps Foxglove's parameters onto the nodes'; ``defaults``: nested
    parameter document (default: the package's YAML)."""

    #: Spun by the events executor (nodes/runtime.py).
    events_executor = True

    def __init__(self, defaults=None, **kwargs):
        kwargs.setdefault("namespace", "pantograph")
        super().__init__("view_node", **kwargs)
        import foxglove
        from foxglove.channels import LogChannel, SceneUpdateChannel
        from foxglove.websocket import Capability

        # Read-only: the geometry and rates (every node's, from the schema) and view.* (its own).
        document = load_defaults() if defaults is None else defaults
        specs = [spec for spec in schema_for("plant_node", document) if spec.name.startswith(("geometry.", "rates."))]
        specs += parameter_specs(ViewSettings.from_mapping(document.get("view")), "view", read_only=True,
                                 nodes=("view_node",))
        self.params = ParameterManager(self, specs, None, None)
        self.settings, self._view = self.params.settings, ViewSettings.from_mapping(self.params.document()["view"])
        view = self._view
        namespace = self.get_namespace().rstrip("/")
        self.scene_builder = SceneBuilder()
        self.mechanism = MechanismView(PantographKinematics(self.settings.geometry), view.rate_hz,
                                       history_s=view.trail_s)
        self.period_s = control_period_ns(self.settings.rates.control_hz) * 1e-9
        self._error_m = None  # the newest tracking error E_des - E [m]
        self._plant_payload_kg = 0.0  # the plant's payload_kg (its diagnostics)
        self._estimated_payload_kg: float | None = None  # the controller's estimate, when it runs one
        self._diagnostics: dict[str, dict] = {}
        self.scene_channel = SceneUpdateChannel(f"{namespace}/scene")
        self.log_channel = LogChannel(f"{namespace}/log")
        self.series = {name: foxglove.Channel(f"{namespace}/{name}", schema=schema)
                       for name, schema in JSON_SCHEMAS.items()}
        self.parameter_map = ParameterMap()
        self._param_clients = {f"{namespace}/{name}": AsyncParameterClient(self, f"{namespace}/{name}")
                         for name in VIEWED_NODES}
        self.counters = {"scenes": 0, "parameter_sets": 0, "parameter_refusals": 0}
        # The fast inputs bypass the executor: a node no executor spins holds their subscriptions
        # (depth 1) and a thread takes the newest sample, serialized, view.series_hz times a second.
        self._inputs = rclpy.create_node("view_node_inputs", namespace=self.get_namespace(), context=self.context)
        self._fast = [  # tracking_error first: the desired E of a state uses the newest error
            (self._inputs.create_subscription(Vector3Stamped, "tracking_error", lambda _: None, _QOS.answered_state,
                                             raw=True), StampGrid(view.series_hz), self._on_error),
            (self._inputs.create_subscription(JointState, "answered_state", lambda _: None, _QOS.answered_state,
                                             raw=True), StampGrid(view.series_hz), self._on_state),
        ]
        self._stop = threading.Event()
        self._taker = threading.Thread(target=self._take_loop, name="view_inputs", daemon=True)
        self.create_subscription(Vector3Stamped, "payload_estimate", self._on_payload, _QOS.view_input)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, _QOS.view_input)
        # A change made elsewhere (ros2 param set, a parameter file load) reaches the panel too.
        self.create_subscription(ParameterEvent, "/parameter_events", self._on_parameter_event, 10)
        self.server = foxglove.start_server(
            name="pantograph_view", host=view.host, port=view.port,
            capabilities=[Capability.Parameters, Capability.Time], server_listener=_listener(self))
        where = "every interface: other machines can connect" if view.host in ("0.0.0.0", "::") else "this address only"
        self.get_logger().info(f"Foxglove live view on ws://{view.host}:{self.server.port} ({where}); "
                               f"scene at {view.rate_hz} Hz of stamp time, series at {view.series_hz} Hz of stamp time")
        self._taker.start()

    def destroy_node(self):
        self._stop.set()
        self._taker.join(timeout=1.0)
        self.server.stop()
        self._inputs.destroy_node()
        return super().destroy_node()

    def take_inputs(self) -> int | None:
        """Take the newest ``tracking_error`` and ``answered_state`` messages; returns the newest stamp [ns] or None."""
        newest = None
        for subscription, grid, handler in self._fast:
            while True:
                with subscription.handle:
                    message = subscription.handle.take_message(subscription.msg_type, True)
                if message is None:
                    break
                stamp_ns = self.offer(message[0], grid, handler)
                newest = stamp_ns if newest is None or (stamp_ns or 0) > newest else newest
        return newest

    @staticmethod
    def offer(raw: bytes, grid: StampGrid, handler) -> int | None:
        """One serialized message: to ``handler`` (which reads the CDR bytes) if its stamp is due on
        ``grid``; returns the stamp."""
        try:
            stamp_ns = cdr_stamp_ns(raw)
        except ValueError:
            return None
        if grid.due(stamp_ns):
            try:
                handler(raw)
            except ValueError:  # not the message it should be: nothing to draw
                pass
        return stamp_ns

    def _take_loop(self) -> None:
        pacer = TakePacer(self._view.series_hz)
        wait_s = pacer.period_s
        while not self._stop.wait(wait_s):
            wait_s = pacer.next_wait(time.monotonic(), self.take_inputs())

    def _on_state(self, raw: bytes) -> None:
        """A serialized ``answered_state``: the force series, and the scene when one is due."""
        stamp_ns, names, position, _, effort = cdr_joint_state(raw)
        q = np.array(position)
        if tuple(names) != SLIDER_JOINTS or len(q) != 3 or len(effort) != 3 or not np.isfinite([*q, *effort]).all():
            return
        self.series["slider_force"].log(force_sample(stamp_ns, effort), log_time=stamp_ns)
        frame = self.mechanism.observe_answered(stamp_ns, q, self._error_m)
        if frame is not None:
            payload_kg = self._plant_payload_kg if self._estimated_payload_kg is None else self._estimated_payload_kg
            self.scene_channel.log(self.scene_builder.scene(stamp_ns, frame, payload_kg), log_time=stamp_ns)
            self.server.broadcast_time(stamp_ns)
            self.counters["scenes"] += 1

    def _on_error(self, raw: bytes) -> None:
        """A serialized ``tracking_error``: the error series, and the desired E of the next states."""
        stamp_ns, error = cdr_vector3_stamped(raw)
        if not np.all(np.isfinite(error)):
            return
        self._error_m = np.array(error)
        self.series["tracking_error"].log(error_sample(stamp_ns, self._error_m), log_time=stamp_ns)

    def _on_payload(self, msg: Vector3Stamped) -> None:
        stamp_ns = cv.time_to_ns(msg.header.stamp)
        self._estimated_payload_kg = max(0.0, msg.vector.x)
        self.series["payload_estimate"].log(payload_sample(stamp_ns, msg.vector.x, msg.vector.y, msg.vector.z),
                                            log_time=stamp_ns)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        from foxglove.messages import Log, LogLevel, Timestamp

        stamp_ns = cv.time_to_ns(msg.header.stamp)
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            kind = status.name.rsplit("/", 1)[-1]
            self._diagnostics[kind] = values
            if kind == "plant_node" and "payload_kg" in values:
                self._plant_payload_kg = max(0.0, float(values["payload_kg"]))
            self.log_channel.log(Log(
                timestamp=Timestamp(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000),
                level=getattr(LogLevel, diagnostic_log_level(status.level)),
                message=f"{status.message} | " + ", ".join(f"{k}={v}" for k, v in values.items()),
                name=status.name), log_time=stamp_ns)
        self.series["loop_health"].log(health_sample(stamp_ns, self._diagnostics.get("plant_node"),
                                                     self._diagnostics.get("controller_node"), self.period_s),
                                       log_time=stamp_ns)

    def _log(self, level: str, message: str) -> None:
        from foxglove.messages import Log, LogLevel

        self.log_channel.log(Log(level=getattr(LogLevel, level), message=message, name="view_node"))
        log_at(self.get_logger(), level != "Info", message)

    def _refresh_map(self) -> None:
        """List and describe every parameter of the viewed nodes that answer (read-only flags included)."""
        timeout = self._view.parameter_timeout_s
        fresh = ParameterMap()
        for node, client in self._param_clients.items():  # a node that does not answer is left out
            listed = _wait(client.list_parameters(), timeout) if client.wait_for_services(timeout_sec=timeout) else None
            names = [] if listed is None else sorted(listed.result.names)
            described = _wait(client.describe_parameters(names), timeout) if names else None
            for d in () if described is None else described.descriptors:
                fresh.add(node, d.name, d.read_only)
        self.parameter_map = fresh  # one reference swap: a reader sees the old map or the new

    def _values(self, node: str, names: list[str]) -> dict:
        """Current values of ``names`` on ``node`` (native Python), {} if the node does not answer."""
        answer = _wait(self._param_clients[node].get_parameters(names), self._view.parameter_timeout_s)
        return {} if answer is None else answered_values(names, answer)

    def _foxglove_parameter(self, name: str, value):
        from foxglove import Parameter as FoxgloveParameter, ParameterType as FoxgloveType

        value = ParameterMap.to_foxglove(value)
        kind = (FoxgloveType.Float64 if isinstance(value, float)
                else FoxgloveType.Float64Array if isinstance(value, list) and value and isinstance(value[0], float)
                else None)
        return FoxgloveParameter(name, value=value, type=kind)

    def get_parameters(self, names: list[str]) -> list:
        """Foxglove's get: the named parameters (all when ``names`` is empty), read from the nodes."""
        if not names or any(name not in self.parameter_map.names() for name in names):
            self._refresh_map()
        pmap = self.parameter_map
        wanted = set(names or pmap.names())
        result = []
        for node in pmap.nodes():
            ros_names = [n for n in pmap.ros_names(node) if pmap.foxglove_name(node, n) in wanted]
            result += [self._foxglove_parameter(pmap.foxglove_name(node, ros_name), value)
                       for ros_name, value in (self._values(node, ros_names) if ros_names else {}).items()]
        return result

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        pmap = self.parameter_map
        changed = [(pmap.foxglove_name(event.node, p.name), p.value) for p in (*event.new_parameters,
                                                                                 *event.changed_parameters)]
        updates = [self._foxglove_parameter(name, parameter_value_to_python(value))
                   for name, value in changed if name is not None]
        if updates:
            self.server.publish_parameter_values(updates)

    def set_parameters(self, parameters: list) -> list:
        """Foxglove's set: one ``set_parameters`` call per node with all its values (so a node's retry
        of a value refused until another is applied works as from the command line); answers the values now."""
        from foxglove import StatusLevel

        if any(p.name not in self.parameter_map.names() for p in parameters):
            self._refresh_map()
        values = {p.name: p.get_value() for p in parameters}
        requests, refused = self.parameter_map.by_node(list(values))
        for reason in refused:
            self._refuse(reason, StatusLevel)
        answered = []
        for node, names in requests.items():
            current = self._values(node, [ros_name for _, ros_name in names])
            sent = []  # (Foxglove name, ROS name, value) of each value sent, in the request's order
            for name, ros_name in names:
                value = ParameterMap.to_ros(values[name], current.get(ros_name))
                try:
                    sent.append((name, ros_name, value, Parameter(ros_name, value=value)))
                except (TypeError, ValueError) as exc:
                    self._refuse(f"{node} {ros_name}: {value!r} is not a parameter value: {exc}", StatusLevel)
            if sent:
                reply = _wait(self._param_clients[node].set_parameters([s[3] for s in sent]),
                              self._view.parameter_timeout_s)
                for i, (name, ros_name, value, _) in enumerate(sent):
                    if reply is None:
                        self._refuse(f"{node} {ros_name}: no answer from the node's parameter service", StatusLevel)
                    elif not reply.results[i].successful:
                        self._refuse(f"{node} {ros_name} = {value!r} refused: {reply.results[i].reason}", StatusLevel)
                    else:
                        self.counters["parameter_sets"] += 1
                        self._log("Info", f"{node} {ros_name} = {value!r} accepted")
                        self.server.publish_status(f"{node} {ros_name} = {value!r} accepted", StatusLevel.Info,
                                                   id="parameters")
            now = self._values(node, [ros_name for _, ros_name in names])
            answered += [self._foxglove_parameter(name, now[ros_name]) for name, ros_name in names if ros_name in now]
        return answered

    def _refuse(self, reason: str, levels) -> None:
        self.counters["parameter_refusals"] += 1
        self._log("Warning", reason)
        self.server.publish_status(reason, levels.Error, id="parameters")


def _listener(node: ViewNode):
    """The server's callbacks (run on the SDK's thread): parameters go to ``node``, the rest is ignored."""
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def on_get_parameters(self, client, param_names, request_id=None):
            return node.get_parameters(list(param_names))

        def on_set_parameters(self, client, parameters, request_id=None):
            return node.set_parameters(list(parameters))

    return Listener()


def main(args=None) -> int:
    """Entry point of ``pantograph_view`` (``ros2 run pantograph_control pantograph_view``)."""
    try:
        import foxglove  # noqa: F401
    except ImportError:
        print("pantograph_view: the Foxglove SDK is not installed: pip install foxglove-sdk "
              "(pinned in requirements/dev.txt)", file=sys.stderr)
        return 1
    return run_node(ViewNode, "pantograph_view", args)


if __name__ == "__main__":
    sys.exit(main())
