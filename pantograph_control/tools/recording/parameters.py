"""Parameter snapshots: every node's parameters at the start and end of a recording."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Sequence

from pantograph_sim.foxglove_view import ParameterMap


@dataclass
class _ParameterLog:
    """Parameters of each node at its start and at the end of the recording, and who never answered."""

    at_start: dict = field(default_factory=dict)
    at_end: dict = field(default_factory=dict)
    unanswered: dict = field(default_factory=dict)
    at_end_taken: bool = False

    def changed(self) -> dict:
        """``{node: {name: {"at_start": v0, "at_end": v1}}}`` of the values that differ."""
        out = {}
        for node, end in self.at_end.items():
            start = self.at_start.get(node, {})
            diff = {name: {"at_start": start.get(name), "at_end": value}
                    for name, value in end.items() if name in start and start[name] != value}
            if diff:
                out[node] = diff
        return out

    def as_dict(self) -> dict:
        if not (self.at_start or self.at_end or self.unanswered):
            return {}
        # A node that answered once is not "unanswered"; only say what is really missing.
        unanswered = {node: why for node, why in self.unanswered.items()
                      if not (why.startswith("at the start") and node in self.at_end)
                      and not (why.startswith("at the end") and node in self.at_start and node in self.at_end)}
        return {"at_start": self.at_start, "at_end": self.at_end, "changed": self.changed(),
                "unanswered": unanswered}


class _ParameterReader:
    """Reads nodes' parameters through their services, from a node and executor of its own (spun by the caller);
    each node is asked ``attempts`` times, each waiting up to ``timeout_s`` [s] for the services and answers."""

    def __init__(self, context, timeout_s: float, attempts: int, stop: threading.Event | None = None):
        self.context, self.timeout_s, self.attempts, self.stop = context, timeout_s, attempts, stop

    def __enter__(self) -> "_ParameterReader":
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.node = rclpy.create_node(
            f"pantograph_recorder_parameters_{threading.get_ident() % 100000}", context=self.context,
            enable_rosout=False, start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        return self

    def __exit__(self, *exc) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown(timeout_sec=0.5)

    def read(self, names: Sequence[str]) -> tuple[dict, dict]:
        """``({node: {name: value}}, {node: reason})`` of the nodes ``names`` (full names), all asked at once."""
        from rcl_interfaces.srv import GetParameters, ListParameters
        from rclpy.parameter import parameter_value_to_python

        offered = {service for service, _ in self.node.get_service_names_and_types()}
        silent = [name for name in names if f"{name}/list_parameters" not in offered]
        names = [name for name in names if name not in silent]
        clients = {name: (self.node.create_client(ListParameters, f"{name}/list_parameters"),
                          self.node.create_client(GetParameters, f"{name}/get_parameters")) for name in names}
        values: dict = {}
        why = {name: "no attempt" for name in names}

        def missed(asked, answered, what: str) -> None:
            why.update({name: f"{what} within {self.timeout_s:g} s ({attempt} attempts)"
                        for name in set(asked) - set(answered)})

        try:
            for attempt in range(1, self.attempts + 1):
                pending = [name for name in names if name not in values]
                if not pending or self._stopped():
                    break
                ready = [name for name in pending if self._spin_until(
                    lambda c=clients[name]: c[0].service_is_ready() and c[1].service_is_ready())]
                missed(pending, ready, "parameter services not available")
                listed = self._answers({name: clients[name][0].call_async(ListParameters.Request())
                                        for name in ready})
                missed(ready, listed, "no answer from list_parameters")
                requested = {name: list(result.result.names) for name, result in listed.items()}
                got = self._answers({name: clients[name][1].call_async(GetParameters.Request(names=wanted))
                                     for name, wanted in requested.items()})
                missed(requested, got, "no answer from get_parameters")
                for name, result in got.items():
                    values[name] = {n: ParameterMap.to_foxglove(parameter_value_to_python(v))
                                    for n, v in zip(requested[name], result.values)}
        finally:
            for lister, getter in clients.values():
                self.node.destroy_client(lister)
                self.node.destroy_client(getter)
        if self._stopped():
            why = {name: "recording stopped before it answered" for name in why}
        why.update({name: "offers no parameter services" for name in silent})
        return values, {name: reason for name, reason in why.items() if name not in values}

    def _stopped(self) -> bool:
        return self.stop is not None and self.stop.is_set()

    def _spin_until(self, done) -> bool:
        """Spin until ``done()``; False after ``timeout_s`` [s] or once stopped."""
        deadline = time.monotonic() + self.timeout_s
        while not done():
            if time.monotonic() > deadline or self._stopped():
                return False
            self.executor.spin_once(timeout_sec=0.02)
        return True

    def _answers(self, futures: dict) -> dict:
        """Spin until every future is done (or the timeout); the results of the done ones."""
        self._spin_until(lambda: all(f.done() for f in futures.values()))
        for future in futures.values():
            if not future.done():
                future.cancel()
        return {name: f.result() for name, f in futures.items() if f.done() and f.result() is not None}
