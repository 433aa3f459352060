"""Record the pantograph's topics to a standard rosbag2 (MCAP storage), with the run's parameters.

The bag is what ``ros2 bag record -s mcap`` writes in Jazzy: a directory with
``metadata.yaml`` (rosbag2 version 9) and ``<name>.mcap`` whose schemas embed
the full message definitions, so ``ros2 bag info/play``, Foxglove, the ``mcap``
tools and ``rosbags`` all read it. Writing is done by ``rosbags`` (no rosbag2
needed); the messages are taken from rclpy subscriptions created with
``raw=True``, so the serialized CDR bytes are written exactly as received,
never deserialized and serialized again.

Beside ``metadata.yaml`` the bag directory also holds

* ``params.yaml``: a copy of the parameter file of the run (``--params-file``);
* ``effective_parameters.yaml``: the parameters each node reported through its
  parameter services when it appeared (``at_start``) and when the recording
  stopped (``at_end``), what changed between the two (``changed``), and the nodes
  that never answered (``unanswered``, with the reason). Each node is asked with
  a timeout and retries, from a thread and node of its own, so a slow or dead
  node delays only its own entry.

Metadata: ``ros_distro`` is the distro of the message definitions (``jazzy``),
as rosbag2 writes it. ``custom_data`` holds ``pantograph.lost_messages`` (JSON
``{topic: count}``) and ``pantograph.lost_total``: the samples of the
control-rate topics that never reached the recorder, counted from gaps in their
header stamps against the control period (``period_s``: the parameter file's
``rates.control_hz``). A lockstep run records none; a real-time run (best effort,
depth 1) may, and says so.

Timestamps
    ``stamp="receive"`` (default, as ``ros2 bag record``): the recorder's
    wall-clock receive time [ns since epoch]. ``stamp="header"``: the message's
    own ``header.stamp`` (or ``clock`` of ``rosgraph_msgs/Clock``), read from
    the first 8 bytes of the CDR payload without deserializing (both are the
    first field of their message, so they sit right after the 4-byte
    encapsulation header); messages without such a stamp fall back to the
    receive time. Header time is deterministic in lockstep (simulated time),
    receive time is what a replay in real time needs. Caveat: with ``header``, topics
    stamped by different clocks (``/diagnostics`` is stamped with wall time even
    in lockstep) make the bag's start and duration span both clocks; the
    experiment therefore records with receive time and reads the header stamps.

QoS
    Like rosbag2's QoS adaptation: a topic is subscribed only once it has a
    publisher (its type is needed), with *reliable, keep all* if every publisher then
    offers reliable and *best effort* (depth ``depth``) otherwise (a best-effort reader matches
    both kinds of writer, a reliable one would not match a best-effort writer),
    and *transient local* if every publisher offers transient local (so the
    latched ``trajectory`` window is received even if it was published before
    the recorder joined; a transient-local reader would not match a volatile
    writer). A reliable reader keeps all: a keep-last reader history drops what
    the callback has not taken yet. The publishers' offered profiles
    are stored per topic in the bag's metadata (``offered_qos_profiles``), as
    rosbag2 does, so a replay can offer the same QoS.

Threads
    The subscriptions' callbacks (rclpy's C++ EventsExecutor when available, for
    its low overhead per message) only queue the serialized message; one writer
    thread owns the rosbags writer from open to close (sqlite3 objects must stay in
    the thread that made them) and does all the disk work.

Shutdown
    SIGINT, SIGTERM and ``--duration`` all end in :meth:`BagRecorder.stop`,
    which stops the subscriptions and closes the bag (writes the MCAP summary
    and ``metadata.yaml``). ``atexit`` closes it too if the process leaves in
    another way. Only SIGKILL or a power loss can leave an unclosed bag: its
    messages up to the last complete MCAP chunk (1 MiB) can then be recovered
    with ``pantograph_record --recover BAG`` (rewritten into a new, complete bag).
"""

from __future__ import annotations

import argparse
import atexit
import functools
import importlib
import json
import os
import queue
import shutil
import signal
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

__all__ = [
    "ARCHITECTURE_TOPICS",
    "CONTROL_RATE_TOPICS",
    "ROS_DISTRO",
    "BagRecorder",
    "bag_writer",
    "RecorderStats",
    "recover_bag",
    "architecture_subscriptions",
    "main",
]

#: Every topic of docs/architecture.md, relative to the namespace (absolute ones start with '/').
ARCHITECTURE_TOPICS = (
    "joint_states",
    "end_effector",
    "force_command",
    "trajectory",
    "desired_end_effector",
    "actual_end_effector",
    "tracking_error",
    "markers",
    "/diagnostics",
    "/clock",
)

#: Topics published once per control period; their header-stamp gaps are counted as lost samples.
CONTROL_RATE_TOPICS = (
    "joint_states",
    "end_effector",
    "force_command",
    "desired_end_effector",
    "actual_end_effector",
    "tracking_error",
    "/clock",
)

#: The distro of the message definitions (the rosbags typestore used), written as rosbag2 does.
ROS_DISTRO = "jazzy"

# Message types whose first field is a builtin_interfaces/Time (a std_msgs/Header starts with one).
_STAMP_FIRST_TYPES = {
    "sensor_msgs/msg/JointState",
    "geometry_msgs/msg/PointStamped",
    "geometry_msgs/msg/Vector3Stamped",
    "trajectory_msgs/msg/JointTrajectory",
    "diagnostic_msgs/msg/DiagnosticArray",
    "rosgraph_msgs/msg/Clock",
    "std_msgs/msg/Header",
}


def instance_topics(namespace: str, known: dict | None = None) -> tuple[list[str], dict | None]:
    """The architecture's topics (and ``known`` subscriptions) of the instance in ``namespace``.

    As the launchers remap them: in the default ``/pantograph`` the clock and the diagnostics
    are the global ``/clock`` and ``/diagnostics``; an instance in another namespace has them inside it.
    """
    if namespace.strip("/") == "pantograph":
        return list(ARCHITECTURE_TOPICS), known
    inside = lambda topic: topic.lstrip("/") if topic in ("/clock", "/diagnostics") else topic  # noqa: E731
    return [inside(t) for t in ARCHITECTURE_TOPICS], ({inside(k): v for k, v in known.items()} if known else known)


def resolve_topics(topics: Iterable[str], namespace: str = "/pantograph") -> list[str]:
    """Absolute topic names: relative names are put under ``namespace``."""
    namespace = "/" + namespace.strip("/") if namespace.strip("/") else ""
    resolved = []
    for topic in topics:
        name = topic if topic.startswith("/") else f"{namespace}/{topic}"
        if name not in resolved:
            resolved.append(name)
    return resolved


def header_stamp_ns(data: bytes | memoryview) -> int | None:
    """``sec * 1e9 + nanosec`` of a CDR message whose first field is a Time, or None.

    CDR starts with a 4-byte encapsulation header (``00 01`` little endian,
    ``00 00`` big endian), then ``int32 sec, uint32 nanosec``.
    """
    if len(data) < 12:
        return None
    kind = bytes(data[0:2])
    if kind == b"\x00\x01":
        sec, nsec = struct.unpack_from("<iI", data, 4)
    elif kind == b"\x00\x00":
        sec, nsec = struct.unpack_from(">iI", data, 4)
    else:
        return None
    return int(sec) * 1_000_000_000 + int(nsec)


def _message_class(type_name: str):
    """The rclpy message class of ``pkg/msg/Name`` (imported from ``pkg.msg``)."""
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def _to_rosbags_qos(profile):
    """rclpy QoSProfile -> rosbags Qos (for the metadata's offered_qos_profiles)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    def duration(value) -> QosTime:
        ns = int(getattr(value, "nanoseconds", 0))
        # rclpy reports "infinite" as a huge value; rosbag2 writes 2147483647/4294967295 for it.
        if ns >= 2**63 - 1 or ns < 0:
            return QosTime(2147483647, 4294967295)
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)

    def enum(cls, value):
        try:
            return cls[value.name]
        except KeyError:
            return cls.UNKNOWN

    return Qos(
        history=enum(QosHistory, profile.history),
        depth=int(profile.depth),
        reliability=enum(QosReliability, profile.reliability),
        durability=enum(QosDurability, profile.durability),
        deadline=duration(profile.deadline),
        lifespan=duration(profile.lifespan),
        liveliness=enum(QosLiveliness, profile.liveliness),
        liveliness_lease_duration=duration(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def bag_writer(path, storage: str = "mcap"):
    """A rosbags ``Writer`` (rosbag2 version 9) whose metadata names the ROS distro as rosbag2 does.

    rosbags writes ``ros_distro: rosbags``; rosbag2 writes the distro of the
    message definitions. The returned writer writes :data:`ROS_DISTRO` in
    ``metadata.yaml``, in the metadata stored inside the bag and (sqlite3) in
    the ``schema`` table.
    """
    from rosbags.rosbag2 import StoragePlugin

    if storage not in ("mcap", "sqlite3"):
        raise ValueError(f"storage must be 'mcap' or 'sqlite3', got {storage!r}")
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    return _bag_writer_class()(Path(path), version=9, storage_plugin=plugin)


def _with_distro(text: str) -> str:
    return text.replace("ros_distro: rosbags", f"ros_distro: {ROS_DISTRO}")


@functools.lru_cache(maxsize=None)
def _bag_writer_class():
    """The Writer subclass, built on first use so that importing this module needs no rosbags."""
    from rosbags.rosbag2 import Writer

    class _BagWriter(Writer):
        """rosbags' Writer that records :data:`ROS_DISTRO` instead of ``rosbags``."""

        def close(self) -> None:
            storage = self.storage
            close_storage = storage.close

            def close_with_distro(version, metadata):
                cursor = getattr(storage, "cursor", None)
                if cursor is not None:  # sqlite3: the schema table names the distro too
                    cursor.execute("UPDATE schema SET ros_distro = ?", (ROS_DISTRO,))
                close_storage(version, _with_distro(metadata))

            storage.close = close_with_distro
            super().close()
            self.metapath.write_text(_with_distro(self.metapath.read_text("utf8")), "utf8")

    return _BagWriter


@dataclass
class RecorderStats:
    """What a recording holds: messages per topic, what was lost, and topics asked for but never seen.

    ``lost_counts`` are samples of the control-rate topics missing between the
    first and last stamp received (gaps in the header stamps against the control
    period); empty when the period is unknown.
    """

    path: str
    message_counts: dict[str, int] = field(default_factory=dict)
    missing_topics: list[str] = field(default_factory=list)
    skipped_topics: dict[str, str] = field(default_factory=dict)
    lost_counts: dict[str, int] = field(default_factory=dict)

    @property
    def total(self) -> int:
        """Total number of messages written."""
        return sum(self.message_counts.values())

    @property
    def lost_total(self) -> int:
        """Total number of samples lost on the control-rate topics."""
        return sum(self.lost_counts.values())


def own_period_ns(step_ns: int, control_period_ns: int) -> int:
    """A stream's own period [ns]: its smallest stamp step as a whole number (>= 1) of control periods.

    A topic published every ``n``-th control period (the controller's
    ``monitor_decimation``) is checked against ``n`` periods, not one.
    """
    return max(1, round(step_ns / control_period_ns)) * control_period_ns


class _GapCounter:
    """Samples missing from a stream on its own period's grid, in O(1) memory.

    A stamp at or before the newest one seen (a re-sent state) is not a new
    sample. The stream's period is its smallest step between new stamps, as a
    whole number of control periods (:func:`own_period_ns`); what is missing
    is the grid from the first to the newest stamp minus the samples received.
    """

    def __init__(self, period_ns: int):
        self.period_ns = int(period_ns)
        self.first_ns: int | None = None
        self.newest_ns: int | None = None
        self.samples = 0
        self.step_ns: int | None = None

    def add(self, stamp_ns: int) -> None:
        if self.newest_ns is not None and stamp_ns <= self.newest_ns:
            return
        if self.newest_ns is None:
            self.first_ns = stamp_ns
        else:
            step = stamp_ns - self.newest_ns
            self.step_ns = step if self.step_ns is None else min(self.step_ns, step)
        self.newest_ns = stamp_ns
        self.samples += 1

    @property
    def lost(self) -> int:
        """Grid points between the first and newest stamp that never arrived."""
        if self.step_ns is None:
            return 0
        own = own_period_ns(self.step_ns, self.period_ns)
        return max(0, round((self.newest_ns - self.first_ns) / own) + 1 - self.samples)


class BagRecorder:
    """Record topics to a rosbag2 (MCAP or sqlite3) from its own rclpy context and threads.

    Parameters
    ----------
    bag_path : str or Path
        Bag directory to create (must not exist).
    topics : sequence of str, optional
        Topics to record, relative to ``namespace`` unless absolute. Default:
        every topic of docs/architecture.md (:data:`ARCHITECTURE_TOPICS`).
    all_topics : bool
        Also record every other topic discovered while running.
    namespace : str
        Namespace of the relative topic names.
    params_file : str or Path, optional
        Parameter file of the run, copied to ``params.yaml`` in the bag; its
        ``rates.control_hz`` gives ``period_s`` when that is not given.
    storage : {"mcap", "sqlite3"}
        rosbag2 storage plugin.
    stamp : {"receive", "header"}
        Bag timestamp of each message (see the module docs).
    discovery_period_s : float
        How often the graph is polled for new topics, publishers and nodes [s].
    domain_id : int, optional
        ROS domain of the recorder's context (default: ``$ROS_DOMAIN_ID``).
    depth : int
        History depth of the best-effort subscriptions (reliable ones keep all).
    known_topics : mapping, optional
        ``{topic: (type_name, QoSProfile)}`` subscribed at :meth:`start`, before
        any publisher exists (relative names are put under ``namespace``). For
        runs whose first messages matter (lockstep starts at once): the
        subscription is matched while the publishers are created, instead of
        at the next discovery poll. The QoS must be compatible with the
        publishers' (e.g. ``pantograph_control.nodes.qos.topic_qos``); the
        offered profiles are then unknown and the requested one is stored.
    custom_data : mapping, optional
        Extra ``custom_data`` entries of ``metadata.yaml`` (strings).
    period_s : float, optional
        Control period [s] of :data:`CONTROL_RATE_TOPICS`, to count lost samples.
    parameter_timeout_s, parameter_attempts : float, int
        Each node's parameter services are asked ``parameter_attempts`` times,
        each time waiting up to ``parameter_timeout_s`` [s] for an answer.

    Notes
    -----
    Its rclpy context is private, so it can run beside other nodes of the same
    process (the experiment, a test) without touching their context. The spin
    thread only queues messages; the writer thread writes them; :meth:`stop`
    drains the queue and joins both before the bag is closed.
    """

    def __init__(
        self,
        bag_path,
        topics: Sequence[str] | None = None,
        *,
        all_topics: bool = False,
        namespace: str = "/pantograph",
        params_file=None,
        storage: str = "mcap",
        stamp: str = "receive",
        discovery_period_s: float = 0.2,
        domain_id: int | None = None,
        depth: int = 1000,
        known_topics: Mapping[str, tuple] | None = None,
        custom_data: Mapping[str, str] | None = None,
        period_s: float | None = None,
        parameter_timeout_s: float = 2.0,
        parameter_attempts: int = 3,
    ):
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
        if period_s is None and self.params_file is not None:
            period_s = _control_period_s(self.params_file)
        if period_s is not None and not period_s > 0:
            raise ValueError(f"period_s must be a positive control period [s], got {period_s!r}")
        self.period_s = period_s
        self.periodic_topics = set(resolve_topics(CONTROL_RATE_TOPICS, namespace))
        self.parameter_timeout_s = float(parameter_timeout_s)
        self.parameter_attempts = max(1, int(parameter_attempts))
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._writer_thread: threading.Thread | None = None
        self._parameter_thread: threading.Thread | None = None
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._writer_ready = threading.Event()
        self._writing = False
        self._typestore = None
        self._context = None
        self._node = None
        self._executor = None
        self._subscriptions: dict[str, object] = {}
        self._counts: dict[str, int] = {}
        self._gaps: dict[str, _GapCounter] = {}
        self._skipped: dict[str, str] = {}
        self._error: BaseException | None = None
        self._closed = False
        self._latest_stamp: dict[str, int] = {}
        self._matched: dict[str, int] = {}
        self._parameters = _ParameterLog()
        self.known_topics = {resolve_topics([t], namespace)[0]: v for t, v in (known_topics or {}).items()}
        self.custom_data = dict(custom_data or {})
        self.stats: RecorderStats | None = None

    # ------------------------------------------------------------- lifecycle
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
        self._writer_thread = threading.Thread(target=self._write_loop, args=(custom,),
                                               name="pantograph_recorder_writer", daemon=True)
        self._writer_thread.start()
        self._writer_ready.wait()
        if self._error is not None:
            raise RuntimeError(f"cannot open the bag {self.bag_path}: {self._error}") from self._error
        self._writing = True
        atexit.register(self.stop)

        self._context = rclpy.Context()
        kwargs = {} if self.domain_id is None else {"domain_id": int(self.domain_id)}
        # No signal handlers of rclpy's own: they would shut down every context of the
        # process on SIGINT; the CLI (or the embedding program) decides when to stop.
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO, **kwargs)
        self._node = rclpy.create_node(
            "pantograph_recorder", context=self._context, enable_rosout=False,
            start_parameter_services=False,
        )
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

    def _write_loop(self, custom: dict) -> None:
        """The writer thread: open the bag, apply queued operations in order, close it."""
        try:
            writer = bag_writer(self.bag_path, self.storage)
            writer.open()
            for key, value in custom.items():
                writer.set_custom_data(key, value)
        except BaseException as exc:
            self._error = exc
            self._writer_ready.set()
            return
        self._writer_ready.set()
        connections = {}
        try:
            while True:
                operation = self._queue.get()
                if operation[0] == "message":
                    _, topic, stamp, data = operation
                    writer.write(connections[topic], stamp, data)
                elif operation[0] == "connection":
                    _, topic, type_name, offered = operation
                    connections[topic] = writer.add_connection(
                        topic, type_name, typestore=self._typestore, offered_qos_profiles=offered)
                elif operation[0] == "close":
                    for key, value in operation[1].items():
                        writer.set_custom_data(key, value)
                    break
        except BaseException as exc:
            self._error = exc
        finally:
            writer.close()

    def wait_for_topics(self, topics: Sequence[str] | None = None, timeout_s: float = 10.0) -> bool:
        """Block until ``topics`` (default: all requested) are subscribed; False on timeout."""
        wanted = resolve_topics(topics, "") if topics is not None else self.topics
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if all(t in self._subscriptions for t in wanted):
                    return True
            time.sleep(0.02)
        return False

    def message_count(self, topic: str | None = None) -> int:
        """Messages received so far (on ``topic``, or in total); all are written by :meth:`stop`."""
        with self._lock:
            if topic is None:
                return sum(self._counts.values())
            return self._counts.get(topic, 0)

    def lost_counts(self) -> dict[str, int]:
        """Samples lost so far per control-rate topic (gaps in the header stamps)."""
        with self._lock:
            return {topic: gaps.lost for topic, gaps in self._gaps.items()}

    def matched_publishers(self, topic: str) -> int:
        """Publishers currently matched with our subscription of ``topic`` (absolute name).

        A publisher that is matched delivers what it publishes from then on: wait
        for it before starting a source whose first messages must be recorded.
        """
        with self._lock:
            return self._matched.get(topic, 0)

    def wait_for_parameters(self, nodes: Sequence[str], timeout_s: float = 10.0) -> bool:
        """Block until the start parameters of ``nodes`` (full names) are recorded; False on timeout."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(name in self._parameters.at_start for name in nodes):
                return True
            time.sleep(0.02)
        return False

    def snapshot_parameters(self, timeout_s: float | None = None) -> dict:
        """Ask every node in the graph for its parameters now: the ``at_end`` record.

        Call it while the recorded nodes are still running (:meth:`stop` does it
        too when it was not done, but by then the nodes may be gone). Returns
        ``{node: {name: value}}`` of the nodes that answered.
        """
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
        try:
            atexit.unregister(self.stop)
        except Exception:
            pass
        if not self._parameters.at_end_taken:
            try:
                self.snapshot_parameters()
            except Exception as exc:  # parameters are a bonus; the bag matters more
                self._parameters.unanswered["*"] = f"could not read the nodes' parameters: {exc}"
        self._stop.set()
        for thread in (self._parameter_thread, self._thread):
            if thread is not None:
                thread.join(timeout=5.0)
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
            lost = self.lost_counts()
            with self._lock:
                self._writing = False
            if self._writer_thread is not None and self._writer_thread.is_alive():
                custom = {}
                if self.period_s is not None:
                    custom = {"pantograph.lost_messages": json.dumps(lost, sort_keys=True),
                              "pantograph.lost_total": str(sum(lost.values()))}
                self._queue.put(("close", custom))
                self._writer_thread.join()
            self._write_side_files()
        missing = [t for t in self.topics if self._counts.get(t, 0) == 0]
        self.stats = RecorderStats(
            path=str(self.bag_path),
            message_counts=dict(self._counts),
            missing_topics=missing,
            skipped_topics=dict(self._skipped),
            lost_counts=lost,
        )
        if self._error is not None:
            raise RuntimeError(f"recorder thread failed: {self._error!r}") from self._error
        return self.stats

    def __enter__(self) -> "BagRecorder":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------- discovery
    def _discover(self) -> None:
        if self._stop.is_set():
            return
        for topic, types in self._node.get_topic_names_and_types():
            if topic in self._subscriptions or topic in self._skipped:
                continue
            if topic not in self.topics and not self.all_topics:
                continue
            # Every node's log and parameter-event streams: noise in a run's bag unless asked for.
            if topic in ("/rosout", "/parameter_events") and topic not in self.topics:
                continue
            self._subscribe(topic, types)

    def _subscribe(self, topic: str, types: list[str], qos=None) -> None:
        from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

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
        if qos is None:
            publishers = self._node.get_publishers_info_by_topic(topic)
            if not publishers:
                return  # listed by a subscriber only: wait until someone publishes
            offered = [info.qos_profile for info in publishers]
            reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
            latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        else:
            offered = [qos]
            reliable = qos.reliability == ReliabilityPolicy.RELIABLE
            latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        request = _reader_qos(reliable, latched, self.depth)
        with self._lock:
            self._queue.put(("connection", topic, type_name, [_to_rosbags_qos(q) for q in offered]))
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
                self._queue.put(("message", topic, stamp, data))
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
            event_callbacks=SubscriptionEventCallbacks(matched=on_matched),
        )

    # ------------------------------------------------------------ parameters
    def _graph_nodes(self) -> list[str]:
        """Full names of the nodes in the graph, except the recorder's own."""
        names = []
        for name, namespace in self._node.get_node_names_and_namespaces():
            if name.startswith("pantograph_recorder"):
                continue
            names.append(f"{namespace.rstrip('/')}/{name}")
        return names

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
            with open(self.bag_path / "effective_parameters.yaml", "w", encoding="utf-8") as stream:
                yaml.safe_dump(record, stream, sort_keys=True)


def _reader_qos(reliable: bool, latched: bool, depth: int):
    """The recorder's request: reliable keeps all (nothing dropped before the callback), best effort ``depth``."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if reliable else HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _control_period_s(params_file: Path) -> float | None:
    """``1 / rates.control_hz`` of a parameter file [s], or None if it has none."""
    from pantograph_control.core.config import read_parameter_file

    try:
        rate = read_parameter_file(params_file).get("rates", {}).get("control_hz")
    except Exception:  # an unreadable file is reported when it is copied, not here
        return None
    return 1.0 / float(rate) if rate else None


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
    """Reads nodes' parameters through their services from a node and executor of its own.

    Its own node, spun only by the calling thread, so the answers never depend on
    the recording's executor; each node is asked ``attempts`` times, each waiting
    up to ``timeout_s`` [s] for the services and then for each answer.
    """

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
        """``({node: {name: value}}, {node: reason})`` of the nodes ``names`` (full names).

        All nodes are asked at once, so a node that never answers costs its
        timeout once, not once per node.
        """
        from rcl_interfaces.srv import GetParameters, ListParameters
        from rclpy.parameter import parameter_value_to_python

        offered = {service for service, _ in self.node.get_service_names_and_types()}
        silent = [name for name in names if f"{name}/list_parameters" not in offered]
        names = [name for name in names if name not in silent]
        clients = {name: (self.node.create_client(ListParameters, f"{name}/list_parameters"),
                          self.node.create_client(GetParameters, f"{name}/get_parameters")) for name in names}
        values: dict = {}
        why = {name: "no attempt" for name in names}
        try:
            for attempt in range(1, self.attempts + 1):
                pending = [name for name in names if name not in values]
                if not pending or self._stopped():
                    break
                ready = [name for name in pending if self._services_ready(*clients[name])]
                for name in set(pending) - set(ready):
                    why[name] = f"parameter services not available within {self.timeout_s:g} s ({attempt} attempts)"
                listed = self._answers({name: clients[name][0].call_async(ListParameters.Request())
                                        for name in ready})
                for name in set(ready) - set(listed):
                    why[name] = f"no answer from list_parameters within {self.timeout_s:g} s ({attempt} attempts)"
                requested = {name: list(result.result.names) for name, result in listed.items()}
                got = self._answers({name: clients[name][1].call_async(GetParameters.Request(names=wanted))
                                     for name, wanted in requested.items()})
                for name in set(requested) - set(got):
                    why[name] = f"no answer from get_parameters within {self.timeout_s:g} s ({attempt} attempts)"
                for name, result in got.items():
                    values[name] = {n: _plain(parameter_value_to_python(v))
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

    def _services_ready(self, lister, getter) -> bool:
        deadline = time.monotonic() + self.timeout_s
        while not (lister.service_is_ready() and getter.service_is_ready()):
            if time.monotonic() > deadline or self._stopped():
                return False
            self.executor.spin_once(timeout_sec=0.02)
        return True

    def _answers(self, futures: dict) -> dict:
        """Spin until every future is done (or the timeout); the results of the done ones."""
        deadline = time.monotonic() + self.timeout_s
        while not all(f.done() for f in futures.values()):
            if time.monotonic() > deadline or self._stopped():
                break
            self.executor.spin_once(timeout_sec=0.02)
        for future in futures.values():
            if not future.done():
                future.cancel()
        return {name: f.result() for name, f in futures.items() if f.done() and f.result() is not None}


def _make_executor(context):
    """rclpy's C++ EventsExecutor when available (several times less overhead per message,
    so fewer lockstep samples overwritten in a KEEP_LAST writer's history before we take
    them), else the SingleThreadedExecutor. ``$PANTOGRAPH_RECORDER_EXECUTOR=single`` forces the latter."""
    from rclpy.executors import SingleThreadedExecutor

    if os.environ.get("PANTOGRAPH_RECORDER_EXECUTOR", "events") != "single":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor(context=context)
        except (ImportError, AttributeError, TypeError):
            pass
    return SingleThreadedExecutor(context=context)


def _plain(value):
    """Parameter values as plain YAML-able Python (arrays become lists)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def architecture_subscriptions(clock_mode: str) -> dict[str, tuple]:
    """``{topic: (type, QoS)}`` of every topic of docs/architecture.md in ``clock_mode``.

    The QoS are the nodes' own (:mod:`pantograph_control.nodes.qos`), so the
    subscriptions match before the first message is published.
    """
    from pantograph_control.nodes.qos import topic_qos

    qos = topic_qos(clock_mode)
    known = {
        "joint_states": ("sensor_msgs/msg/JointState", qos.joint_states),
        "end_effector": ("geometry_msgs/msg/PointStamped", qos.end_effector),
        "force_command": ("sensor_msgs/msg/JointState", qos.force_command),
        "trajectory": ("trajectory_msgs/msg/JointTrajectory", qos.trajectory),
        "desired_end_effector": ("geometry_msgs/msg/PointStamped", qos.monitor),
        "actual_end_effector": ("geometry_msgs/msg/PointStamped", qos.monitor),
        "tracking_error": ("geometry_msgs/msg/Vector3Stamped", qos.monitor),
        "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", qos.diagnostics),
    }
    if clock_mode == "lockstep":
        known["/clock"] = ("rosgraph_msgs/msg/Clock", qos.clock)
    return known


# ---------------------------------------------------------------- recovery
def recover_bag(broken, output) -> int:
    """Rewrite the readable part of an unclosed MCAP bag into a new, complete bag.

    The MCAP file of a recorder killed with SIGKILL has no summary and its
    directory no ``metadata.yaml``; its complete chunks are still readable in
    streaming mode. Returns the number of messages recovered.
    """
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader
    from rosbags.typesys import Stores, get_typestore

    broken = Path(broken)
    files = sorted(broken.glob("*.mcap")) if broken.is_dir() else [broken]
    if not files:
        raise FileNotFoundError(f"no .mcap file in {broken}")
    typestore = get_typestore(Stores.ROS2_JAZZY)
    count = 0
    with bag_writer(output, "mcap") as writer:
        connections = {}
        for path in files:
            with open(path, "rb") as stream:
                # Streaming, not seeking: there is no footer/summary to seek to.
                reader = NonSeekingReader(stream, validate_crcs=False)
                try:
                    for schema, channel, message in reader.iter_messages(log_time_order=False):
                        if channel.topic not in connections:
                            kwargs = {"typestore": typestore}
                            if schema is not None and schema.name not in typestore.fielddefs:
                                kwargs = {"msgdef": schema.data.decode(), "rihs01": "unknown"}
                            connections[channel.topic] = writer.add_connection(
                                channel.topic, schema.name, **kwargs
                            )
                        writer.write(connections[channel.topic], message.log_time, message.data)
                        count += 1
                except (McapError, EOFError, struct.error, ValueError):
                    pass  # the truncated tail: everything before it is kept
    return count


# --------------------------------------------------------------------- CLI
def main(argv: Sequence[str] | None = None) -> int:
    """``pantograph_record``: record the pantograph's topics to a rosbag2 until stopped."""
    parser = argparse.ArgumentParser(prog="pantograph_record", description=main.__doc__)
    parser.add_argument("-o", "--output", help="bag directory to create (default: pantograph_<time>)")
    parser.add_argument("topics", nargs="*", help="topics (default: every topic of docs/architecture.md)")
    parser.add_argument("-a", "--all", action="store_true", help="also record every discovered topic")
    parser.add_argument("--namespace", default="/pantograph",
                        help="namespace of relative topics; another namespace than /pantograph also holds the "
                             "instance's clock and diagnostics (as pantograph_launch --namespace remaps them)")
    parser.add_argument("--params-file", help="parameter file of the run, copied into the bag")
    parser.add_argument("-s", "--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--stamp", choices=("receive", "header"), default="receive",
                        help="bag timestamp: receive time (as ros2 bag record) or header.stamp")
    parser.add_argument("-d", "--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--clock-mode", choices=("realtime", "lockstep"),
                        help="subscribe the architecture topics at once with the nodes' QoS of this mode, "
                             "before their publishers exist (so a lockstep run is recorded from t = 0); "
                             "default: subscribe each topic when discovered, adapting to its publishers")
    parser.add_argument("--control-hz", type=float,
                        help="control rate [Hz] of the 1 kHz topics, to count lost samples "
                             "(default: rates.control_hz of --params-file; without either, losses are not counted)")
    parser.add_argument("--recover", metavar="BAG", help="rewrite an unclosed MCAP bag into --output")
    args = parser.parse_args(argv)
    if args.control_hz is not None and not args.control_hz > 0:
        parser.error(f"--control-hz must be a positive rate [Hz], got {args.control_hz}")

    if args.recover:
        output = args.output or f"{args.recover.rstrip('/')}_recovered"
        count = recover_bag(args.recover, output)
        print(f"recovered {count} messages into {output}")
        return 0

    output = args.output or time.strftime("pantograph_%Y_%m_%d-%H_%M_%S")
    known = architecture_subscriptions(args.clock_mode) if args.clock_mode else None
    topics = args.topics or None
    if topics is None:
        topics, known = instance_topics(args.namespace, known)
    recorder = BagRecorder(
        output,
        topics,
        all_topics=args.all,
        namespace=args.namespace,
        params_file=args.params_file,
        storage=args.storage,
        stamp=args.stamp,
        known_topics=known,
        period_s=1.0 / args.control_hz if args.control_hz else None,
    )
    done = threading.Event()

    def request_stop(signum, _frame):
        done.set()

    # Signals only set a flag: closing the bag happens in the main thread, never inside a handler.
    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    recorder.start()
    print(f"recording {', '.join(recorder.topics)}{' and all others' if args.all else ''} "
          f"into {output} (Ctrl-C to stop)", file=sys.stderr)
    done.wait(timeout=args.duration)
    stats = recorder.stop()
    for topic, count in sorted(stats.message_counts.items()):
        print(f"  {topic}: {count} messages", file=sys.stderr)
    if stats.missing_topics:
        print(f"  never received: {', '.join(stats.missing_topics)}", file=sys.stderr)
    for topic, why in stats.skipped_topics.items():
        print(f"  skipped {topic}: {why}", file=sys.stderr)
    if recorder.period_s is None:
        print("  lost samples: not counted (no control rate: pass --control-hz or --params-file)", file=sys.stderr)
    else:
        lost = ", ".join(f"{t}: {n}" for t, n in sorted(stats.lost_counts.items()) if n) or "none"
        print(f"  lost samples (gaps in the header stamps): {lost}", file=sys.stderr)
    print(f"closed {output} ({stats.total} messages)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
