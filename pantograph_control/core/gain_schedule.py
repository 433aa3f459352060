"""The gain schedule over the loop delay: gains designed for d = 1..8, switched to by the measured delay.

``config/delay_schedule.yaml`` (written by ``python -m pantograph_control.tools.tuning
--write-delay-schedule``) holds, for each design delay ``d``, the gains of the tuning procedure for
a loop delay of ``d`` periods. :class:`DelayGainSchedule` builds one complete
:class:`~pantograph_control.core.control_loop.ControllerConfig` per entry from the node's parameter
document at start-up (and again after a parameter change, never in a tick, keeping the delay it
measured), measures the loop delay of the answers
(:class:`~pantograph_control.core.loop_health.LoopDelayMonitor`) and says which configuration to hand to :meth:`ControlLoop.reconfigure
<pantograph_control.core.control_loop.ControlLoop.reconfigure>` (a reference; the loop's bumpless
handover does the rest) when :class:`~pantograph_control.core.loop_health.GainScheduler` decides
(docs/reliability.md, "Overload: loud and safe").
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, Callable, Mapping

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.loop_health import GainScheduler, LoopDelayMonitor

__all__ = ["DELAY_SCHEDULE_FILE", "load_delay_schedule", "scheduled_document", "DelayGainSchedule"]

#: The package's schedule (share-relative path).
DELAY_SCHEDULE_FILE = "config/delay_schedule.yaml"


def load_delay_schedule(path=None, control_hz: float | None = None) -> dict[int, dict]:
    """``{d: controller gains mapping}`` of a schedule file (default: the package's).

    A design delay counts control periods, so the gains hold only at the rate they were designed
    for: with ``control_hz`` given, the file's ``control_hz`` must be that rate.

    Raises
    ------
    ConfigError
        A missing file, a ``control_hz`` other than the one asked for, no ``schedule:`` list, a delay
        that is not an integer >= 1 or repeats, an entry without ``controller:``.
    """
    import yaml

    from pantograph_control.core.settings import find_share_file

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
        schedule[d] = dict(entry["controller"])
    return schedule


def scheduled_document(document: Mapping[str, Any], gains: Mapping[str, Any]) -> dict:
    """The node's parameter document with each controller's gains from a schedule entry.

    The active type, the payload estimation and every other key stay the document's.
    """
    out = copy.deepcopy(dict(document))
    controller = out.setdefault("controller", {})
    for name, section in gains.items():
        controller[name] = copy.deepcopy(dict(section))
    return out


class DelayGainSchedule:
    """Prebuilt configurations per design delay, and the switch the measured delay calls for.

    Parameters
    ----------
    build : callable
        ``build(document) -> ControllerConfig`` (the node's :func:`build_controller_config`).
    document : mapping
        The node's parameter document (its gains are those of ``base``).
    schedule : mapping
        ``{d: gains}`` (:func:`load_delay_schedule`).
    base : int
        ``realtime.design_delay_periods``: the delay the document's gains were designed for.
    hold_s : float
        ``realtime.gain_schedule_hold_s`` (hysteresis of the way back).
    period_ns : int
        Control period [ns].
    max_gap_periods : int
        Longest gap between answered states that still measures a delay [periods]
        (the state timeout: a longer one is a restart).
    """

    def __init__(self, build: Callable[[Mapping], Any], document: Mapping, schedule: Mapping[int, Mapping],
                 base: int, hold_s: float, period_ns: int, max_gap_periods: int = 50):
        self._build = build
        self._schedule = dict(schedule)
        self.base = int(base)
        self.delay = LoopDelayMonitor(period_ns, max_gap_periods)
        self.scheduler = GainScheduler(self.base, self._schedule, hold_s)
        self.configs: dict[int, Any] = {}
        self.rebuild(document)

    def rebuild(self, document: Mapping, base_config: Any = None) -> Any:
        """Build every configuration from ``document`` (start-up, a parameter change); the one to run now.

        The delay measured and the design delay running are kept (a controller switch under a delay
        of 5 starts the new controller on its gains for ``d = 5``); ``document``'s own gains are those
        of ``base``. Outside the tick (about 0.7 ms a configuration here): the tick only swaps
        references. ``base_config``: ``document``'s configuration, if built already.
        """
        configs = {self.base: base_config if base_config is not None else self._build(copy.deepcopy(dict(document)))}
        for d in self.scheduler.delays:
            configs[d] = self._build(scheduled_document(document, self._schedule[d]))
        self.configs = configs
        return configs[self.current]

    def scheduled_names(self, names) -> list[str]:
        """Those of the dotted parameter ``names`` whose values the schedule replaces above ``base``.

        The gains of each controller the schedule has (``controller.ffopid.Kp``): set by a user,
        they are the gains for ``base`` only.
        """
        return [name for name in names
                if (parts := name.split("."))[0] == "controller" and len(parts) > 2 and parts[1] in self.controllers]

    def gains_note(self, controller: str, names) -> str:
        """What a parameter change's log adds on the gains ``controller`` runs (empty at ``base``).

        ``names``: the parameters changed; those of them the schedule replaces are said to be the
        gains for ``base``, which run once the measured delay is back to it.
        """
        d = self.current
        if d <= self.base:
            return ""
        if controller not in self.controllers:
            return f", on its parameters' gains: {DELAY_SCHEDULE_FILE} has none for the delay measured, d = {d}"
        note = f", on its gains for the loop delay measured, d = {d} ({DELAY_SCHEDULE_FILE})"
        user_gains = self.scheduled_names(names)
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
        # (only then can the recent median exceed the delay running): a few us on other ticks.
        if monitor.updates == updates and (d is None or d <= self.scheduler.current):
            return None
        d = self.scheduler.update(stamp_ns, monitor.p90, monitor.recent_median())
        return None if d is None else (d, self.configs[d])

    def report(self) -> dict:
        """Diagnostics: the delay measured, the design delay running and the switches."""
        return {**self.delay.report(), "gain_schedule_delay_periods": self.current,
                "gain_schedule_switches": self.switches}
