"""The plant node's loop without ROS: command rules, holding-brake watchdog and the plant clock.

Times are integer nanoseconds on a monotonic clock; each entry point returns a :class:`LoopOutput`
saying what to publish, so a fake clock drives it. Rules: ``docs/reliability.md``; the real-time
clock: ``docs/ros_interface.md``.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, Sequence

import numpy as np

from pantograph_sim.urdf import SLIDER_JOINTS

__all__ = ["MAX_CATCH_UP_STEPS", "MIN_REAL_TIME_FACTOR", "RTF_WINDOW_NS", "ForceCommandRefused", "PlantSample",
           "LoopOutput", "NOTHING", "check_force_command", "plant_braked", "resolve_start_point", "PlantLoop"]

#: Real time: at most this many control periods are stepped in one tick; a longer backlog is dropped [-].
MAX_CATCH_UP_STEPS = 3

#: Real time: below this simulated-per-wall time over :data:`RTF_WINDOW_NS`, the plant reports ERROR [-].
MIN_REAL_TIME_FACTOR = 0.95

#: Real time: wall time over which the real-time factor is measured [ns].
RTF_WINDOW_NS = 1_000_000_000


class ForceCommandRefused(ValueError):
    """A force command was refused; ``counter`` names the diagnostics counter it is counted in."""

    def __init__(self, message: str, counter: str):
        super().__init__(message)
        self.counter = counter


def check_force_command(names: Sequence[str], effort: Sequence[float]) -> np.ndarray:
    """The force [N] (x, y, z) of a command with joint ``names`` and ``effort``.

    :class:`ForceCommandRefused` (``refused_names``, ``refused_size``, ``refused_nonfinite``); reordered names
    are refused, not reordered (``docs/reliability.md``).
    """
    if tuple(names) != SLIDER_JOINTS:
        raise ForceCommandRefused(f"force_command names must be {list(SLIDER_JOINTS)} in this order, "
                                  f"got {list(names)}", "refused_names")
    force = np.array(effort, dtype=float)
    if force.shape != (3,):
        raise ForceCommandRefused(f"force_command.effort must have 3 entries (x, y, z), got {force.size}",
                                  "refused_size")
    if not np.isfinite(force).all():
        raise ForceCommandRefused(f"force_command.effort must be finite, got {force.tolist()}", "refused_nonfinite")
    return force


def plant_braked(effort) -> bool:
    """True if the applied efforts [N] of a plant state say its holding brake is engaged: the plant's
    convention, exactly zero on all three (no force that holds or moves the robot is, with gravity along -y)."""
    return len(effort) == 3 and effort[0] == 0.0 and effort[1] == 0.0 and effort[2] == 0.0


def resolve_start_point(initial_position_m, trajectory_name: str, trajectory_settings, kinematics) -> np.ndarray:
    """The plant's initial slider configuration [m]: ``initial_position_m``, or with all zeros the desired
    point at t = 0 of trajectory ``trajectory_name`` (built here: start-up only).

    ConfigError if it lacks 3 entries, WorkspaceError if it is outside the workspace.
    """
    from pantograph_control.core.schema import ConfigError
    from pantograph_control.core.trajectories import make_trajectory

    initial = np.asarray(initial_position_m, dtype=float)
    if initial.shape != (3,):
        raise ConfigError(f"initial_position_m must have 3 entries (x, y, z), got {initial.tolist()}")
    if not np.any(initial):
        trajectory = make_trajectory(trajectory_name, trajectory_settings, kinematics)
        initial = trajectory.sample_many([0.0])[0][0]  # as run_closed_loop: the desired point at t_0
    return kinematics.check_workspace(initial, "initial_position_m")


@dataclass(frozen=True)
class PlantSample:
    """One published plant state: stamp [ns], slider q [m], qd [m/s], applied effort [N], E [m]."""

    stamp_ns: int
    q_m: np.ndarray
    qd_m_s: np.ndarray
    effort_N: np.ndarray
    end_effector_m: np.ndarray


@dataclass(frozen=True)
class LoopOutput:
    """What the node publishes after a call into :class:`PlantLoop`: ``state`` or None; ``repeat``: the
    previous one again (lockstep resend: ``/clock`` and ``joint_states`` only); ``report``: diagnostics now."""

    state: PlantSample | None = None
    repeat: bool = False
    report: bool = False


#: Nothing to publish.
NOTHING = LoopOutput()

_COUNTERS = ("commands", "refused_names", "refused_size", "refused_nonfinite", "refused_stale", "refused_future",
             "ignored_repeats", "brake_engagements", "brake_releases", "resends", "catch_up_steps",
             "late_ticks", "dropped_steps", "backlog_drops", "real_time_losses")


#: A logger that drops every message.
_NO_LOGGER = SimpleNamespace(**dict.fromkeys(("info", "warning", "error"), lambda message, **kwargs: None))


class PlantLoop:
    """Command acceptance, holding brake, watchdog and clock of the plant, on integer nanoseconds.

    ``plant`` (a :class:`~pantograph_sim.plant.Plant` or alike, its ``braked`` the brake's one record) steps
    one period ``period_ns`` [ns] per ``step``. Lockstep: one step per command answering the newest state,
    the state resent after ``resend_after_ns`` [ns] of silence. Real time: a tick integrates every period up
    to the newest deadline passed, the newest command held; a command older than ``command_timeout_s`` [s],
    or none for as long, engages the brake; a backlog above ``max_catch_up_steps`` is dropped and the epoch
    moves on; below :data:`MIN_REAL_TIME_FACTOR` over :data:`RTF_WINDOW_NS` the plant reports itself degraded.
    ``logger``: rclpy-style (refusals throttled).
    """

    def __init__(self, plant, period_ns: int, *, lockstep: bool, command_timeout_s: float,
                 resend_after_ns: int = 200_000_000, max_catch_up_steps: int = MAX_CATCH_UP_STEPS, logger=None):
        if int(period_ns) <= 0 or int(max_catch_up_steps) < 1:
            raise ValueError(f"period_ns must be > 0 and max_catch_up_steps >= 1, got {period_ns}, "
                             f"{max_catch_up_steps}")
        self.plant = plant
        self.period_ns = int(period_ns)
        self.lockstep = bool(lockstep)
        self.command_timeout_s = float(command_timeout_s)
        self.resend_after_ns = int(resend_after_ns)
        self.max_catch_up_steps = int(max_catch_up_steps)
        self._logger = logger if logger is not None else _NO_LOGGER
        self.steps = 0  # control periods simulated
        self.counters = dict.fromkeys(_COUNTERS, 0)
        self.last_refusal = ""
        self.last_reasons: dict[str, str] = {}  # counter -> reason of its last refusal
        self.failure: str | None = None
        self.brake_engaged_sim_s: float | None = None
        self.state_stamp_ns: int | None = None  # newest state published
        self.latency_ns: list[int] = []  # real time: state stamp -> command arrival [ns]
        self._command: np.ndarray | None = None  # newest valid command (real time)
        self._command_time_ns = 0  # monotonic time it was accepted
        self._command_stamp_ns = -1  # stamp of the command in use (real time)
        self._brake_stamp_ns = -1  # stamp of the first state published with the brake engaged
        self._epoch_ns = 0  # monotonic time of step 0 (real time)
        self._stamp_offset_ns = 0  # stamp time - monotonic time
        self._last_output_ns = 0
        self._last_sample: PlantSample | None = None
        self._published_steps = 0  # real time: steps integrated when the newest state was published
        self.real_time_factor: float | None = None  # real time: over the last window (None before one)
        self.degraded: str | None = None  # real time: why the plant cannot keep real time, or None
        self._window = (0, 0, 0, None)  # real time: (monotonic ns, steps, dropped, (thread, its CPU ns)) at its start

    def start(self, now_ns: int, stamp_now_ns: int = 0) -> LoopOutput:
        """Start the clock at monotonic ``now_ns`` (stamp clock: ``stamp_now_ns``); lockstep: the state at 0.

        Real time: step ``k`` is due at ``now_ns + k T``, stamped ``stamp_now_ns + k T``.
        """
        self._last_output_ns = now_ns
        if self.lockstep:
            return self._output(0, now_ns)
        self._epoch_ns = int(now_ns)
        self._stamp_offset_ns = int(stamp_now_ns) - int(now_ns)
        self._command_time_ns = int(now_ns)
        self._window = (int(now_ns), self.steps, self.counters["dropped_steps"], None)
        return NOTHING

    @property
    def braking(self) -> bool:
        """True while the plant's holding brake is engaged (the plant's own state, not a copy)."""
        return bool(self.plant.braked)

    def next_deadline_ns(self) -> int:
        """Real time: monotonic time [ns] of the first deadline whose state is not published yet."""
        return self._epoch_ns + (self._published_steps + 1) * self.period_ns

    def lateness_ns(self, now_ns: int) -> int:
        """Real time: ``now_ns`` minus the first unpublished deadline [ns] (a period or more: states skipped)."""
        return int(now_ns - self.next_deadline_ns())

    def sim_time_ns(self) -> int:
        """Simulated time [ns]: steps times the period."""
        return self.steps * self.period_ns

    def command(self, stamp_ns: int, names: Sequence[str], effort: Sequence[float], now_ns: int) -> LoopOutput:
        """A force command arrived at monotonic ``now_ns``, stamped with the state it answers."""
        try:
            force = check_force_command(names, effort)
        except ForceCommandRefused as exc:
            self.refuse(exc.counter, str(exc))
            return NOTHING
        if self.failure is not None:
            return NOTHING
        if self.state_stamp_ns is None or stamp_ns > self.state_stamp_ns:
            self.refuse("refused_future", f"stamp {stamp_ns} ns is ahead of the newest state "
                                           f"{self.state_stamp_ns} ns (answers a state never published)")
            return NOTHING
        if self.lockstep:
            if stamp_ns != self.state_stamp_ns:
                # An answer to an older state: a repeat (or a flood), not this step's.
                self.counters["ignored_repeats"] += 1
                return NOTHING
            self.counters["commands"] += 1
            if not self._step(force):
                return LoopOutput(report=True)
            return self._output(self.sim_time_ns(), now_ns)
        stamp_now_ns = now_ns + self._stamp_offset_ns
        age_s = (stamp_now_ns - stamp_ns) * 1e-9
        stale = None
        if age_s > self.command_timeout_s:
            stale = f"command is {age_s * 1e3:.1f} ms old (> command_timeout_s)"
        elif stamp_ns < self._command_stamp_ns:
            stale = f"stamp {stamp_ns} ns is older than the command in use ({self._command_stamp_ns} ns)"
        elif self.braking and stamp_ns < self._brake_stamp_ns:
            stale = f"stamp {stamp_ns} ns answers a state from before the brake engaged ({self._brake_stamp_ns} ns)"
        if stale is not None:
            self.refuse("refused_stale", stale)
            return NOTHING
        self._command_stamp_ns = stamp_ns
        self.counters["commands"] += 1
        self.latency_ns.append(stamp_now_ns - stamp_ns)
        if len(self.latency_ns) > 100000:
            del self.latency_ns[:50000]
        self._command = force
        self._command_time_ns = now_ns
        return NOTHING

    def tick(self, now_ns: int) -> LoopOutput:
        """Real time: integrate up to the newest deadline passed by ``now_ns`` and return its state (class notes)."""
        if self.failure is not None:
            return NOTHING
        index = (now_ns - self._epoch_ns) // self.period_ns  # deadlines passed, in steps since the epoch
        if index <= self._published_steps:
            return NOTHING
        due = index - self.steps  # periods to integrate before the state at the deadline exists
        if due > self.max_catch_up_steps:
            # A stall this long is not worth replaying: drop the excess (counted), resync.
            dropped = int(due - self.max_catch_up_steps)
            self.counters["dropped_steps"] += dropped
            self.counters["backlog_drops"] += 1
            self._epoch_ns += dropped * self.period_ns
            index -= dropped
            due = self.max_catch_up_steps
        missed = int(index - self._published_steps - 1)  # deadlines passed without a state published
        if missed > 0:
            self.counters["late_ticks"] += 1
            self.counters["catch_up_steps"] += missed
        engaged = self._watchdog(now_ns)
        for _ in range(int(due)):
            if not self._step_held():
                return LoopOutput(report=True)
        out = self._output(self._epoch_ns + self._stamp_offset_ns + self.sim_time_ns(), now_ns)
        self._published_steps = self.steps
        changed = self._measure_real_time(now_ns)
        if engaged:
            self._brake_stamp_ns = self.state_stamp_ns
        if engaged or changed:
            return LoopOutput(state=out.state, report=True)  # the transition is reported at once
        return out

    def _measure_real_time(self, now_ns: int) -> bool:
        """Real time: close the window if it is :data:`RTF_WINDOW_NS` old; True if ``degraded`` changed."""
        start_ns, start_steps, start_dropped, start_cpu = self._window
        if start_cpu is None:  # the first tick: read the ticking thread's CPU (start may run on another)
            start_cpu = (threading.get_ident(), time.thread_time_ns())
            self._window = (start_ns, start_steps, start_dropped, start_cpu)
        wall_ns = now_ns - start_ns
        if wall_ns < RTF_WINDOW_NS:
            return False
        steps = self.steps - start_steps
        dropped = self.counters["dropped_steps"] - start_dropped
        cpu = (threading.get_ident(), time.thread_time_ns())  # one clock read a second
        cost = "unknown"
        if start_cpu[0] == cpu[0] and steps:
            cost = f"{(cpu[1] - start_cpu[1]) * 1e-3 / steps:.0f} us"
        self._window = (int(now_ns), self.steps, self.counters["dropped_steps"], cpu)
        rtf = self.real_time_factor = steps * self.period_ns / wall_ns
        was = self.degraded
        if rtf < MIN_REAL_TIME_FACTOR:
            self.degraded = (
                f"the plant cannot keep real time: {rtf:.2f} x real time over the last {wall_ns * 1e-9:.1f} s "
                f"({dropped} of {steps + dropped} periods dropped; the loop's thread used {cost} of CPU per "
                f"simulated {self.period_ns * 1e-3:.0f} us period); this machine is too slow or too "
                "loaded for this layout and rate: run `pantograph_launch --check` and use the layout and "
                "overlay it picks, or lower rates.control_hz")
            if was is None:
                self.counters["real_time_losses"] += 1
                self._logger.error(self.degraded)
        elif was is not None:
            self.degraded = None
            self._logger.info(f"the plant keeps real time again: {rtf:.2f} x real time over the last "
                              f"{wall_ns * 1e-9:.1f} s")
        return (was is None) != (self.degraded is None)

    def advance(self) -> LoopOutput:
        """Real time, loop closed in this process: integrate the period after the state just published,
        once the controller answered it (no period of delay, as lockstep)."""
        if self.failure is not None or self.lockstep or self.steps != self._published_steps:
            return NOTHING
        return NOTHING if self._step_held() else LoopOutput(report=True)

    def _step_held(self) -> bool:
        """Real time: one period with the command held (zero-order hold), or braked; False if it failed."""
        return self._step(None if self.braking else self._command)

    def _watchdog(self, now_ns: int) -> bool:
        """Engage or release the holding brake from the newest command's age; True if it engaged now."""
        fresh = self._command is not None and (now_ns - self._command_time_ns) * 1e-9 <= self.command_timeout_s
        if fresh and self.braking:
            self.plant.release_brake()
            self.counters["brake_releases"] += 1
            self._logger.info("fresh force commands: holding brake released")
        elif not fresh and not self.braking:
            self.plant.engage_brake()  # drives off, sliders braked to rest; time runs on
            self._command = None  # only a command answering a braked state releases it
            self.brake_engaged_sim_s = self.sim_time_ns() * 1e-9
            self.counters["brake_engagements"] += 1
            self._logger.warning("no valid force command: holding brake engaged")
            return True
        return False

    def resend(self, now_ns: int) -> LoopOutput:
        """Lockstep: the newest state again if none went out for ``resend_after_ns`` (lost at discovery)."""
        quiet_ns = now_ns - self._last_output_ns
        if self.failure is None and self._last_sample is not None and quiet_ns > 0.9 * self.resend_after_ns:
            self.counters["resends"] += 1
            self._last_output_ns = now_ns
            return LoopOutput(state=self._last_sample, repeat=True)
        return NOTHING

    def status(self) -> tuple[str, str, dict[str, Any]]:
        """``(level, message, values)`` of the plant's diagnostics (level OK, WARN or ERROR)."""
        plant = self.plant
        values: dict[str, Any] = {
            "sim_time_s": f"{self.sim_time_ns() * 1e-9:.3f}", "payload_kg": plant.payload_kg,
            "braking": self.braking,
            "brake_engaged_at_s": "" if self.brake_engaged_sim_s is None else f"{self.brake_engaged_sim_s:.3f}",
            "brake_force_N": [round(float(v), 1) for v in plant.brake_force_applied_N],
            "closure_error_m": f"{plant.closure_error_m():.2e}", "last_refusal": self.last_refusal,
            "real_time_factor": "" if self.real_time_factor is None else f"{self.real_time_factor:.3f}",
            "degraded": self.degraded or "no",  # as the controller reports its loop's health
        }
        if self.latency_ns:
            recent = np.asarray(self.latency_ns[-1000:]) * 1e-6
            values["latency_p50_ms"] = f"{np.median(recent):.3f}"
            values["latency_max_ms"] = f"{recent.max():.3f}"
        values.update(self.counters)
        values.update({f"reason_{name}": reason for name, reason in self.last_reasons.items()})
        if self.failure is not None:
            return "ERROR", f"stopped: {self.failure}", values
        braking = "holding brake engaged (no valid force command)"
        if self.degraded is not None:
            return "ERROR", f"{self.degraded}{'; ' + braking if self.braking else ''}", values
        if self.braking:
            return "WARN", braking, values
        return "OK", "running", values

    def refuse(self, counter: str, reason: str) -> None:
        """Count and log a refused command (``counter``: ``refused_names``, ...), also one its node refused."""
        self.counters[counter] += 1
        self.last_refusal = reason
        self.last_reasons[counter] = reason
        self._logger.warning(f"refused force command: {reason}", throttle_duration_sec=1.0)

    def _step(self, force) -> bool:
        """One control period; False (and ``failure`` set) if the simulation diverged."""
        try:
            self.plant.step(force)
        except ValueError as exc:  # PlantDivergedError, or a force the plant cannot take
            self.failure = str(exc)
            self._logger.error(f"plant stopped: {exc}")
            return False
        self.steps += 1
        return True

    def _output(self, stamp_ns: int, now_ns: int) -> LoopOutput:
        q, qd = self.plant.measure()
        sample = PlantSample(stamp_ns=int(stamp_ns), q_m=q, qd_m_s=qd, effort_N=self.plant.last_force_N,
                             end_effector_m=self.plant.end_effector())
        self.state_stamp_ns = sample.stamp_ns
        self._last_sample = sample
        self._last_output_ns = now_ns
        return LoopOutput(state=sample)

