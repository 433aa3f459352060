"""The rosbags bag writer (MCAP or sqlite3, with the distro and the offered QoS in the metadata), its thread, and
the recovery of an unclosed MCAP bag (a recorder killed with SIGKILL) into a complete one."""

from __future__ import annotations

import functools
import importlib
import queue
import struct
import threading
from pathlib import Path


#: The distro of the message definitions (the rosbags typestore used), written as rosbag2 does.
ROS_DISTRO = "jazzy"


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
        return cls.__members__.get(value.name, cls.UNKNOWN)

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
    """A rosbags ``Writer`` (rosbag2 version 9) that writes :data:`ROS_DISTRO` where rosbags writes ``rosbags``
    (``metadata.yaml``, the metadata inside the bag, the sqlite3 ``schema`` table), as rosbag2 does."""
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


class WriterThread:
    """The thread that owns a bag writer from open to close (sqlite3 objects must stay in their thread),
    applying the queued connections and messages in order; ``custom``: ``custom_data`` at the open,
    ``error``: what failed, if anything."""

    def __init__(self, path, storage: str, typestore, custom: dict):
        self.error: BaseException | None = None
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(path, storage, typestore, custom),
                                        name="pantograph_recorder_writer", daemon=True)
        self._thread.start()
        self._ready.wait()

    def connection(self, topic: str, type_name: str, offered: list) -> None:
        self._queue.put(("connection", topic, type_name, offered))

    def message(self, topic: str, stamp_ns: int, data) -> None:
        self._queue.put(("message", topic, stamp_ns, data))

    def close(self, custom: dict) -> None:
        """Write ``custom`` into ``custom_data``, close the bag and join the thread."""
        if self._thread.is_alive():
            self._queue.put(("close", custom))
            self._thread.join()

    def _run(self, path, storage, typestore, custom) -> None:
        try:
            writer = bag_writer(path, storage)
            writer.open()
            for key, value in custom.items():
                writer.set_custom_data(key, value)
        except BaseException as exc:
            self.error = exc
            return
        finally:
            self._ready.set()
        connections = {}
        try:
            while True:
                operation = self._queue.get()
                if operation[0] == "message":
                    _, topic, stamp, data = operation
                    writer.write(connections[topic], stamp, data)
                elif operation[0] == "connection":
                    _, topic, type_name, offered = operation
                    connections[topic] = writer.add_connection(topic, type_name, typestore=typestore,
                                                               offered_qos_profiles=offered)
                else:  # close
                    for key, value in operation[1].items():
                        writer.set_custom_data(key, value)
                    break
        except BaseException as exc:
            self.error = exc
        finally:
            writer.close()


def recover_bag(broken, output) -> int:
    """Rewrite the complete chunks of an unclosed MCAP bag (no summary, no ``metadata.yaml``: a recorder
    killed with SIGKILL) into a new bag, read in streaming mode; the number of messages recovered."""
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
                            connections[channel.topic] = writer.add_connection(channel.topic, schema.name, **kwargs)
                        writer.write(connections[channel.topic], message.log_time, message.data)
                        count += 1
                except (McapError, EOFError, struct.error, ValueError):
                    pass  # the truncated tail: everything before it is kept
    return count
