"""Small helpers for the nodes' ``/diagnostics`` messages and loop-timing statistics."""

from __future__ import annotations

import functools
import time
from typing import Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from pantograph_control.core.loop_health import SampleWindow
from pantograph_control.core.run_summary import phrase

__all__ = ["LEVELS", "status_array", "status_name", "PeriodMonitor", "LatencyMonitor", "StampGapMonitor",
           "LoopHealth", "timed_tick"]

LEVELS = {"OK": DiagnosticStatus.OK, "WARN": DiagnosticStatus.WARN, "ERROR": DiagnosticStatus.ERROR,
          "STALE": DiagnosticStatus.STALE}


def status_array(stamp, name: str, hardware_id: str, level: str, message: str,
                 values: Mapping[str, object]) -> DiagnosticArray:
    """One-status ``DiagnosticArray`` (values are stringified)."""
    status = DiagnosticStatus(
        level=LEVELS[level], name=name, message=message, hardware_id=hardware_id,
        values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()],
    )
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array


def status_name(namespace: str, name: str) -> str:
    """A status's name: ``<namespace>/<name>`` without a leading or trailing slash (``name`` at the root)."""
    return f"{namespace.strip('/')}/{name}".strip("/")


class PeriodMonitor:
    """Counts ticks and overruns (an interval above 1.5 periods ``period_ns`` [ns]) of a periodic callback
    between two reports."""

    def __init__(self, period_ns: int):
        self.period_ns = int(period_ns)
        self._last: int | None = None
        self.ticks = 0
        self.overruns = 0
        self.max_interval_ns = 0
        self.total_overruns = 0
        self._window_start: int | None = None

    def tick(self, now_ns: int) -> None:
        """Record one callback at wall time ``now_ns``."""
        if self._last is not None:
            interval = now_ns - self._last
            if interval > self.max_interval_ns:
                self.max_interval_ns = interval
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
        out = {
            "loop_rate_hz": f"{rate:.1f}",
            "overruns": self.overruns,
            "overruns_total": self.total_overruns,
            "max_interval_ms": f"{self.max_interval_ns * 1e-6:.3f}",
        }
        self.ticks = 0
        self.overruns = 0
        self.max_interval_ns = 0
        self._window_start = now_ns
        return out


class LatencyMonitor(SampleWindow):
    """Median, p99 and maximum of a latency [ns] between two reports (the newest ``capacity`` samples)."""

    def __init__(self, capacity: int = 5000):
        super().__init__(capacity)

    def report(self, prefix: str) -> dict:
        """``{prefix}_p50_ms``, ``{prefix}_p99_ms``, ``{prefix}_max_ms`` [ms] since the last report; resets."""
        values = self.take()
        if not values:
            return {}
        ordered = sorted(values)  # plain ints: half the time of numpy's percentiles
        return {f"{prefix}_p50_ms": round(_quantile(ordered, 0.5) * 1e-6, 3),
                f"{prefix}_p99_ms": round(_quantile(ordered, 0.99) * 1e-6, 3),
                f"{prefix}_max_ms": round(ordered[-1] * 1e-6, 3)}


def _quantile(ordered: list, q: float) -> float:
    """Quantile ``q`` of sorted values, interpolated linearly between ranks (numpy's default method)."""
    position = (len(ordered) - 1) * q
    low = int(position)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (position - low)


class StampGapMonitor:
    """Counts the states answered and those skipped, from the stamps of the states answered.

    The plant stamps its states on the control grid (``epoch + k T``, ``T = period_ns``), so a
    jump of ``n T`` between two answered stamps means ``n - 1`` states were never answered.
    """

    def __init__(self, period_ns: int):
        self.period_ns = int(period_ns)
        self.last_ns: int | None = None
        self.answered = 0
        self.skipped = 0
        self.skipped_total = 0
        self.answered_total = 0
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
        self.answered = 0
        self.skipped = 0
        return out


class LoopHealth:
    """A node's per-tick CPU and, in real time, its overload verdict, logged once per change.

    The ROS side of :class:`~pantograph_control.core.loop_health.TickCost` and
    :class:`~pantograph_control.core.loop_health.OverloadMonitor`: the node calls :meth:`tick`
    (through :func:`timed_tick`) and :meth:`states`; an overload is logged once at ERROR, the
    recovery once at INFO (docs/reliability.md, "Overload"). ``overrun_fraction``,
    ``unanswered_fraction`` (1: states not counted), ``recovery_s`` [s]: the ``overload.*``
    parameters; ``overrun_fraction`` None: the cost only, no verdict (lockstep).
    """

    def __init__(self, name: str, logger, period_ns: int, overrun_fraction: float | None = None,
                 unanswered_fraction: float = 1.0, recovery_s: float = 3.0):
        from pantograph_control.core.loop_health import OverloadMonitor, TickCost, nominal_id_call_ns

        id_call_ns = nominal_id_call_ns()
        self.name = name
        self._logger = logger
        self.period_ns = int(period_ns)
        self.cost = TickCost(period_ns, id_call_ns)
        self.overload = None if overrun_fraction is None else OverloadMonitor(
            period_ns, id_call_ns, overrun_fraction, unanswered_fraction, recovery_s)
        self.lateness_ns = 0  # of the tick being timed (the node sets it)
        self.last_error = ""  # the ERROR line of the last overload
        self.last_figures = ""  # its figures

    def tick(self, cpu_ns: int) -> None:
        """One tick took ``cpu_ns`` of thread CPU [ns]."""
        self.cost.add(cpu_ns)
        if self.overload is not None:
            self._log(self.overload.tick(time.monotonic_ns(), cpu_ns, self.lateness_ns))

    def states(self, answered: int, unanswered: int) -> None:
        """States answered and left unanswered since the last call."""
        if self.overload is not None:
            self._log(self.overload.states(time.monotonic_ns(), answered, unanswered))

    def _log(self, event) -> None:
        if event is None:
            return
        from pantograph_control.core.loop_health import overload_figures, overload_message

        text = overload_message(event, self.period_ns)
        if event.overloaded:
            self.last_error, self.last_figures = text, overload_figures(event, self.period_ns)
            self._logger.error(text)
        else:
            self._logger.info(text)

    @property
    def overloaded(self) -> bool:
        """The loop is overloaded now."""
        return self.overload is not None and self.overload.overloaded

    @property
    def episodes(self) -> int:
        """Times the loop became overloaded during the run."""
        return 0 if self.overload is None else self.overload.episodes

    def report(self) -> dict:
        """Diagnostics values: the tick cost since the last report and the overload verdict."""
        return {**self.cost.report(), **({} if self.overload is None else self.overload.report())}

    def verdict(self, level: str, message: str) -> tuple[str, str]:
        """A status's ``(level, message)``: ERROR with the last overload's line while overloaded, else unchanged."""
        if self.overloaded:
            return "ERROR", f"{message}; OVERLOADED: {self.last_error}"
        return level, message

    def run_summary(self, parts, degraded: bool = False) -> tuple[bool, str]:
        """A node's ``run_summary()``: ``parts`` and the overload phrase; degraded if ``degraded`` or overloaded once."""
        summary = self.summary()
        return degraded or self.episodes > 0, "; ".join([*parts, summary] if summary else parts)

    def summary(self) -> str:
        """The overload part of the node's run summary."""
        if self.overload is None:
            return ""
        if not self.episodes:
            return "never overloaded"
        return (f"{phrase('overloaded', overloads=self.episodes)}, {self.overload.overloaded_ns * 1e-9:.1f} s in all; "
                f"last: {self.last_figures}")


def timed_tick(method: Callable) -> Callable:
    """Measure the thread CPU time of a node method (a tick) into the node's ``health`` (:class:`LoopHealth`)."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        start = time.thread_time_ns()
        try:
            return method(self, *args, **kwargs)
        finally:
            self.health.tick(time.thread_time_ns() - start)
    return wrapper
