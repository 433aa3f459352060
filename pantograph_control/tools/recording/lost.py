"""Lost-sample counting: header stamps, the control period and the gaps between stamps."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pantograph_sim.cdr import cdr_stamp_ns


# Message types whose first field is a builtin_interfaces/Time (a std_msgs/Header starts with one).
_STAMP_FIRST_TYPES = {"sensor_msgs/msg/JointState", "geometry_msgs/msg/PointStamped", "geometry_msgs/msg/Vector3Stamped",
                      "trajectory_msgs/msg/JointTrajectory", "diagnostic_msgs/msg/DiagnosticArray",
                      "rosgraph_msgs/msg/Clock", "std_msgs/msg/Header"}


def header_stamp_ns(data: bytes | memoryview) -> int | None:
    """:func:`~pantograph_sim.cdr.cdr_stamp_ns` [ns] of a CDR message, or None if it is not CDR."""
    try:
        return cdr_stamp_ns(data)
    except ValueError:
        return None


@dataclass
class RecorderStats:
    """What a recording holds: messages per topic, topics never seen or skipped, and ``lost_counts``: control-rate
    samples missing between the first and last stamp by ``clock_mode``'s rule (empty: period unknown)."""

    path: str
    message_counts: dict[str, int] = field(default_factory=dict)
    missing_topics: list[str] = field(default_factory=list)
    skipped_topics: dict[str, str] = field(default_factory=dict)
    lost_counts: dict[str, int] = field(default_factory=dict)
    clock_mode: str | None = None

    @property
    def total(self) -> int:
        """Total number of messages written."""
        return sum(self.message_counts.values())


def own_period_ns(step_ns: int, control_period_ns: int) -> int:
    """A stream's own period [ns]: its smallest stamp step as a whole number (>= 1) of control periods."""
    return max(1, round(step_ns / control_period_ns)) * control_period_ns


#: A step longer than this many of the stream's own periods is a gap (real time: jitter is not one).
GAP_SPACING = 1.5


def missing_in_steps(steps_ns, own_ns: int):
    """Samples missing in each step [ns] between stamps (the real-time rule of report and recorder): a step
    longer than ``GAP_SPACING * own_ns`` misses ``round(step / own_ns) - 1`` (at least 1) samples."""
    steps = np.asarray(steps_ns, dtype=np.int64)
    missing = np.maximum(1, np.round(steps / own_ns) - 1).astype(np.int64)
    return np.where(steps > GAP_SPACING * own_ns, missing, 0)


def spacing_gaps(stamps, own_ns: int) -> tuple[list, int]:
    """``[(first_ns, last_ns)]`` of the missing instants of each gap in a real-time stream's sorted, distinct
    ``stamps`` [ns] (one own period inside its bounding stamps), and the samples missing in all."""
    stamps = np.asarray(stamps, dtype=np.int64)
    missing = missing_in_steps(np.diff(stamps), own_ns)
    where = np.flatnonzero(missing)
    gaps = [(int(stamps[i]) + own_ns, max(int(stamps[i]) + own_ns, int(stamps[i + 1]) - own_ns)) for i in where]
    return gaps, int(missing.sum())


def _step_class(step_ns: int, period_ns: int) -> int:
    """The half control period a step [ns] falls in, ``2 k`` if exactly ``k`` half periods (the spacing rule's
    decisions change only at whole half periods: all steps of one class count alike)."""
    half, rest = divmod(2 * step_ns, period_ns)
    return 2 * half + (1 if rest else 0)


def plant_parameters(record: dict) -> dict:
    """The plant node's values in a parameter record ``{"at_start": {node: values}, "at_end": ...}``."""
    nodes = record.get("at_start", {}) | record.get("at_end", {})
    return next((values for name, values in nodes.items() if name.endswith("plant_node")), {})


def run_clock_mode(noted: str | None, plant_clock_mode: str | None, message_counts: dict) -> str:
    """How lost samples are counted (recorder and report): the mode noted for the recording, else the plant's
    recorded ``clock_mode``, else ``lockstep`` if a clock topic (``/clock``, or ``*/clock``) has messages."""
    for mode in (noted, plant_clock_mode):
        if mode in ("lockstep", "realtime"):
            return mode
    clocked = any(n for topic, n in message_counts.items() if topic.rsplit("/", 1)[-1] == "clock")
    return "lockstep" if clocked else "realtime"


class _GapCounter:
    """Samples missing from a stream between its first and newest stamp, as the report counts them.

    A stamp at or before the newest is a re-sent state, not a sample. :attr:`grid_lost` (lockstep)
    counts the own period's grid points never received; :attr:`spacing_lost` (real time) applies
    :func:`missing_in_steps` to one kept step per :func:`_step_class` (with its count), judged on the
    smallest step seen when asked (docs/reproducing.md, "Lost samples in real time").
    """

    def __init__(self, period_ns: int):
        self.period_ns = int(period_ns)
        self.first_ns: int | None = None
        self.newest_ns: int | None = None
        self.samples = 0
        self.step_ns: int | None = None
        self._steps: dict[int, list[int]] = {}  # step class -> [a step of it [ns], how many]

    def add(self, stamp_ns: int) -> None:
        if self.newest_ns is not None and stamp_ns <= self.newest_ns:
            return
        if self.newest_ns is None:
            self.first_ns = stamp_ns
        else:
            step = stamp_ns - self.newest_ns
            self.step_ns = step if self.step_ns is None else min(self.step_ns, step)
            self._steps.setdefault(_step_class(step, self.period_ns), [step, 0])[1] += 1
        self.newest_ns = stamp_ns
        self.samples += 1

    @property
    def grid_lost(self) -> int:
        """Grid points between the first and newest stamp that never arrived (lockstep)."""
        if self.step_ns is None:
            return 0
        own = own_period_ns(self.step_ns, self.period_ns)
        return max(0, round((self.newest_ns - self.first_ns) / own) + 1 - self.samples)

    @property
    def spacing_lost(self) -> int:
        """Samples missing in the steps longer than ``GAP_SPACING`` own periods (real time)."""
        if self.step_ns is None:
            return 0
        steps, counts = zip(*self._steps.values())
        own = own_period_ns(self.step_ns, self.period_ns)
        return int(sum(int(m) * n for m, n in zip(missing_in_steps(steps, own), counts)))

    def lost(self, clock_mode: str) -> int:
        """:attr:`grid_lost` in lockstep, else :attr:`spacing_lost`."""
        return self.grid_lost if clock_mode == "lockstep" else self.spacing_lost
