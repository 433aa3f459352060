"""The nodes' ``/diagnostics`` messages and loop health (the statistics: ``core/loop_health.py``)."""

from __future__ import annotations

import functools
import time
from typing import Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from pantograph_control.core.loop_health import (OverloadMonitor, TickCost, nominal_id_call_ns, overload_figures,
                                                  overload_message)
from pantograph_control.core.run_summary import phrase

__all__ = ["status_array", "LoopHealth", "timed_tick"]


def status_array(stamp, namespace: str, name: str, level: str, message: str,
                 values: Mapping[str, object]) -> DiagnosticArray:
    """One-status ``DiagnosticArray`` of hardware ``pantograph``, named ``<namespace>/<name>`` without outer
    slashes; ``level``: ``OK``, ``WARN``, ``ERROR`` or ``STALE``; the values stringified."""
    status = DiagnosticStatus(
        level=getattr(DiagnosticStatus, level), name=f"{namespace.strip('/')}/{name}".strip("/"), message=message,
        hardware_id="pantograph", values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array


class LoopHealth:
    """A node's per-tick CPU (:class:`~pantograph_control.core.loop_health.TickCost`) and, in real time, its
    overload verdict (:class:`~pantograph_control.core.loop_health.OverloadMonitor`), logged once per change
    (docs/reliability.md, "Overload"); ``overrun_fraction`` None: the cost only (lockstep)."""

    def __init__(self, logger, period_ns: int, overrun_fraction: float | None = None,
                 unanswered_fraction: float = 1.0, recovery_s: float = 3.0):
        id_call_ns = nominal_id_call_ns()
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

    def report(self) -> dict:
        """Diagnostics values: the tick cost since the last report and the overload verdict."""
        return {**self.cost.report(), **({} if self.overload is None else self.overload.report())}

    def verdict(self, level: str, message: str) -> tuple[str, str]:
        """A status's ``(level, message)``: ERROR with the last overload's line while overloaded, else unchanged."""
        if self.overloaded:
            return "ERROR", f"{message}; OVERLOADED: {self.last_error}"
        return level, message

    def run_summary(self, parts, degraded: bool = False) -> tuple[bool, str]:
        """A node's ``run_summary()``: ``parts`` and the overload phrase; degraded if asked or ever overloaded."""
        summary = self.summary()
        overloaded_once = self.overload is not None and self.overload.episodes > 0
        return degraded or overloaded_once, "; ".join([*parts, summary] if summary else parts)

    def summary(self) -> str:
        """The overload part of the node's run summary."""
        if self.overload is None:
            return ""
        if not self.overload.episodes:
            return "never overloaded"
        return (f"{phrase('overloaded', overloads=self.overload.episodes)}, {self.overload.overloaded_ns * 1e-9:.1f} "
                f"s in all; last: {self.last_figures}")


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
