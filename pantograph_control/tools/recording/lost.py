"""Lost-sample counting: header stamps, the control period and the gaps between stamps."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path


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


#: A step between consecutive stamps longer than this many of the stream's own
#: periods is a gap (real time: a jittered step is not one).
GAP_SPACING = 1.5


def spacing_gaps(stamps, own_ns: int) -> tuple[list, int]:
    """Gaps of a real-time stream from the spacing of its sorted, distinct ``stamps`` [ns].

    A step longer than ``GAP_SPACING * own_ns`` is a gap of ``round(step / own_ns) - 1``
    (at least 1) missing samples; the stamps need not lie on a fixed grid (in real
    time the controller skips states, so a decimated topic's grid shifts).
    Returns ``[(first_ns, last_ns)]`` of each gap's missing instants (estimated as
    one own period after the stamp before it and before the stamp after it) and
    the number of samples missing in all.
    """
    import numpy as np

    stamps = np.asarray(stamps, dtype=np.int64)
    steps = np.diff(stamps)
    where = np.flatnonzero(steps > GAP_SPACING * own_ns)
    gaps = [(int(stamps[i]) + own_ns, max(int(stamps[i]) + own_ns, int(stamps[i + 1]) - own_ns)) for i in where]
    missing = int(sum(max(1, round(int(steps[i]) / own_ns) - 1) for i in where))
    return gaps, missing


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


def _control_period_s(params_file: Path) -> float | None:
    """``1 / rates.control_hz`` of a parameter file [s], or None if it has none."""
    from pantograph_control.core.config import read_parameter_file

    try:
        rate = read_parameter_file(params_file).get("rates", {}).get("control_hz")
    except Exception:  # an unreadable file is reported when it is copied, not here
        return None
    return 1.0 / float(rate) if rate else None
