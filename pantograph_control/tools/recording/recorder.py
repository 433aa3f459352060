"""``BagRecorder``: the subscriptions, the spin thread and the bag writer thread."""

from __future__ import annotations

import atexit
import json
import os
import shutil
import threading
import time
from pathlib import Path
from typing import Mapping, Sequence

from pantograph_control.tools.recording.lost import (
    _STAMP_FIRST_TYPES,
    RecorderStats,
    _GapCounter,
    header_stamp_ns,
    plant_parameters,
    run_clock_mode,
)
from pantograph_control.tools.recording.parameters import _ParameterLog, _ParameterReader
from pantograph_control.tools.recording.topics import ARCHITECTURE_TOPICS, CONTROL_RATE_TOPICS, reader_qos, resolve_topics
from pantograph_control.tools.recording.writer import WriterThread, _message_class, _to_rosbags_qos


class BagRecorder:
    """Record topics to a rosbag2 (MCAP or sqlite3) from its own rclpy context and threads (docs/reproducing.md).

    ``topics`` are relative to ``namespace`` unless absolute (default :data:`ARCHITECTURE_TOPICS`;
    ``all_topics``: every other discovered one too); ``params_file`` is copied to ``params.yaml``; ``period_s``:
    the control period [s] by which lost samples of :data:`CONTROL_RATE_TOPICS` are counted (None: not counted);
    bag time ``stamp`` is ``"receive"`` or ``"header"``; the graph is polled every ``discovery_period_s`` [s];
    best-effort subscriptions keep ``depth`` messages (reliable ones all); ``known_topics``
    (``{topic: (type, QoSProfile)}``) are subscribed at :meth:`start`, before any publisher exists;
    ``custom_data`` goes into ``metadata.yaml`` (``pantograph.clock_mode`` also sets :meth:`clock_mode`);
    each node's parameter services are asked ``parameter_attempts`` times, ``parameter_timeout_s`` [s] each.
    """

    def __init__(self, bag_path, topics: Sequence[str] | None = None, *, all_topics: bool = False,
                 namespace: str = "/pantograph", params_file=None, storage: str = "mcap", stamp: str = "receive",
                 discovery_period_s: float = 0.2, domain_id: int | None = None, depth: int = 1000,
                 known_topics: Mapping[str, tuple] | None = None, custom_data: Mapping[str, str] | None = None,
                 period_s: float | None = None, parameter_timeout_s: float = 2.0, parameter_attempts: int = 3):
        if stamp not in ("receive", "header"):
            raise ValueError(f"stamp must be 'receive' or 'header', got {stamp!r}")
        if storage not in ("mcap", "sqlite3"):
            raise ValueError(f"storage must be 'mcap' or 'sqlite3', got {storage!r}")
        self.bag_path = Path(bag_path)
        self.topics = resolve_topics(ARCHITECTURE_TOPICS if topics is None else topics, namespace)
        self.all_topics = all_topics
        self.params_file = Path(params_file) if params_file else None
        self.storage = storage
        self.stamp = stamp
        self.discovery_period_s = discovery_period_s
        self.domain_id = domain_id
        self.depth = depth
        if period_s is not None and not period_s > 0:
            raise ValueError(f"period_s must be a positive control period [s], got {period_s!r}")
        self.period_s = period_s
        self.periodic_topics = set(resolve_topics(CONTROL_RATE_TOPICS, namespace))
        self.parameter_timeout_s = float(parameter_timeout_s)
        self.parameter_attempts = max(1, int(parameter_attempts))
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = self._parameter_thread = None  # the spin and parameter threads
        self._writer: WriterThread | None = None
        self._typestore = self._context = self._node = self._executor = None
        self._writing = self._closed = False
        self._error: BaseException | None = None  # of the spin thread
        self._subscriptions: dict[str, object] = {}
        self._counts: dict[str, int] = {}  # messages by topic; the samples of each control-rate topic:
        self._gaps: dict[str, _GapCounter] = {}
        self._skipped: dict[str, str] = {}  # topic -> why it is not recorded
        self._latest_stamp: dict[str, int] = {}
        self._matched: dict[str, int] = {}  # matched publishers by topic
        self._parameters = _ParameterLog()
        self.known_topics = {resolve_topics([t], namespace)[0]: v for t, v in (known_topics or {}).items()}
        self.custom_data = dict(custom_data or {})
        self.stats: RecorderStats | None = None

    def start(self) -> "BagRecorder":
        """Open the bag, create the node and start recording in background threads."""
        import rclpy
        from rclpy.signals import SignalHandlerOptions
        from rosbags.typesys import Stores, get_typestore

        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        custom = {"pantograph.bag_stamp": self.stamp}
        if self.params_file is not None:
            custom["pantograph.params_file"] = str(self.params_file.resolve())
        if self.period_s is not None:
            custom["pantograph.control_period_s"] = repr(float(self.period_s))
        custom.update({str(k): str(v) for k, v in self.custom_data.items()})
        self._writer = WriterThread(self.bag_path, self.storage, self._typestore, custom)
        if self._writer.error is not None:
            raise RuntimeError(f"cannot open the bag {self.bag_path}: {self._writer.error}") from self._writer.error
        self._writing = True
        atexit.register(self.stop)

        self._context = rclpy.Context()
        kwargs = {} if self.domain_id is None else {"domain_id": int(self.domain_id)}
        # No signal handlers of rclpy's own: they would shut down every context of the
        # process on SIGINT; the CLI (or the embedding program) decides when to stop.
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO, **kwargs)
        self._node = rclpy.create_node("pantograph_recorder", context=self._context, enable_rosout=False,
                                       start_parameter_services=False)
        self._executor = _make_executor(self._context)
        self._executor.add_node(self._node)
        for topic, (type_name, qos) in self.known_topics.items():
            self._subscribe(topic, [type_name], qos=qos)
        self._node.create_timer(self.discovery_period_s, self._discover)
        self._discover()
        self._thread = threading.Thread(target=self._spin, name="pantograph_recorder", daemon=True)
        self._thread.start()
        self._parameter_thread = threading.Thread(target=self._watch_parameters,
                                                  name="pantograph_recorder_parameters", daemon=True)
        self._parameter_thread.start()
        return self

    def _spin(self) -> None:
        try:
            while not self._stop.is_set() and self._context.ok():
                self._executor.spin_once(timeout_sec=0.05)
        except BaseException as exc:  # kept for stop() to re-raise in the caller's thread
            if not self._stop.is_set():
                self._error = exc

    def _drain(self, empty_spins: int = 5, max_s: float = 2.0) -> None:
        """Take the messages the middleware already delivered (reliable ones wait in the reader's queue).

        Done after ``empty_spins`` spins in a row took nothing; at most ``max_s`` [s].
        """
        if self._executor is None or self._error is not None or self._thread is None or self._thread.is_alive():
            return
        deadline, empty, taken = time.monotonic() + max_s, 0, self.message_count()
        while empty < empty_spins and time.monotonic() < deadline and self._context.ok():
            self._executor.spin_once(timeout_sec=0.01)
            now = self.message_count()
            empty, taken = (0, now) if now != taken else (empty + 1, taken)

    def wait_for_topics(self, topics: Sequence[str] | None = None, timeout_s: float = 10.0) -> bool:
        """Block until ``topics`` (default: all requested) are subscribed; False on timeout."""
        wanted = resolve_topics(topics, "") if topics is not None else self.topics
        return _poll(lambda: all(t in self._subscriptions for t in wanted), timeout_s)

    def message_count(self, topic: str | None = None) -> int:
        """Messages received so far (on ``topic``, or in total); all are written by :meth:`stop`."""
        with self._lock:
            if topic is None:
                return sum(self._counts.values())
            return self._counts.get(topic, 0)

    def clock_mode(self) -> str:
        """``lockstep`` or ``realtime``: the rule lost samples are counted by (:func:`.lost.run_clock_mode`)."""
        plant = plant_parameters(vars(self._parameters))
        with self._lock:
            counts = dict(self._counts)
        return run_clock_mode(self.custom_data.get("pantograph.clock_mode"), plant.get("clock_mode"), counts)

    def lost_counts(self) -> dict[str, int]:
        """Samples lost so far per control-rate topic (by :meth:`clock_mode`'s rule); final at :meth:`stop`."""
        mode = self.clock_mode()
        with self._lock:
            return {topic: gaps.lost(mode) for topic, gaps in self._gaps.items()}

    def matched_publishers(self, topic: str) -> int:
        """Publishers matched with our subscription of ``topic`` (absolute name)."""
        with self._lock:
            return self._matched.get(topic, 0)

    def wait_for_parameters(self, nodes: Sequence[str], timeout_s: float = 10.0) -> bool:
        """Block until the start parameters of ``nodes`` (full names) are recorded; False on timeout."""
        return _poll(lambda: all(name in self._parameters.at_start for name in nodes), timeout_s)

    def snapshot_parameters(self, timeout_s: float | None = None) -> dict:
        """Ask every node for its parameters now (``at_end``); ``{node: {name: value}}`` of those that answered."""
        if self._node is None or self._stop.is_set():
            return dict(self._parameters.at_end)
        self._parameters.at_end_taken = True
        names = sorted(set(self._graph_nodes()) | set(self._parameters.at_start))
        with _ParameterReader(self._context, timeout_s or self.parameter_timeout_s,
                              self.parameter_attempts) as reader:
            values, why = reader.read(names)
        self._parameters.at_end.update(values)
        self._parameters.unanswered.update({name: f"at the end: {reason}" for name, reason in why.items()})
        return dict(self._parameters.at_end)

    def latest_stamp_ns(self, topic: str) -> int | None:
        """Newest header stamp [ns] received on ``topic`` (absolute name), or None."""
        with self._lock:
            return self._latest_stamp.get(topic)

    def stop(self) -> RecorderStats:
        """Stop recording and close the bag properly; idempotent. Returns what was written."""
        if self._closed:
            return self.stats
        self._closed = True
        atexit.unregister(self.stop)
        if not self._parameters.at_end_taken:
            try:
                self.snapshot_parameters()
            except Exception as exc:  # parameters are a bonus; the bag matters more
                self._parameters.unanswered["*"] = f"could not read the nodes' parameters: {exc}"
        self._stop.set()
        for thread in (self._parameter_thread, self._thread):
            if thread is not None:
                thread.join(timeout=5.0)
        self._drain()
        try:
            if self._node is not None:
                for subscription in list(self._subscriptions.values()):
                    self._node.destroy_subscription(subscription)
                self._executor.remove_node(self._node)
                self._node.destroy_node()
            if self._executor is not None:
                self._executor.shutdown(timeout_sec=1.0)
        finally:
            if self._context is not None and self._context.ok():
                self._context.try_shutdown()
            mode = self.clock_mode()
            lost = self.lost_counts()
            with self._lock:
                self._writing = False
            if self._writer is not None:
                self._writer.close({} if self.period_s is None else {
                    "pantograph.lost_messages": json.dumps(lost, sort_keys=True),
                    "pantograph.lost_total": str(sum(lost.values()))})
            self._write_side_files()
        self.stats = RecorderStats(path=str(self.bag_path), message_counts=dict(self._counts),
                                   missing_topics=[t for t in self.topics if self._counts.get(t, 0) == 0],
                                   skipped_topics=dict(self._skipped), lost_counts=lost,
                                   clock_mode=mode if self.period_s is not None else None)
        error = self._error or (self._writer.error if self._writer is not None else None)
        if error is not None:
            raise RuntimeError(f"recorder thread failed: {error!r}") from error
        return self.stats

    def __enter__(self) -> "BagRecorder":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _discover(self) -> None:
        if self._stop.is_set():
            return
        for topic, types in self._node.get_topic_names_and_types():
            # Not /rosout and /parameter_events of every node (noise in a run's bag) unless asked for.
            wanted = topic in self.topics or (self.all_topics and topic not in ("/rosout", "/parameter_events"))
            if wanted and topic not in self._subscriptions and topic not in self._skipped:
                self._subscribe(topic, types)

    def _subscribe(self, topic: str, types: list[str], qos=None) -> None:
        if len(types) != 1:
            self._skipped[topic] = f"{len(types)} types on one topic: {types}"
            return
        type_name = types[0]
        if type_name not in self._typestore.fielddefs:
            self._skipped[topic] = f"type {type_name} unknown to the Jazzy typestore"
            return
        try:
            message_class = _message_class(type_name)
        except (ImportError, AttributeError, ValueError) as exc:
            self._skipped[topic] = f"cannot import {type_name}: {exc}"
            return
        offered = [qos] if qos is not None else [info.qos_profile for info in
                                                 self._node.get_publishers_info_by_topic(topic)]
        if not offered:
            return  # listed by a subscriber only: wait until someone publishes
        request = reader_qos(offered, self.depth)
        with self._lock:
            self._writer.connection(topic, type_name, [_to_rosbags_qos(q) for q in offered])
            self._counts.setdefault(topic, 0)
            if self.period_s is not None and topic in self.periodic_topics:
                self._gaps[topic] = _GapCounter(round(self.period_s * 1e9))
        use_header = self.stamp == "header"
        stamped = type_name in _STAMP_FIRST_TYPES
        gaps = self._gaps.get(topic)

        def on_message(data: bytes, topic=topic) -> None:
            stamp = time.time_ns()
            header = header_stamp_ns(data) if stamped else None
            if use_header and header is not None:
                stamp = header
            with self._lock:
                if not self._writing:
                    return
                self._writer.message(topic, stamp, data)
                self._counts[topic] += 1
                if header is not None:
                    self._latest_stamp[topic] = max(header, self._latest_stamp.get(topic, header))
                    if gaps is not None:
                        gaps.add(header)

        def on_matched(status, topic=topic) -> None:
            with self._lock:
                self._matched[topic] = int(status.current_count)

        from rclpy.event_handler import SubscriptionEventCallbacks

        self._subscriptions[topic] = self._node.create_subscription(
            message_class, topic, on_message, request, raw=True,
            event_callbacks=SubscriptionEventCallbacks(matched=on_matched))

    def _graph_nodes(self) -> list[str]:
        """Full names of the nodes in the graph, except the recorder's own."""
        return [f"{namespace.rstrip('/')}/{name}" for name, namespace in self._node.get_node_names_and_namespaces()
                if not name.startswith("pantograph_recorder")]

    def _watch_parameters(self) -> None:
        """Record each node's parameters when it appears (``at_start``), until stopped."""
        try:
            with _ParameterReader(self._context, self.parameter_timeout_s, self.parameter_attempts,
                                  stop=self._stop) as reader:
                while not self._stop.wait(self.discovery_period_s):
                    new = [name for name in self._graph_nodes()
                           if name not in self._parameters.at_start and name not in self._parameters.unanswered]
                    if not new:
                        continue
                    values, why = reader.read(new)
                    self._parameters.at_start.update(values)
                    if not self._stop.is_set():  # services not discovered yet: asked again at the next poll
                        self._parameters.unanswered.update(
                            {name: f"at the start: {reason}" for name, reason in why.items()
                             if reason != "offers no parameter services"})
        except Exception as exc:  # parameters are a bonus; the bag matters more
            self._parameters.unanswered["*"] = f"could not read the nodes' parameters: {exc}"

    def _write_side_files(self) -> None:
        import yaml

        if not self.bag_path.is_dir():
            return
        if self.params_file is not None and self.params_file.is_file():
            shutil.copyfile(self.params_file, self.bag_path / "params.yaml")
        record = self._parameters.as_dict()
        if record:
            (self.bag_path / "effective_parameters.yaml").write_text(yaml.safe_dump(record, sort_keys=True),
                                                                     encoding="utf-8")


def _poll(done, timeout_s: float) -> bool:
    """Wait until ``done()`` [every 20 ms]; False after ``timeout_s`` [s]."""
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.02)
    return True


def _make_executor(context):
    """rclpy's EventsExecutor if available, else (or if ``$PANTOGRAPH_RECORDER_EXECUTOR=single``) the
    SingleThreadedExecutor."""
    from rclpy.executors import SingleThreadedExecutor

    if os.environ.get("PANTOGRAPH_RECORDER_EXECUTOR", "events") != "single":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor(context=context)
        except (ImportError, AttributeError, TypeError):
            pass
    return SingleThreadedExecutor(context=context)
