"""When the controller node answers (docs/reliability.md): real time keeps the newest state, one older than
``state_timeout_s`` suspends the loop; lockstep waits for a covering window, a repeated state gets the cached answer."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

__all__ = ["STALE", "TRACKING_STATES", "Answer", "ControllerSupervisor", "degraded_reason"]

#: Status while the newest joint state is older than ``state_timeout_s``.
STALE = "joint states stale"
#: Statuses of a loop that commands normally.
TRACKING_STATES = ("tracking", "holding the last setpoint")
#: :meth:`ControllerSupervisor.lockstep_state` for a state already answered: publish the cached command again.
REPEAT = "repeat"


@dataclass(frozen=True)
class Answer:
    """A command to publish: the stamp of the state it answers, its setpoint's time [ns], the ``StepOutput``."""

    command_stamp_ns: int
    tick_ns: int
    output: Any


def degraded_reason(values, design_delay_periods: int, period_ns: int) -> str:
    """Why the real-time loop's diagnostics ``values`` say it is degraded ('' if not): under 90 % of the states
    answered, or a state-to-command p50 above ``design_delay_periods`` periods of ``period_ns`` [ns]."""
    reasons = []
    answered = values.get("states_answered_fraction")
    if answered is not None and answered < 0.9:
        reasons.append(f"{100 * answered:.0f} % of the states answered")
    p50 = values.get("state_to_command_p50_ms")
    if p50 is not None and p50 > design_delay_periods * 1e-6 * period_ns:
        reasons.append(f"state-to-command latency p50 {p50:.2f} ms")
    return ", ".join(reasons)


class ControllerSupervisor:
    """The controller node's answering rules around a ``ControlLoop``, lockstep's or real time's; ``warn(text)``
    is called once when the states become stale; ``status`` says what the loop does, ``counters`` count."""

    def __init__(self, loop, lockstep: bool, warn: Callable[[str], None] | None = None):
        self.loop = loop
        self.lockstep = lockstep
        self._warn = warn or (lambda text: None)
        self.status = "waiting for joint states"
        self.counters = dict(commands=0, rejected_states=0, rejected_windows=0, stale_ticks=0,
                             no_setpoint_ticks=0, saturated_ticks=0, holding_ticks=0, repeats=0)
        self._state = None  # (stamp_ns, q, qd, arrival wall ns): newest (real time) or waiting (lockstep)
        self._answered_ns: int | None = None  # lockstep: stamp of the state answered last

    def window(self, window) -> Answer | None:
        """Merge a setpoint window (or raise the loop's ``SetpointRefused``); in lockstep, a waiting state's answer."""
        self.loop.add_window(window)
        if self.lockstep and self._state is not None:
            return self._lockstep_answer()
        return None

    def refused_state(self) -> None:
        """Count a joint state the node could not convert."""
        self.counters["rejected_states"] += 1

    def refused_window(self) -> None:
        """Count a setpoint window refused (not convertible, or outside the workspace)."""
        self.counters["rejected_windows"] += 1

    def realtime_state(self, stamp_ns: int, q, qd, arrival_ns: int, braked: bool) -> None:
        """Keep the newest state (real time); ``braked``: the plant's holding brake is engaged."""
        self._state = (stamp_ns, q, qd, arrival_ns)
        self.loop.plant_braked = braked  # braked robot: restart from it (docs/reliability.md)

    def lockstep_state(self, stamp_ns: int, q, qd):
        """A lockstep state: its :class:`Answer`, :data:`REPEAT`, or None (waits, or an older state)."""
        if self._answered_ns is not None and stamp_ns <= self._answered_ns:
            if stamp_ns == self._answered_ns:
                self.counters["repeats"] += 1
                return REPEAT  # the plant re-sent a state already answered: compute nothing
            return None
        self._state = (stamp_ns, q, qd, 0)
        return self._lockstep_answer()

    @property
    def newest_stamp_ns(self) -> int | None:
        return None if self._state is None else self._state[0]

    def stale(self, now_wall_ns: int) -> bool:
        """True (and commanding suspended) if there is no state, or the newest is older than ``state_timeout_s``."""
        if self._state is None:
            self.status = "waiting for joint states"
            return True
        if now_wall_ns - self._state[3] > self.loop.config.state_timeout_ns:
            # Stale state: stop commanding (the plant's watchdog brakes) and restart fresh later.
            if self.status != STALE:
                self._warn(f"{STALE}: commanding stopped")
            self.status = STALE
            self.counters["stale_ticks"] += 1
            self.loop.suspend()
            return True
        return False

    def answer_newest(self, tick_ns: int | None = None) -> Answer | None:
        """Answer the newest state with the setpoint of ``tick_ns`` (default: the state's own time)."""
        stamp_ns, q, qd, _ = self._state
        return self._answer(stamp_ns, stamp_ns if tick_ns is None else tick_ns, q, qd)

    def _lockstep_answer(self) -> Answer | None:
        stamp_ns, q, qd, _ = self._state
        answer = self._answer(stamp_ns, stamp_ns, q, qd)
        if answer is None:
            self.status = "waiting for a setpoint covering the state's time"
            return None  # answered when the window arrives
        self._state = None
        self._answered_ns = stamp_ns
        return answer

    def _answer(self, stamp_ns: int, tick_ns: int, q, qd) -> Answer | None:
        out = self.loop.step(tick_ns, q, qd)
        if out is None:
            if not self.lockstep:
                self.status = self.loop.idle_reason  # e.g. "waiting for a trajectory"
                self.counters["no_setpoint_ticks"] += 1
            return None
        self.status = TRACKING_STATES[1] if out.holding else TRACKING_STATES[0]
        self.counters["commands"] += 1
        self.counters["saturated_ticks"] += int(out.saturated)
        self.counters["holding_ticks"] += int(out.holding)
        return Answer(stamp_ns, tick_ns, out)
