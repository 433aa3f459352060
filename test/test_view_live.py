"""The Foxglove live view beside the real nodes in lockstep, read by a client of the published protocol.

The client is written from the Foxglove WebSocket protocol specification (subprotocol
``foxglove.sdk.v1``, what the SDK's server accepts): JSON text frames ``serverInfo``,
``advertise``, ``subscribe``, ``getParameters``, ``setParameters``, ``parameterValues``,
``status``; binary frames opcode 1 (message data: uint32 subscription id, uint64 log
time, payload) and opcode 2 (time: uint64 ns). Only ``websockets`` is used, no SDK code.
One test: it starts the plant, controller, trajectory and view processes (a few seconds).
"""

from __future__ import annotations

import json
import socket
import struct
import time

import pytest

from pantograph_control.tools.launcher import view_command

from ros_harness import *  # noqa: F401,F403

websockets_client = pytest.importorskip("websockets.sync.client")
pytestmark = [pytest.mark.ros, pytest.mark.slow]

SUBPROTOCOL = "foxglove.sdk.v1"
NS = "/pantograph"
KP = f"{NS}/controller_node/controller.ffopid.Kp"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ProtocolClient:
    """A minimal client of the Foxglove WebSocket protocol (the spec's message shapes)."""

    def __init__(self, url: str, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.ws = websockets_client.connect(url, subprotocols=[SUBPROTOCOL], open_timeout=2, legacy=True)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        self.channels: dict[str, dict] = {}  # topic -> advertised channel
        self.messages: dict[int, list[tuple[float, int, bytes]]] = {}  # subscription id -> (arrival, log time, data)
        self.times: list[int] = []
        self.statuses: list[dict] = []
        self.parameter_replies: dict[str, list] = {}
        self.server_info: dict | None = None

    def send(self, op: str, **fields) -> None:
        self.ws.send(json.dumps({"op": op, **fields}))

    def pump(self, seconds: float) -> None:
        """Read every frame that arrives within ``seconds``."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                return
            if isinstance(frame, bytes):
                if frame[0] == 1:
                    sub, log_time = struct.unpack_from("<IQ", frame, 1)
                    self.messages.setdefault(sub, []).append((time.monotonic(), log_time, frame[13:]))
                elif frame[0] == 2:
                    self.times.append(struct.unpack_from("<Q", frame, 1)[0])
                continue
            message = json.loads(frame)
            if message["op"] == "serverInfo":
                self.server_info = message
            elif message["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in message["channels"]})
            elif message["op"] == "status":
                self.statuses.append(message)
            elif message["op"] == "parameterValues":
                self.parameter_replies[message.get("id", "")] = message["parameters"]

    def wait_for(self, predicate, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > end:
                return False
            self.pump(0.1)
        return True

    def request(self, op: str, request_id: str, timeout_s: float, **fields) -> list:
        self.send(op, id=request_id, **fields)
        assert self.wait_for(lambda: request_id in self.parameter_replies, timeout_s), f"no answer to {op}"
        return self.parameter_replies[request_id]


def _controller_kp(client, sub_id: int, after: float) -> list:
    """The controller's ``Kp`` in each diagnostics log message that arrived after ``after`` (monotonic s)."""
    found = []
    for arrival, _, data in client.messages.get(sub_id, []):
        text = data.decode("utf-8", "replace")
        if arrival > after and "controller_node" in text and "Kp=[" in text:
            found.append(json.loads("[" + text.split("Kp=[", 1)[1].split("]", 1)[0] + "]"))
    return found


def test_view_serves_scene_series_and_tunes_the_controller_through_its_parameters(node_processes, tmp_path):
    port = _free_port()
    for name in ("plant", "controller", "trajectory"):
        node_processes.start(name, parameters={"clock_mode": "lockstep", "trajectory.name": "sine_6",
                                               "diagnostics_period_s": 0.2}
                             | ({"use_sim_time": True} if name != "plant" else {}))
    node_processes.start_command("view", [*view_command(None), "-p", f"view.port:={port}"])
    client = ProtocolClient(f"ws://127.0.0.1:{port}", timeout_s=30)
    try:
        assert client.ws.subprotocol == SUBPROTOCOL
        assert client.wait_for(lambda: client.server_info is not None, 10)
        assert {"parameters", "time"} <= set(client.server_info["capabilities"])
        topics = [f"{NS}/{t}" for t in ("scene", "tracking_error", "slider_force", "loop_health", "log")]
        assert client.wait_for(lambda: all(t in client.channels for t in topics), 10), sorted(client.channels)
        assert client.channels[f"{NS}/scene"]["schemaName"] == "foxglove.SceneUpdate"
        ids = {topic: k for k, topic in enumerate(topics, start=1)}
        client.send("subscribe", subscriptions=[{"id": ids[t], "channelId": client.channels[t]["id"]} for t in topics])

        # The scene at >= 25 Hz of stamp time (simulated time: the server's clock follows it) and the error series.
        assert client.wait_for(lambda: len(client.messages.get(ids[f"{NS}/scene"], [])) >= 30, 60)
        client.pump(1.0)
        scene = client.messages[ids[f"{NS}/scene"]]
        span_s = (scene[-1][1] - scene[0][1]) * 1e-9
        assert (len(scene) - 1) / span_s >= 25.0, (len(scene), span_s)
        assert client.times and client.times[-1] >= scene[0][1]
        errors = [json.loads(d) for _, _, d in client.messages[ids[f"{NS}/tracking_error"]]]
        assert errors and {"x_mm", "y_mm", "z_mm", "norm_mm"} <= set(errors[-1])
        assert all(e["norm_mm"] < 50.0 for e in errors)

        # Parameters: the controller's, with read-only keys named so; Kp set through the node's service.
        listed = {p["name"]: p for p in client.request("getParameters", "all", 20, parameterNames=[])}
        assert listed[KP]["value"] == [78.0, 78.0, 78.0]
        assert f"{NS}/controller_node/clock_mode (read-only)" in listed
        reply = client.request("setParameters", "kp", 20, parameters=[{"name": KP, "value": [80.0, 78.0, 78.0],
                                                                     "type": "float64_array"}])
        assert reply == [{"name": KP, "type": "float64_array", "value": [80.0, 78.0, 78.0]}]
        log = ids[f"{NS}/log"]
        assert client.wait_for(lambda: [80.0, 78.0, 78.0] in _controller_kp(client, log, 0.0), 20)

        # A refused value (a negative gain) shows the node's reason, and the gains stay as they were.
        reply = client.request("setParameters", "bad", 20, parameters=[{"name": KP, "value": [-1.0, 78.0, 78.0],
                                                                      "type": "float64_array"}])
        assert reply == [{"name": KP, "type": "float64_array", "value": [80.0, 78.0, 78.0]}]
        refusals = [s for s in client.statuses if s["level"] == 2]
        assert refusals and "controller.ffopid.Kp" in refusals[-1]["message"], client.statuses
        assert "refused: " in refusals[-1]["message"] and "must be > 0" in refusals[-1]["message"]
        mark = time.monotonic()
        assert client.wait_for(lambda: len(_controller_kp(client, log, mark)) >= 3, 20)  # >= 2 periods later
        assert all(kp == [80.0, 78.0, 78.0] for kp in _controller_kp(client, log, mark))
    finally:
        client.ws.close()
    codes = node_processes.stop()
    assert codes["view"] == 0, node_processes.output("view")
