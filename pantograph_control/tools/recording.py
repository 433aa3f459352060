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
* ``effective_parameters.yaml``: the parameters each recorded node reported
  through its parameter services when the recording stopped (what the nodes
  actually used, overrides included), when the nodes were still alive.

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
    publisher (its type is needed), with *reliable* if every publisher then
    offers reliable and *best effort* otherwise (a best-effort reader matches
    both kinds of writer, a reliable one would not match a best-effort writer),
    and *transient local* if every publisher offers transient local (so the
    latched ``trajectory`` window is received even if it was published before
    the recorder joined; a transient-local reader would not match a volatile
    writer). Depth is large (1000) so that bursts of the 1 kHz lockstep topics
    are not dropped while the writer is busy. The publishers' offered profiles
    are stored per topic in the bag's metadata (``offered_qos_profiles``), as
    rosbag2 does, so a replay can offer the same QoS.

Executor
    rclpy's C++ EventsExecutor when available: KEEP_LAST writers (the nodes' lockstep
    topics keep 10 samples) overwrite what a slow reader has not taken yet, even over
    a reliable connection, and the Python executor's overhead per message lost some
    force samples of a 1 kHz lockstep run on a loaded machine.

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
import importlib
import os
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
    "BagRecorder",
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
    "/diagnostics",
    "/clock",
)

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


@dataclass
class RecorderStats:
    """What a recording holds: messages per topic, and topics asked for but never seen."""

    path: str
    message_counts: dict[str, int] = field(default_factory=dict)
    missing_topics: list[str] = field(default_factory=list)
    skipped_topics: dict[str, str] = field(default_factory=dict)

    @property
    def total(self) -> int:
        """Total number of messages written."""
        return sum(self.message_counts.values())


class BagRecorder:
    """Record topics to a rosbag2 (MCAP or sqlite3) from its own rclpy context and thread.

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
        Parameter file of the run, copied to ``params.yaml`` in the bag.
    storage : {"mcap", "sqlite3"}
        rosbag2 storage plugin.
    stamp : {"receive", "header"}
        Bag timestamp of each message (see the module docs).
    discovery_period_s : float
        How often the graph is polled for new topics and publishers [s].
    domain_id : int, optional
        ROS domain of the recorder's context (default: ``$ROS_DOMAIN_ID``).
    depth : int
        History depth of every subscription.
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

    Notes
    -----
    Its rclpy context is private, so it can run beside other nodes of the same
    process (the experiment, a test) without touching their context. All
    writes happen in the spin thread; :meth:`stop` joins it before closing.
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
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._writer = None
        self._typestore = None
        self._context = None
        self._node = None
        self._executor = None
        self._subscriptions: dict[str, object] = {}
        self._connections: dict[str, object] = {}
        self._counts: dict[str, int] = {}
        self._skipped: dict[str, str] = {}
        self._error: BaseException | None = None
        self._closed = False
        self._latest_stamp: dict[str, int] = {}
        self._matched: dict[str, int] = {}
        self._parameters_snapshot: dict | None = None
        self.known_topics = {resolve_topics([t], namespace)[0]: v for t, v in (known_topics or {}).items()}
        self.custom_data = dict(custom_data or {})
        self.stats: RecorderStats | None = None

    # ------------------------------------------------------------- lifecycle
    def start(self) -> "BagRecorder":
        """Open the bag, create the node and start recording in a background thread."""
        import rclpy
        from rclpy.signals import SignalHandlerOptions
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
        self._writer = Writer(self.bag_path, version=9, storage_plugin=plugin)
        self._writer.open()
        if self.params_file is not None:
            self._writer.set_custom_data("pantograph.params_file", str(self.params_file.resolve()))
        self._writer.set_custom_data("pantograph.bag_stamp", self.stamp)
        for key, value in self.custom_data.items():
            self._writer.set_custom_data(str(key), str(value))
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
        return self

    def _spin(self) -> None:
        try:
            while not self._stop.is_set() and self._context.ok():
                self._executor.spin_once(timeout_sec=0.05)
        except BaseException as exc:  # kept for stop() to re-raise in the caller's thread
            if not self._stop.is_set():
                self._error = exc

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
        """Messages written so far (on ``topic``, or in total)."""
        with self._lock:
            if topic is None:
                return sum(self._counts.values())
            return self._counts.get(topic, 0)

    def matched_publishers(self, topic: str) -> int:
        """Publishers currently matched with our subscription of ``topic`` (absolute name).

        A publisher that is matched delivers what it publishes from then on: wait
        for it before starting a source whose first messages must be recorded.
        """
        with self._lock:
            return self._matched.get(topic, 0)

    def snapshot_parameters(self, timeout_s: float = 3.0) -> dict | None:
        """Ask every node in the graph for its parameters now (saved at :meth:`stop`).

        Call it while the recorded nodes are still running (:meth:`stop` tries
        too, but by then the nodes may be gone). Returns ``{node: {name: value}}``.
        """
        try:
            if self._node is not None and self._thread is not None and self._thread.is_alive():
                self._parameters_snapshot = self._effective_parameters(timeout_s)
        except Exception as exc:  # parameters are a bonus; the bag matters more
            self._parameters_snapshot = {"error": f"could not read the nodes' parameters: {exc}"}
        return self._parameters_snapshot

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
        effective = self._parameters_snapshot
        if effective is None:
            effective = self.snapshot_parameters()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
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
            with self._lock:
                if self._writer is not None:
                    self._writer.close()
                    self._writer = None
            self._write_side_files(effective)
        missing = [t for t in self.topics if self._counts.get(t, 0) == 0]
        self.stats = RecorderStats(
            path=str(self.bag_path),
            message_counts=dict(self._counts),
            missing_topics=missing,
            skipped_topics=dict(self._skipped),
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
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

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
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST,
                depth=self.depth,
                reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
            )
        else:
            offered = [qos]
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(self.depth, qos.depth),
                             reliability=qos.reliability, durability=qos.durability)
        with self._lock:
            self._connections[topic] = self._writer.add_connection(
                topic,
                type_name,
                typestore=self._typestore,
                offered_qos_profiles=[_to_rosbags_qos(q) for q in offered],
            )
            self._counts.setdefault(topic, 0)
        use_header = self.stamp == "header"
        stamped = type_name in _STAMP_FIRST_TYPES

        def on_message(data: bytes, topic=topic) -> None:
            stamp = time.time_ns()
            header = header_stamp_ns(data) if stamped else None
            if use_header and header is not None:
                stamp = header
            with self._lock:
                if self._writer is None:
                    return
                self._writer.write(self._connections[topic], stamp, data)
                self._counts[topic] += 1
                if header is not None:
                    self._latest_stamp[topic] = max(header, self._latest_stamp.get(topic, header))

        def on_matched(status, topic=topic) -> None:
            with self._lock:
                self._matched[topic] = int(status.current_count)

        from rclpy.event_handler import SubscriptionEventCallbacks

        self._subscriptions[topic] = self._node.create_subscription(
            message_class, topic, on_message, qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(matched=on_matched),
        )

    # ------------------------------------------------------------ parameters
    def _effective_parameters(self, timeout_s: float = 2.0) -> dict:
        """Parameters of every node currently in the graph (except this one), by full name."""
        from rcl_interfaces.srv import GetParameters, ListParameters
        from rclpy.parameter import parameter_value_to_python

        result: dict = {}
        pending = []
        for name, namespace in self._node.get_node_names_and_namespaces():
            if name == self._node.get_name():
                continue
            full = f"{namespace.rstrip('/')}/{name}"
            client = self._node.create_client(ListParameters, f"{full}/list_parameters")
            getter = self._node.create_client(GetParameters, f"{full}/get_parameters")
            pending.append((full, client, getter))
        deadline = time.monotonic() + timeout_s
        for full, client, getter in pending:
            try:
                if not client.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
                    continue
                names = _call(client, ListParameters.Request(), deadline).result.names
                request = GetParameters.Request(names=list(names))
                values = _call(getter, request, deadline).values
                result[full] = {n: _plain(parameter_value_to_python(v)) for n, v in zip(names, values)}
            except TimeoutError:
                result[full] = {"error": "no answer from the parameter services"}
            finally:
                self._node.destroy_client(client)
                self._node.destroy_client(getter)
        return result

    def _write_side_files(self, effective: dict | None) -> None:
        import yaml

        if not self.bag_path.is_dir():
            return
        if self.params_file is not None and self.params_file.is_file():
            shutil.copyfile(self.params_file, self.bag_path / "params.yaml")
        if effective:
            with open(self.bag_path / "effective_parameters.yaml", "w", encoding="utf-8") as stream:
                yaml.safe_dump(effective, stream, sort_keys=True)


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


def _call(client, request, deadline: float):
    """Call a service from a thread other than the spinning one, with a deadline."""
    future = client.call_async(request)
    while not future.done():
        if time.monotonic() > deadline:
            future.cancel()
            raise TimeoutError
        time.sleep(0.01)
    return future.result()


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
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    broken = Path(broken)
    files = sorted(broken.glob("*.mcap")) if broken.is_dir() else [broken]
    if not files:
        raise FileNotFoundError(f"no .mcap file in {broken}")
    typestore = get_typestore(Stores.ROS2_JAZZY)
    count = 0
    with Writer(Path(output), version=9, storage_plugin=StoragePlugin.MCAP) as writer:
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
    parser.add_argument("--namespace", default="/pantograph", help="namespace of relative topics")
    parser.add_argument("--params-file", help="parameter file of the run, copied into the bag")
    parser.add_argument("-s", "--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--stamp", choices=("receive", "header"), default="receive",
                        help="bag timestamp: receive time (as ros2 bag record) or header.stamp")
    parser.add_argument("-d", "--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--clock-mode", choices=("realtime", "lockstep"),
                        help="subscribe the architecture topics at once with the nodes' QoS of this mode, "
                             "before their publishers exist (so a lockstep run is recorded from t = 0); "
                             "default: subscribe each topic when discovered, adapting to its publishers")
    parser.add_argument("--recover", metavar="BAG", help="rewrite an unclosed MCAP bag into --output")
    args = parser.parse_args(argv)

    if args.recover:
        output = args.output or f"{args.recover.rstrip('/')}_recovered"
        count = recover_bag(args.recover, output)
        print(f"recovered {count} messages into {output}")
        return 0

    output = args.output or time.strftime("pantograph_%Y_%m_%d-%H_%M_%S")
    known = architecture_subscriptions(args.clock_mode) if args.clock_mode else None
    recorder = BagRecorder(
        output,
        args.topics or None,
        all_topics=args.all,
        namespace=args.namespace,
        params_file=args.params_file,
        storage=args.storage,
        stamp=args.stamp,
        known_topics=known,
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
    print(f"closed {output} ({stats.total} messages)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
