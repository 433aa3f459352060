"""The gain schedule over the loop delay: gains designed for d = 1..8, switched to by the measured delay.

:class:`LoopDelayMonitor` measures the delay, :class:`GainScheduler` picks the design delay with hysteresis,
:class:`DelayGainSchedule` holds one prebuilt ``ControllerConfig`` per entry of ``config/delay_schedule.yaml``
(docs/reliability.md, "Overload: loud and safe").
"""

from __future__ import annotations

import bisect
import collections
import itertools
import math
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Mapping

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.loop_health import BUCKETS, BucketWindow, nearest_rank

__all__ = ["DELAY_SCHEDULE_FILE", "MAX_SCHEDULED_DELAY", "load_delay_schedule", "scheduled_settings",
           "LoopDelayMonitor", "GainScheduler", "DelayGainSchedule"]

#: The package's schedule (share-relative path).
DELAY_SCHEDULE_FILE = "config/delay_schedule.yaml"
#: Largest loop delay of the gain schedule [control periods] (config/delay_schedule.yaml).
MAX_SCHEDULED_DELAY = 8
#: The way up also looks at the median delay of this many last answers (faster than the 1 s p90).
RECENT_ANSWERS = 4


def load_delay_schedule(path=None, control_hz: float | None = None) -> dict[int, dict]:
    """``{d: {controller: gains section}}`` of a schedule file (default: the package's; each section validated
    over its controller's preset), designed for ``control_hz`` [Hz] if given (a delay counts periods);
    ConfigError for a missing or malformed file or another rate."""
    import yaml

    from pantograph_control.core.controllers.gains import ControllerSettings
    from pantograph_control.core.parameter_file import find_share_file

    path = Path(path) if path is not None else Path(find_share_file(DELAY_SCHEDULE_FILE))
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"gain schedule {path}: {exc}") from None
    designed_hz = document.get("control_hz") if isinstance(document, Mapping) else None
    if control_hz is not None and designed_hz != control_hz:
        raise ConfigError(f"gain schedule {path} is designed for control_hz {designed_hz!r} Hz, the loop runs at "
                          f"{control_hz:g} Hz (regenerate it with tuning --control-hz {control_hz:g})")
    entries = document.get("schedule") if isinstance(document, Mapping) else None
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"gain schedule {path}: expected a non-empty 'schedule:' list")
    schedule: dict[int, dict] = {}
    for k, entry in enumerate(entries):
        d = entry.get("loop_delay_periods") if isinstance(entry, Mapping) else None
        if isinstance(d, bool) or not isinstance(d, int) or d < 1 or d in schedule:
            raise ConfigError(f"gain schedule {path}: entry {k} needs a new integer loop_delay_periods >= 1, got {d!r}")
        if not isinstance(entry.get("controller"), Mapping):
            raise ConfigError(f"gain schedule {path}: entry {k} (d = {d}) has no controller: gains")
        try:
            sections = ControllerSettings.from_mapping(entry["controller"]).sections
        except ConfigError as exc:
            raise ConfigError(f"gain schedule {path}: entry {k} (d = {d}): {exc}") from None
        schedule[d] = {name: sections[name] for name in entry["controller"]}
    return schedule


def scheduled_settings(settings, gains: Mapping[str, Any]):
    """``settings`` with the controllers' gains of a schedule entry (:func:`load_delay_schedule`), all else kept."""
    controller = settings.controller
    return replace(settings, controller=replace(controller, sections={**controller.sections, **gains}))


class LoopDelayMonitor:
    """The loop delay ``d = g + n`` of a controller's answers, p90 over a sliding 1 s window [control periods].

    ``g``: periods between the stamps of the previous answered state and this one; ``n``: periods from the
    stamp to the first period the answer acts in (docs/reliability.md). A gap over ``max_gap_periods`` is no sample.
    """

    def __init__(self, period_ns: int, max_gap_periods: int = 50, window_ns: int = 1_000_000_000):
        self.period_ns = int(period_ns)
        self.max_gap_periods = int(max_gap_periods)
        self._last_stamp: int | None = None
        # buckets of the counts of d = 0 (unused) .. MAX_SCHEDULED_DELAY + 1 (beyond the schedule)
        self._window = BucketWindow(int(window_ns) // BUCKETS, lambda: [0] * (MAX_SCHEDULED_DELAY + 2))
        self.p90: int | None = None  # of the last full window
        self._recent: collections.deque = collections.deque(maxlen=RECENT_ANSWERS)  # the last answers' d (binned)
        self.updates = 0  # evaluations of the window so far
        self.max_d = 0

    def acts_after_periods(self, age_ns: int, handed_over: bool) -> int:
        """``n`` of a command ``age_ns`` [ns] after its state: 0 handed over in the process, else ``ceil(age / T)``."""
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
        self._recent.append(binned)
        self.max_d = max(self.max_d, d)
        return d

    def recent_median(self) -> int | None:
        """The median ``d`` of the last :data:`RECENT_ANSWERS` answers (None before that many)."""
        return nearest_rank(sorted(self._recent), 0.5) if len(self._recent) == RECENT_ANSWERS else None

    def _roll(self, now_ns: int) -> None:
        if not self._window.roll(now_ns):
            return
        totals = [sum(column) for column in zip(*self._window.buckets)]
        if sum(totals) == 0:
            return
        self.updates += 1
        # The smallest d whose cumulative count reaches the p90's rank.
        self.p90 = bisect.bisect_left(list(itertools.accumulate(totals)), math.ceil(0.9 * sum(totals)))

    def report(self) -> dict:
        """Diagnostics: the p90 and the largest ``d`` measured [periods]."""
        return {} if self.p90 is None else {"loop_delay_p90_periods": self.p90, "loop_delay_max_periods": self.max_d}


class GainScheduler:
    """Which design delay to run: up at once, down after ``recovery_s`` [s] below it, never below ``base``.

    ``base`` is ``realtime.design_delay_periods``; ``delays`` those the schedule has gains for.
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
        """Feed the p90 and recent median delays at ``now_ns`` [ns] (the larger counts); a new design delay or None."""
        measured = [x for x in (p90, recent) if x is not None]
        if not measured:
            return None
        wanted = self._design_for(max(measured))
        if wanted >= self.current:
            self._below_since = None
            return self._switch(wanted) if wanted > self.current else None
        if self._below_since is None:
            self._below_since, self._below_max = now_ns, wanted
        self._below_max = max(self._below_max, wanted)
        if now_ns - self._below_since < self.recovery_ns:
            return None
        self._below_since = None
        return self._switch(self._below_max)

    def _switch(self, d: int) -> int:
        self.current, self.switches = d, self.switches + 1
        return d


class DelayGainSchedule:
    """Prebuilt configurations per design delay, and the switch the measured delay calls for.

    ``build(settings) -> ControllerConfig`` builds one per entry of ``schedule`` (``{d: gains}``) from the
    node's ``settings``, whose own gains are those of ``base`` (``realtime.design_delay_periods``); ``hold_s``:
    ``realtime.gain_schedule_hold_s`` [s].
    """

    def __init__(self, build: Callable[[Any], Any], settings, schedule: Mapping[int, Mapping],
                 base: int, hold_s: float, period_ns: int, max_gap_periods: int = 50):
        self._build = build
        self._schedule = dict(schedule)
        self.base = int(base)
        self.delay = LoopDelayMonitor(period_ns, max_gap_periods)
        self.scheduler = GainScheduler(self.base, self._schedule, hold_s)
        self.configs: dict[int, Any] = {}
        self.rebuild(settings)

    def rebuild(self, settings, base_config: Any = None) -> Any:
        """Build every configuration from ``settings`` (off the tick; ``base_config``: its own, if built); the one
        to run now."""
        configs = {self.base: base_config if base_config is not None else self._build(settings)}
        configs.update((d, self._build(scheduled_settings(settings, self._schedule[d]))) for d in self.scheduler.delays)
        self.configs = configs
        return configs[self.current]

    def gains_note(self, controller: str, names) -> str:
        """What the log of a change of ``names`` adds on the gains ``controller`` runs (empty at ``base``)."""
        d = self.current
        if d <= self.base:
            return ""
        controllers = self.controllers
        if controller not in controllers:
            return f", on its parameters' gains: {DELAY_SCHEDULE_FILE} has none for the delay measured, d = {d}"
        note = f", on its gains for the loop delay measured, d = {d} ({DELAY_SCHEDULE_FILE})"
        # The dotted names the schedule replaces above base (controller.ffopid.Kp).
        user_gains = [name for name in names
                      if (parts := name.split("."))[0] == "controller" and len(parts) > 2 and parts[1] in controllers]
        if user_gains:
            note += (f"; {user_gains} are the gains for d = {self.base} (the file's design delay): "
                     "they run once the measured delay is back to it")
        return note

    @property
    def controllers(self) -> set[str]:
        """The controllers the schedule has gains for (``ffopid``); another runs on its own everywhere."""
        return {name for gains in self._schedule.values() for name in gains}

    @property
    def current(self) -> int:
        """The design delay of the gains running [periods]."""
        return self.scheduler.current

    @property
    def switches(self) -> int:
        """Switches so far."""
        return self.scheduler.switches

    def answer(self, stamp_ns: int, acts_after_periods: int):
        """Record an answer (:meth:`LoopDelayMonitor.answer`); ``(d, config)`` to switch to, or None."""
        monitor = self.delay
        updates = monitor.updates
        d = monitor.answer(stamp_ns, acts_after_periods)
        # The scheduler only when the 1 s window moved (every 100 ms) or an answer came late
        # (only then can the recent median exceed the delay running).
        if monitor.updates == updates and (d is None or d <= self.scheduler.current):
            return None
        d = self.scheduler.update(stamp_ns, monitor.p90, monitor.recent_median())
        return None if d is None else (d, self.configs[d])

    def report(self) -> dict:
        """Diagnostics: the delay measured, the design delay running and the switches."""
        return {**self.delay.report(), "gain_schedule_delay_periods": self.current,
                "gain_schedule_switches": self.switches}
