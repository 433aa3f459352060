"""Small helpers for the nodes' ``/diagnostics`` messages and loop-timing statistics."""

from __future__ import annotations

from typing import Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

__all__ = ["LEVELS", "status_array", "PeriodMonitor"]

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


class PeriodMonitor:
    """Counts ticks and overruns of a periodic callback between two reports.

    Parameters
    ----------
    period_ns : int
        Nominal period [ns]; an interval above 1.5 periods counts as an overrun
        (a missed tick).
    """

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
