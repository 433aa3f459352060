"""How well a real-time loop holds its rate, without ROS (docs/reliability.md): the cost unit, the tick cost, the
overload verdict over a sliding 1 s window, and the diagnostics' rate, latencies and skipped states."""

from __future__ import annotations

import collections
import math
import time
from dataclasses import dataclass, replace
from functools import lru_cache

__all__ = ["measure_nominal_id_call_ns", "nominal_id_call_ns", "nearest_rank", "BucketWindow", "SampleWindow",
           "TickCost", "OverloadMonitor", "OverloadEvent", "overload_message", "overload_figures", "OVERLOAD_ADVICE",
           "DEGRADED_EXIT_CODE", "RUN_SUMMARY", "PeriodMonitor", "LatencyMonitor", "StampGapMonitor"]

#: Exit code of a node process (and of ``pantograph_launch``) whose loop was overloaded during the run
#: (1: a configuration refused at start-up; 2: the launcher's own usage errors).
DEGRADED_EXIT_CODE = 3
#: Marker of a node's run-summary line on its output at the stop (``pantograph_launch`` collects them).
RUN_SUMMARY = "run summary:"

#: The 1 s windows are kept as this many buckets (the statistics move every 100 ms).
BUCKETS = 10
#: What a user does about an overloaded loop (the ERROR line ends with it).
OVERLOAD_ADVICE = ("run `pantograph_launch --check`; use --composed; lower rates.control_hz; "
                   "close other programs; scheduling.thread_priority")


def measure_nominal_id_call_ns(calls: int = 2000, clock=time.thread_time_ns) -> float:
    """Median time [ns] on ``clock`` of one ``NominalModel.inverse_dynamics(list, list, list, out=buf)`` here, now
    (timed in batches of 20): the unit of every cost in "ID calls"."""
    import numpy as np

    from pantograph_control.core.settings import TABLE1_MASSES
    from pantograph_control.core.dynamics import NominalModel

    model = NominalModel(TABLE1_MASSES, payload=0.0)
    q, qd, qdd = [0.15, 0.003, 0.0], [0.1, -0.2, 0.3], [1.0, 2.0, -3.0]
    out = np.empty(3)
    inner = 20
    per_call = []
    for _ in range(max(1, calls // inner)):
        start = clock()
        for _ in range(inner):
            model.inverse_dynamics(q, qd, qdd, out=out)
        per_call.append((clock() - start) / inner)
    per_call.sort()
    return float(per_call[len(per_call) // 2])


@lru_cache(maxsize=1)
def nominal_id_call_ns() -> float:
    """:func:`measure_nominal_id_call_ns`, timed once per process (the nodes' unit, at start-up)."""
    return measure_nominal_id_call_ns()


def nearest_rank(ordered: list, fraction: float):
    """The ``fraction`` quantile of a sorted list (nearest rank: always one of its values)."""
    return ordered[min(len(ordered) - 1, int(math.ceil(fraction * len(ordered))) - 1 if fraction > 0 else 0)]


class BucketWindow:
    """A sliding window of ``BUCKETS`` buckets of ``bucket_ns`` each, on the caller's clock; ``new()`` makes one."""

    def __init__(self, bucket_ns: int, new):
        self.bucket_ns = int(bucket_ns)
        self._new = new
        self.current = new()
        self.buckets: collections.deque = collections.deque(maxlen=BUCKETS)  # the newest closed buckets
        self._end: int | None = None

    @property
    def closed_ns(self) -> int | None:
        """Start of the bucket filling now [ns]: the end of the last closed one (None before the first tick)."""
        return None if self._end is None else self._end - self.bucket_ns

    def roll(self, now_ns: int) -> bool:
        """Close the buckets before ``now_ns``; True if the full window moved (evaluate it)."""
        if self._end is None:
            self._end = now_ns + self.bucket_ns
            return False
        if now_ns < self._end:
            return False
        closed = 0
        while now_ns >= self._end and closed <= BUCKETS:
            self.buckets.append(self.current)
            self.current = self._new()
            self._end += self.bucket_ns
            closed += 1
        if now_ns >= self._end:
            self._end = now_ns + self.bucket_ns
        return len(self.buckets) == BUCKETS


class SampleWindow:
    """The newest samples since the last report, at most ``capacity`` of them (O(1) per sample)."""

    def __init__(self, capacity: int = 5000):
        self.capacity = int(capacity)
        self._values: collections.deque = collections.deque(maxlen=self.capacity)

    def add(self, value) -> None:
        """Record one sample."""
        self._values.append(value)

    def take(self) -> list:
        """The samples since the last call (the newest ``capacity``); starts a new window."""
        values = list(self._values)
        self._values.clear()
        return values


class TickCost(SampleWindow):
    """Thread CPU time of a loop's ticks [ns], reported per window against ``period_ns`` and ``id_call_ns``."""

    def __init__(self, period_ns: int, id_call_ns: float, capacity: int = 2000):
        if period_ns <= 0 or not id_call_ns > 0.0:
            raise ValueError(f"period_ns and id_call_ns must be positive, got {period_ns!r}, {id_call_ns!r}")
        super().__init__(capacity)
        self.period_ns = int(period_ns)
        self.id_call_ns = float(id_call_ns)

    def report(self, prefix: str = "tick_cpu") -> dict:
        """Median, p99 and max since the last report in us and ID calls, and the median's share of the period."""
        values = sorted(self.take())
        out = {"nominal_id_call_us": round(self.id_call_ns * 1e-3, 2)}
        if not values:
            return out
        for name, value in (("p50", nearest_rank(values, 0.5)), ("p99", nearest_rank(values, 0.99)),
                            ("max", values[-1])):
            out[f"{prefix}_{name}_us"] = round(value * 1e-3, 1)
            out[f"{prefix}_{name}_id_calls"] = round(value / self.id_call_ns, 1)
        out[f"{prefix}_period_fraction"] = round(nearest_rank(values, 0.5) / self.period_ns, 3)
        return out


@dataclass(frozen=True)
class OverloadEvent:
    """A change of :class:`OverloadMonitor`'s verdict (``overloaded``: became so, or recovered), with the last
    window's mean and p99 thread CPU of a tick [us, ID calls], the rate held [Hz] and the overrun and unanswered
    shares."""

    overloaded: bool
    tick_cpu_us: float
    tick_id_calls: float
    tick_cpu_p99_us: float
    rate_hz: float
    overrun_fraction: float
    unanswered_fraction: float


class OverloadMonitor:
    """Whether a loop holds its rate over a sliding 1 s window, with hysteresis (an :class:`OverloadEvent` per
    change). Overloaded: over the last second, the share of ticks that overran (thread CPU or lateness above a
    period) exceeds ``overrun_fraction``, or that of unanswered states ``unanswered_fraction``; recovered: neither
    for ``recovery_s`` [s]. Evaluated at each closed 100 ms bucket."""

    def __init__(self, period_ns: int, id_call_ns: float, overrun_fraction: float, unanswered_fraction: float,
                 recovery_s: float, window_ns: int = 1_000_000_000):
        for name, value in (("overrun_fraction", overrun_fraction), ("unanswered_fraction", unanswered_fraction)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
        if recovery_s < 0.0 or period_ns <= 0 or window_ns < BUCKETS:
            raise ValueError(f"need recovery_s >= 0, period_ns > 0, window_ns >= {BUCKETS}; got "
                             f"{recovery_s!r}, {period_ns!r}, {window_ns!r}")
        self.period_ns = int(period_ns)
        self.id_call_ns = float(id_call_ns)
        self.overrun_fraction = float(overrun_fraction)
        self.unanswered_fraction = float(unanswered_fraction)
        self.recovery_ns = int(recovery_s * 1e9)
        self.overloaded = False
        self.episodes = 0  # times the loop became overloaded
        self.overloaded_ns = 0  # total time spent overloaded [ns]
        self._below_since_ns: int | None = None  # overloaded, but below the thresholds since
        # buckets of [ticks, overruns, answered, unanswered, tick cpu values]
        self._window = BucketWindow(int(window_ns) // BUCKETS, lambda: [0, 0, 0, 0, []])
        self.last: OverloadEvent | None = None  # figures of the last full window

    def tick(self, now_ns: int, cpu_ns: int, lateness_ns: int = 0) -> OverloadEvent | None:
        """One tick at ``now_ns`` [ns] that took ``cpu_ns`` of thread CPU and ran ``lateness_ns`` late."""
        event = self._roll(now_ns)
        current = self._window.current
        current[0] += 1
        current[1] += cpu_ns > self.period_ns or lateness_ns > self.period_ns  # an overrun
        current[4].append(cpu_ns)
        return event

    def states(self, now_ns: int, answered: int, unanswered: int) -> OverloadEvent | None:
        """States answered and left unanswered, counted at ``now_ns`` [ns]."""
        event = self._roll(now_ns)
        current = self._window.current
        current[2] += answered
        current[3] += unanswered
        return event

    def _roll(self, now_ns: int) -> OverloadEvent | None:
        """Close the buckets before ``now_ns``; the verdict's change, if the full window moved."""
        if not self._window.roll(now_ns):
            return None
        now_ns = self._window.closed_ns
        buckets = self._window.buckets
        ticks, overruns, answered, unanswered = (sum(column) for column in zip(*(b[:4] for b in buckets)))
        cpu = sorted(v for b in buckets for v in b[4])
        mean = sum(cpu) / len(cpu) if cpu else 0.0
        window_s = BUCKETS * self._window.bucket_ns * 1e-9
        states = answered + unanswered
        self.last = OverloadEvent(
            overloaded=self.overloaded, tick_cpu_us=round(mean * 1e-3, 1),
            tick_id_calls=round(mean / self.id_call_ns, 1),
            tick_cpu_p99_us=round(nearest_rank(cpu, 0.99) * 1e-3, 1) if cpu else 0.0,
            rate_hz=round(ticks / window_s, 1),
            overrun_fraction=round(overruns / ticks, 3) if ticks else 0.0,
            unanswered_fraction=round(unanswered / states, 3) if states else 0.0)
        over = (ticks > 0 and overruns > self.overrun_fraction * ticks) or \
               (states > 0 and unanswered > self.unanswered_fraction * states)
        if over and not self.overloaded:
            self.overloaded, self._below_since_ns = True, None
            self.episodes += 1
            self.last = replace(self.last, overloaded=True)
            return self.last
        if self.overloaded:
            self.overloaded_ns += self._window.bucket_ns
            if over:
                self._below_since_ns = None
            elif self._below_since_ns is None:
                self._below_since_ns = now_ns
            if self._below_since_ns is not None and now_ns - self._below_since_ns >= self.recovery_ns:
                self.overloaded, self._below_since_ns = False, None
                self.last = replace(self.last, overloaded=False)
                return self.last
        return None

    def report(self) -> dict:
        """Diagnostics: the verdict, its episodes and time, and the last window's figures."""
        out = {"overloaded": "yes" if self.overloaded else "no", "overload_episodes": self.episodes,
               "overloaded_s": round(self.overloaded_ns * 1e-9, 1)}
        if self.last is not None:
            out.update(rate_held_hz=self.last.rate_hz, overrun_fraction=self.last.overrun_fraction,
                       unanswered_fraction=self.last.unanswered_fraction)
        return out


def overload_figures(event: OverloadEvent, period_ns: int) -> str:
    """The measured figures of an :class:`OverloadEvent`: cost per tick, rate held, overruns, unanswered states."""
    return (f"tick {event.tick_cpu_us:g} us of CPU on average = {event.tick_id_calls:g} nominal ID calls "
            f"({100.0 * event.tick_cpu_us * 1e3 / period_ns:.0f} % of the {period_ns * 1e-6:g} ms period; p99 "
            f"{event.tick_cpu_p99_us:g} us), "
            f"rate held {event.rate_hz:g} Hz of {1e9 / period_ns:g}, {100.0 * event.overrun_fraction:.0f} % of the "
            f"ticks overran, {100.0 * event.unanswered_fraction:.0f} % of the states unanswered")


def overload_message(event: OverloadEvent, period_ns: int) -> str:
    """The one log line of an :class:`OverloadEvent` (ERROR when overloaded, INFO at the recovery)."""
    figures = overload_figures(event, period_ns)
    if event.overloaded:
        return f"OVERLOADED, the loop cannot hold its rate: {figures}. What to do: {OVERLOAD_ADVICE}"
    return f"recovered, the loop holds its rate again: {figures}"


class PeriodMonitor:
    """Ticks and overruns (an interval above 1.5 periods ``period_ns`` [ns]) of a periodic callback per report."""

    def __init__(self, period_ns: int):
        self.period_ns = int(period_ns)
        self._last: int | None = None
        self.ticks = self.overruns = self.max_interval_ns = self.total_overruns = 0
        self._window_start: int | None = None

    def tick(self, now_ns: int) -> None:
        """Record one callback at wall time ``now_ns``."""
        if self._last is not None:
            interval = now_ns - self._last
            self.max_interval_ns = max(self.max_interval_ns, interval)
            if 2 * interval > 3 * self.period_ns:
                self.overruns += 1
                self.total_overruns += 1
        if self._window_start is None:
            self._window_start = now_ns
        self._last = now_ns
        self.ticks += 1

    def report(self, now_ns: int) -> dict:
        """Rate [Hz], overruns and max interval [ms] since the previous report; resets the window."""
        span = (now_ns - self._window_start) if self._window_start is not None else 0
        rate = self.ticks / (span * 1e-9) if span > 0 else 0.0
        out = {"loop_rate_hz": f"{rate:.1f}", "overruns": self.overruns, "overruns_total": self.total_overruns,
               "max_interval_ms": f"{self.max_interval_ns * 1e-6:.3f}"}
        self.ticks = self.overruns = self.max_interval_ns = 0
        self._window_start = now_ns
        return out


class LatencyMonitor(SampleWindow):
    """Median, p99 and maximum of a latency [ns] between two reports (the newest ``capacity`` samples)."""

    def report(self, prefix: str) -> dict:
        """``{prefix}_p50_ms``, ``{prefix}_p99_ms``, ``{prefix}_max_ms`` [ms] since the last report; resets."""
        ordered = sorted(self.take())  # plain ints: half the time of numpy's percentiles
        if not ordered:
            return {}
        return {f"{prefix}_p50_ms": round(_quantile(ordered, 0.5) * 1e-6, 3),
                f"{prefix}_p99_ms": round(_quantile(ordered, 0.99) * 1e-6, 3),
                f"{prefix}_max_ms": round(ordered[-1] * 1e-6, 3)}


def _quantile(ordered: list, q: float) -> float:
    """Quantile ``q`` of sorted values, interpolated as numpy's percentile (test_nodes_inprocess pins it)."""
    position = (len(ordered) - 1) * q
    low = int(position)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (position - low)


class StampGapMonitor:
    """States answered and skipped, from the stamps of the states answered: the plant stamps its states on the
    control grid (``epoch + k T``, ``T = period_ns``), so a jump of ``n T`` means ``n - 1`` unanswered states."""

    def __init__(self, period_ns: int):
        self.period_ns = int(period_ns)
        self.last_ns: int | None = None
        self.answered = self.skipped = self.skipped_total = self.answered_total = 0
        self.last_skipped = 0  # states skipped before the last one seen

    def seen(self, stamp_ns: int) -> bool:
        """Record a state about to be answered; True if it is not newer than the last one (ignore it)."""
        last = self.last_ns
        self.last_skipped = 0
        if last is not None:
            if stamp_ns <= last:
                return True
            gap = (stamp_ns - last + self.period_ns // 2) // self.period_ns - 1
            if gap > 0:
                self.skipped += gap
                self.skipped_total += gap
                self.last_skipped = gap
        self.last_ns = stamp_ns
        self.answered += 1
        self.answered_total += 1
        return False

    def report(self) -> dict:
        """States answered/skipped since the last report and the fraction answered; resets the window."""
        total = self.answered + self.skipped
        out = {"states_answered": self.answered, "states_skipped": self.skipped,
               "states_skipped_total": self.skipped_total}
        if total:
            out["states_answered_fraction"] = round(self.answered / total, 4)
        self.answered = self.skipped = 0
        return out
