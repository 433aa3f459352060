"""How well a real-time loop holds its rate, without ROS: tick cost, overload, measured loop delay.

Plain classes that the nodes feed once per tick (or per answered state) and that a unit test
drives with a fake clock (docs/reliability.md, "Overload: loud and safe"):

* :func:`nominal_id_call_ns`: the machine's unit of cost, the median time of one nominal
  inverse-dynamics call in this process, so that a cost in "ID calls" compares across machines;
* :class:`TickCost`: the thread CPU time of each tick, reported as median / p99 / max in us and
  in ID calls, and as a fraction of the period;
* :class:`OverloadMonitor`: over a sliding 1 s window, overruns (tick CPU or lateness above a
  period) and unanswered states; says once when the loop becomes overloaded and once when it
  has recovered (:func:`overload_message` is the log line);
* :class:`LoopDelayMonitor` and :class:`GainScheduler`: the loop delay the controller measures
  (p90 over 1 s) and which design delay of the gain schedule it should run, with hysteresis.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import lru_cache

__all__ = [
    "measure_nominal_id_call_ns",
    "nominal_id_call_ns",
    "SampleWindow",
    "TickCost",
    "OverloadMonitor",
    "OverloadEvent",
    "overload_message",
    "overload_figures",
    "OVERLOAD_ADVICE",
    "LoopDelayMonitor",
    "GainScheduler",
    "MAX_SCHEDULED_DELAY",
    "DEGRADED_EXIT_CODE",
    "RUN_SUMMARY",
]

#: Exit code of a node process (and of ``pantograph_launch``) whose loop was overloaded during the run
#: (1: a configuration refused at start-up; 2: the launcher's own usage errors).
DEGRADED_EXIT_CODE = 3
#: Marker of a node's run-summary line on its output at the stop (``pantograph_launch`` collects them).
RUN_SUMMARY = "run summary:"

#: The 1 s windows are kept as this many buckets (the statistics move every 100 ms).
BUCKETS = 10
#: The gain schedule's way up also looks at the median delay of this many last answers (three late
#: answers in a row): a delay that grows destabilises gains designed for a smaller one within a few
#: periods (d = 1 gains under a delay of 6: the error grows e-fold in about 13 periods, and the forces
#: already in flight act for d - 1 more), so it cannot wait for a 1 s statistic (bench/bench_gain_schedule.py).
RECENT_ANSWERS = 4
#: Largest loop delay of the gain schedule [control periods] (config/delay_schedule.yaml).
MAX_SCHEDULED_DELAY = 8
#: What a user does about an overloaded loop (the ERROR line ends with it).
OVERLOAD_ADVICE = ("run `pantograph_launch --check`; use --composed; lower rates.control_hz; "
                   "close other programs; scheduling.thread_priority")


def measure_nominal_id_call_ns(calls: int = 2000, clock=time.thread_time_ns) -> float:
    """Median time [ns] on ``clock`` of one ``NominalPlant.inverse_dynamics(list, list, list, out=buf)`` here, now.

    The unit of every cost given in "ID calls" (bench/bench_inverse_dynamics.py's first case), in
    batches of 20 calls, about 10 ms at 5 us a call. On thread CPU time (the default) another
    process's load does not count; a figure in these calls scales to another machine.
    """
    import numpy as np

    from pantograph_control.core.settings import TABLE1_MASSES
    from pantograph_control.core.dynamics import NominalPlant

    plant = NominalPlant(TABLE1_MASSES, payload=0.0)
    q, qd, qdd = [0.15, 0.003, 0.0], [0.1, -0.2, 0.3], [1.0, 2.0, -3.0]
    out = np.empty(3)
    inner = 20
    per_call = []
    for _ in range(max(1, calls // inner)):
        start = clock()
        for _ in range(inner):
            plant.inverse_dynamics(q, qd, qdd, out=out)
        per_call.append((clock() - start) / inner)
    per_call.sort()
    return float(per_call[len(per_call) // 2])


@lru_cache(maxsize=1)
def nominal_id_call_ns() -> float:
    """:func:`measure_nominal_id_call_ns`, timed once per process (the nodes' unit, at start-up)."""
    return measure_nominal_id_call_ns()


def _quantile(ordered: list, fraction: float):
    """The ``fraction`` quantile of a sorted list (nearest rank)."""
    return ordered[min(len(ordered) - 1, int(math.ceil(fraction * len(ordered))) - 1 if fraction > 0 else 0)]


class _Window:
    """A sliding window of ``BUCKETS`` buckets of ``bucket_ns`` each, on the caller's clock.

    ``new()`` makes an empty bucket; :meth:`roll` closes the buckets ``now_ns`` has passed (an idle
    stretch closes empty ones) and says whether the window is full and moved.
    """

    def __init__(self, bucket_ns: int, new):
        self.bucket_ns = int(bucket_ns)
        self._new = new
        self.current = new()
        self.buckets: list = []
        self._end: int | None = None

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
        del self.buckets[:-BUCKETS]
        return len(self.buckets) == BUCKETS

    @property
    def closed_at_ns(self) -> int:
        """End of the last closed bucket [ns]."""
        return self._end - self.bucket_ns


class SampleWindow:
    """The newest samples since the last report, at most ``capacity`` of them (O(1) per sample).

    Parameters
    ----------
    capacity : int
        Samples kept per report (the newest).
    """

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self._values: list = []

    def add(self, value) -> None:
        """Record one sample."""
        values = self._values
        values.append(value)
        if len(values) > 2 * self.capacity:
            del values[: self.capacity]

    def take(self) -> list:
        """The samples since the last call (the newest ``capacity``); starts a new window."""
        values, self._values = self._values[-self.capacity:], []
        return values


class TickCost(SampleWindow):
    """Thread CPU time of a loop's ticks [ns], reported per window.

    Parameters
    ----------
    period_ns : int
        The loop's period [ns] (the fraction of the period a tick uses).
    id_call_ns : float
        One nominal inverse-dynamics call here [ns] (:func:`nominal_id_call_ns`).
    capacity : int
        Ticks kept per report (the newest; 2000: two seconds at 1 kHz).
    """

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
        for name, value in (("p50", _quantile(values, 0.5)), ("p99", _quantile(values, 0.99)), ("max", values[-1])):
            out[f"{prefix}_{name}_us"] = round(value * 1e-3, 1)
            out[f"{prefix}_{name}_id_calls"] = round(value / self.id_call_ns, 1)
        out[f"{prefix}_period_fraction"] = round(_quantile(values, 0.5) / self.period_ns, 3)
        return out


@dataclass(frozen=True)
class OverloadEvent:
    """A change of :class:`OverloadMonitor`'s verdict, with the figures of the last 1 s window.

    Attributes
    ----------
    overloaded : bool
        True: the loop became overloaded; False: it recovered.
    tick_cpu_us : float
        Mean thread CPU of a tick [us] (the load the loop puts on its core).
    tick_id_calls : float
        The same in nominal inverse-dynamics calls.
    tick_cpu_p99_us : float
        Its p99 [us].
    rate_hz : float
        Ticks per second held.
    overrun_fraction, unanswered_fraction : float
        Share of the ticks that overran, of the states left unanswered.
    """

    overloaded: bool
    tick_cpu_us: float
    tick_id_calls: float
    tick_cpu_p99_us: float
    rate_hz: float
    overrun_fraction: float
    unanswered_fraction: float


class OverloadMonitor:
    """Whether a loop holds its rate, over a sliding 1 s window, with hysteresis.

    Overloaded: over the last second, the share of the ticks that overran (thread CPU or
    lateness above one period) exceeds ``overrun_fraction``, or the share of the states left
    unanswered exceeds ``unanswered_fraction``. Recovered: neither for ``recovery_s``. The
    verdict is updated whenever a tick or a state closes a 100 ms bucket (so within 1.1 s of
    the load), and an :class:`OverloadEvent` is returned on each change only (one log line,
    not one per tick).

    Parameters
    ----------
    period_ns : int
        The loop's period [ns].
    id_call_ns : float
        One nominal inverse-dynamics call [ns] (the events' cost in ID calls).
    overrun_fraction, unanswered_fraction : float
        Thresholds in [0, 1] (``overload.overrun_fraction``, ``overload.unanswered_fraction``).
    recovery_s : float
        Time below both thresholds before the loop counts as recovered [s].
    window_ns : int
        Length of the sliding window [ns] (1 s).
    """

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
        self._window = _Window(int(window_ns) // BUCKETS, lambda: [0, 0, 0, 0, []])
        self.last: OverloadEvent | None = None  # figures of the last full window

    def tick(self, now_ns: int, cpu_ns: int, lateness_ns: int = 0) -> OverloadEvent | None:
        """One tick at ``now_ns`` [ns] that took ``cpu_ns`` of thread CPU and ran ``lateness_ns`` late."""
        event = self._roll(now_ns)
        current = self._window.current
        current[0] += 1
        if cpu_ns > self.period_ns or lateness_ns > self.period_ns:
            current[1] += 1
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
        window = self._window
        return self._evaluate(window.closed_at_ns) if window.roll(now_ns) else None

    def _evaluate(self, now_ns: int) -> OverloadEvent | None:
        buckets = self._window.buckets
        ticks = sum(b[0] for b in buckets)
        overruns = sum(b[1] for b in buckets)
        answered = sum(b[2] for b in buckets)
        unanswered = sum(b[3] for b in buckets)
        cpu = sorted(v for b in buckets for v in b[4])
        mean = sum(cpu) / len(cpu) if cpu else 0.0
        window_s = BUCKETS * self._window.bucket_ns * 1e-9
        states = answered + unanswered
        self.last = OverloadEvent(
            overloaded=self.overloaded, tick_cpu_us=round(mean * 1e-3, 1),
            tick_id_calls=round(mean / self.id_call_ns, 1),
            tick_cpu_p99_us=round(_quantile(cpu, 0.99) * 1e-3, 1) if cpu else 0.0, rate_hz=round(ticks / window_s, 1),
            overrun_fraction=round(overruns / ticks, 3) if ticks else 0.0,
            unanswered_fraction=round(unanswered / states, 3) if states else 0.0)
        over = (ticks > 0 and overruns > self.overrun_fraction * ticks) or \
               (states > 0 and unanswered > self.unanswered_fraction * states)
        if over and not self.overloaded:
            self.overloaded, self._below_since_ns = True, None
            self.episodes += 1
            return self._event(True)
        if self.overloaded:
            self.overloaded_ns += self._window.bucket_ns
            if over:
                self._below_since_ns = None
            elif self._below_since_ns is None:
                self._below_since_ns = now_ns
            if self._below_since_ns is not None and now_ns - self._below_since_ns >= self.recovery_ns:
                self.overloaded, self._below_since_ns = False, None
                return self._event(False)
        return None

    def _event(self, overloaded: bool) -> OverloadEvent:
        from dataclasses import replace

        self.last = replace(self.last, overloaded=overloaded)
        return self.last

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


def _p90(counts: list) -> int | None:
    """The p90 of a histogram ``counts[d]`` (None if empty)."""
    rank, seen = math.ceil(0.9 * sum(counts)), 0
    if rank == 0:
        return None
    for d, count in enumerate(counts):
        seen += count
        if seen >= rank:
            return d
    return None


class LoopDelayMonitor:
    """The loop delay a controller's answers had, p90 over a sliding 1 s window [control periods].

    For the answer to the state stamped ``t_k``: ``d = g + n``, where ``g`` is the number of
    periods between the stamps of the previous answered state and this one (1 when every state
    is answered) and ``n`` the periods from ``t_k`` to the first period this answer acts in
    (0 in the composed layout: the plant integrates period ``k`` after the answer; in three
    processes ``ceil(age / T)`` for an answer that left the controller ``age`` after ``t_k``:
    it acts from the first plant tick after it arrives). ``d`` is then the age, in periods, of
    the oldest command that drove a period since the previous answer: the previous command
    acted until this one took over (docs/reliability.md). ``d = 1`` is the lockstep loop. A gap
    longer than ``max_gap_periods`` (a restart after stale states or a brake) gives no sample.

    Parameters
    ----------
    period_ns : int
        Control period [ns].
    max_gap_periods : int
        Longest gap between answered states that still counts [periods].
    window_ns : int
        Length of the sliding window [ns] (1 s).
    """

    def __init__(self, period_ns: int, max_gap_periods: int = 50, window_ns: int = 1_000_000_000):
        self.period_ns = int(period_ns)
        self.max_gap_periods = int(max_gap_periods)
        self._last_stamp: int | None = None
        # buckets of the counts of d = 0 (unused) .. MAX_SCHEDULED_DELAY + 1 (beyond the schedule)
        self._window = _Window(int(window_ns) // BUCKETS, lambda: [0] * (MAX_SCHEDULED_DELAY + 2))
        self.p90: int | None = None  # of the last full window
        self._recent = [0] * RECENT_ANSWERS  # the last answers' d (ring), and their histogram
        self._recent_counts = [0] * (MAX_SCHEDULED_DELAY + 2)
        self._recent_n = 0
        self.updates = 0  # evaluations of the window so far
        self.max_d = 0

    def acts_after_periods(self, age_ns: int, handed_over: bool) -> int:
        """Periods after the state's deadline at which a command ``age_ns`` [ns] after the state acts.

        Handed over inside the process (composed), it acts within the state's own period (0); published to
        another process, from the first plant tick after it arrives, ``ceil(age / T)`` (at least 1).
        """
        return 0 if handed_over else max(1, math.ceil(age_ns / self.period_ns))

    def answer(self, stamp_ns: int, acts_after_periods: int) -> int | None:
        """Record the answer to the state stamped ``stamp_ns``; returns its ``d`` (None: no sample)."""
        last = self._last_stamp
        if last is not None and stamp_ns <= last:  # not newer than the last answer: nothing to measure
            return None
        self._last_stamp = stamp_ns
        self._roll(stamp_ns)
        if last is None:
            return None
        gap = (stamp_ns - last + self.period_ns // 2) // self.period_ns
        if gap > self.max_gap_periods:
            return None
        d = gap + max(0, int(acts_after_periods))
        binned = min(d, MAX_SCHEDULED_DELAY + 1)
        self._window.current[binned] += 1
        slot = self._recent_n % RECENT_ANSWERS
        if self._recent_n >= RECENT_ANSWERS:
            self._recent_counts[self._recent[slot]] -= 1
        self._recent[slot] = binned
        self._recent_counts[binned] += 1
        self._recent_n += 1
        self.max_d = max(self.max_d, d)
        return d

    def recent_median(self) -> int | None:
        """The median ``d`` of the last :data:`RECENT_ANSWERS` answers (None before that many)."""
        if self._recent_n < RECENT_ANSWERS:
            return None
        seen = 0
        for d, count in enumerate(self._recent_counts):
            seen += count
            if 2 * seen >= RECENT_ANSWERS:
                return d
        return None

    def _roll(self, now_ns: int) -> None:
        if not self._window.roll(now_ns):
            return
        buckets = self._window.buckets
        totals = [sum(c[i] for c in buckets) for i in range(MAX_SCHEDULED_DELAY + 2)]
        if sum(totals) == 0:
            return
        self.updates += 1
        self.p90 = _p90(totals)

    def report(self) -> dict:
        """Diagnostics: the p90 and the largest ``d`` measured [periods]."""
        return {} if self.p90 is None else {"loop_delay_p90_periods": self.p90, "loop_delay_max_periods": self.max_d}


class GainScheduler:
    """Which design delay of the gain schedule to run, from the measured loop delay, with hysteresis.

    Up at once: a p90 delay above the design delay running switches to the gains for that delay
    (at most the schedule's largest). Down only after the load has gone: the gains of a smaller
    delay only once every p90 for ``recovery_s`` was below the delay running, and then to the
    largest of them; never below ``base``, the delay the parameter file's gains were designed for.

    Parameters
    ----------
    base : int
        ``realtime.design_delay_periods`` [periods].
    delays : iterable of int
        The delays the schedule has gains for.
    recovery_s : float
        Hysteresis of the way down [s].
    """

    def __init__(self, base: int, delays, recovery_s: float):
        self.base = int(base)
        self.delays = sorted({int(d) for d in delays if int(d) > self.base})
        self.recovery_ns = int(recovery_s * 1e9)
        self.current = self.base
        self.switches = 0
        self._below_since: int | None = None
        self._below_max = self.base

    def _design_for(self, d: int) -> int:
        """The smallest design delay >= ``d`` (the largest there is, or ``base``)."""
        if d <= self.base or not self.delays:
            return self.base
        return next((x for x in self.delays if x >= d), self.delays[-1])

    def update(self, now_ns: int, p90: int | None, recent: int | None = None) -> int | None:
        """Feed the measured delays at ``now_ns`` [ns]; returns the new design delay on a switch, else None.

        ``p90``: over the last second; ``recent``: the median of the last answers
        (:meth:`LoopDelayMonitor.recent_median`, the fast way up). The larger of the two counts.
        """
        measured = [x for x in (p90, recent) if x is not None]
        if not measured:
            return None
        wanted = self._design_for(max(measured))
        if wanted > self.current:
            self._below_since = None
            return self._switch(wanted)
        if wanted == self.current:
            self._below_since = None
            return None
        if self._below_since is None:
            self._below_since, self._below_max = now_ns, wanted
        self._below_max = max(self._below_max, wanted)
        if now_ns - self._below_since >= self.recovery_ns:
            self._below_since = None
            return self._switch(self._below_max)
        return None

    def _switch(self, d: int) -> int:
        self.current = d
        self.switches += 1
        return d
