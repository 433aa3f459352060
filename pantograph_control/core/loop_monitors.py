"""Loop-timing statistics of the nodes' diagnostics: tick rate, skipped states, latencies (no rclpy)."""

from __future__ import annotations

from pantograph_control.core.loop_health import SampleWindow

__all__ = ["PeriodMonitor", "LatencyMonitor", "StampGapMonitor"]


class PeriodMonitor:
    """Ticks and overruns (an interval above 1.5 periods ``period_ns`` [ns]) of a periodic callback per report."""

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
        out = {
            "loop_rate_hz": f"{rate:.1f}",
            "overruns": self.overruns,
            "overruns_total": self.total_overruns,
            "max_interval_ms": f"{self.max_interval_ns * 1e-6:.3f}"}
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
    """Quantile ``q`` of sorted values, interpolated between ranks as numpy's percentile.

    On purpose not ``loop_health.nearest_rank``: the latencies are reported as numpy's median and
    percentile (test_nodes_inprocess pins it).
    """
    position = (len(ordered) - 1) * q
    low = int(position)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (position - low)


class StampGapMonitor:
    """States answered and skipped, from the stamps of the states answered.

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
