"""Fields of serialized (CDR, XCDR1) ROS messages read in place, cheaper than rclpy's deserialization."""

from __future__ import annotations

import struct

__all__ = ["cdr_stamp_ns", "CdrReader", "cdr_vector3_stamped", "cdr_joint_state"]


class CdrReader:
    """Reads the fields of a serialized message in order (aligned to the field's size after the 4-byte
    encapsulation); ValueError if ``raw`` is not CDR or ends before a field."""

    def __init__(self, raw: bytes):
        if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1):
            raise ValueError(f"not a CDR message ({len(raw)} bytes, starting {bytes(raw[:4])!r})")
        self.raw = raw
        self.end = "<" if raw[1] == 1 else ">"
        self.offset = 4

    def _take(self, fmt: str, size: int, count: int = 1) -> tuple:
        start = 4 + -(-(self.offset - 4) // size) * size  # aligned
        stop = start + size * count
        if stop > len(self.raw):
            raise ValueError(f"CDR message of {len(self.raw)} bytes ends before byte {stop}")
        self.offset = stop
        return struct.unpack_from(f"{self.end}{count}{fmt}", self.raw, start)

    def stamp_ns(self) -> int:
        """A ``builtin_interfaces/Time`` [ns]."""
        sec, nanosec = self._take("i", 4, 2)
        return sec * 1_000_000_000 + (nanosec & 0xFFFFFFFF)

    def string(self) -> str:
        """A string (its length counts the terminating NUL)."""
        (length,) = self._take("I", 4)
        if self.offset + length > len(self.raw):
            raise ValueError(f"CDR string of {length} bytes past the end of the message ({len(self.raw)} bytes)")
        text = bytes(self.raw[self.offset:self.offset + max(0, length - 1)]).decode("utf-8", "replace")
        self.offset += length
        return text

    def strings(self) -> list[str]:
        """A sequence of strings."""
        (count,) = self._take("I", 4)
        return [self.string() for _ in range(count)]

    def doubles(self, count: int | None = None) -> tuple:
        """``count`` float64 values, or a sequence of them (its length first) when ``count`` is None."""
        if count is None:
            (count,) = self._take("I", 4)
        return self._take("d", 8, count) if count else ()


def cdr_stamp_ns(raw: bytes) -> int:
    """``header.stamp`` [ns] of a serialized message that starts with a ``std_msgs/Header`` (or a Time); ValueError
    if ``raw`` is too short or not CDR (read in place: the per-message cost of the view's queues)."""
    if len(raw) < 12 or raw[0] != 0 or raw[1] not in (0, 1):
        raise ValueError(f"not a CDR message with a header ({len(raw)} bytes, starting {bytes(raw[:4])!r})")
    sec, nanosec = struct.unpack_from("<iI" if raw[1] == 1 else ">iI", raw, 4)
    return sec * 1_000_000_000 + nanosec


def cdr_vector3_stamped(raw: bytes) -> tuple[int, tuple]:
    """``(header.stamp [ns], (x, y, z))`` of a serialized ``geometry_msgs/Vector3Stamped``."""
    reader = CdrReader(raw)
    stamp_ns = reader.stamp_ns()
    reader.string()  # frame_id
    return stamp_ns, reader.doubles(3)


def cdr_joint_state(raw: bytes) -> tuple[int, list[str], tuple, tuple, tuple]:
    """``(header.stamp [ns], name, position, velocity, effort)`` of a serialized ``sensor_msgs/JointState``."""
    reader = CdrReader(raw)
    stamp_ns = reader.stamp_ns()
    reader.string()  # frame_id
    names = reader.strings()
    return stamp_ns, names, reader.doubles(), reader.doubles(), reader.doubles()
