"""The controller node's loop: the setpoints and the in-process loop's tick (``control_step.TrackingStep``),
so lockstep runs equal in-process ones by construction. A new :class:`ControllerConfig` is swapped in at the
next tick, bumpless; a setpoint outside the workspace never reaches the model (docs/reliability.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from pantograph_control.core.control_step import TrackingStep
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.trajectories import Setpoint
from pantograph_control.core.setpoints import (MAX_SETPOINT_SPACING_PERIODS, Rejoin, ScreenedWindow, SetpointBuffer,
                                               SetpointRefused, SetpointWindow, control_period_ns, window_violation)

#: Plant time [s] the loop keeps up with a braked plant's states before it commands (asks for the release).
RELEASE_WARMUP_S = 0.2

__all__ = ["RELEASE_WARMUP_S", "ReleaseWarmup", "ControllerConfig", "build_controller_config", "StepOutput",
           "ControlLoop"]


class ReleaseWarmup:
    """When the loop may command a braked plant (so ask for the release): once it kept up ``duration_ns`` of
    plant time [ns] between braked states at most ``max_gap_ns`` apart (a longer gap pauses the count)."""

    def __init__(self, duration_ns: int):
        self.duration_ns = int(duration_ns)
        self.was_braked = False  # the last tick that commanded did so to a braked plant
        self.reset()

    def reset(self) -> None:
        """The plant is released: the next brake needs a whole warm-up."""
        self.progress_ns, self._last_ns = 0, None

    def pause(self) -> None:
        """A gap (stale states): the next braked state starts a new stretch, progress is kept."""
        self._last_ns = None

    @property
    def done(self) -> bool:
        return self.progress_ns >= self.duration_ns

    def braked_state(self, t_ns: int, max_gap_ns: int) -> bool:
        """Count a braked state stamped ``t_ns`` [ns]; True if the release may be asked for."""
        t_ns = int(t_ns)
        if self._last_ns is not None and 0 < t_ns - self._last_ns <= max_gap_ns:
            self.progress_ns += t_ns - self._last_ns
        self._last_ns = t_ns
        return self.done

    def may_command(self, t_ns: int, braked: bool, max_gap_ns: int) -> bool:
        """The tick at ``t_ns`` [ns] may command: the plant is released, or braked and warmed up."""
        if braked:
            return self.braked_state(t_ns, max_gap_ns)
        self.progress_ns, self._last_ns = 0, None  # reset(), inline: it runs on every tick
        return True


@dataclass(frozen=True)
class ControllerConfig:
    """The controller node's validated ``settings`` and the ``stack`` built from them, not yet running."""

    settings: Any
    stack: Any

    @property
    def name(self) -> str:
        return self.settings.controller.type

    @property
    def period_ns(self) -> int:
        return control_period_ns(self.settings.rates.control_hz)

    @cached_property
    def state_timeout_ns(self) -> int:
        return int(self.settings.state_timeout_s * 1e9)

    @cached_property
    def force_limit_N(self) -> tuple:
        return tuple(self.settings.actuators.force_limit_N)

    def _same_model(self, other: "ControllerConfig") -> bool:
        # With payload estimation the model is the stack's own: its parts are always swapped with it.
        return (self.settings.payload_kg == other.settings.payload_kg
                and self.stack.payload_estimator is None and other.stack.payload_estimator is None)

    def same_controller(self, other: "ControllerConfig") -> bool:
        """True if ``other`` runs the same law with the same gains and model."""
        return (self.settings.controller == other.settings.controller and self._same_model(other)
                and self.force_limit_N == other.force_limit_N)

    def same_estimator(self, other: "ControllerConfig") -> bool:
        """True if ``other`` estimates the velocity the same way, with the same model."""
        return self.settings.estimator == other.settings.estimator and self._same_model(other)


def build_controller_config(settings) -> ControllerConfig:
    """The :class:`ControllerConfig` of validated ``settings``; ``ConfigError`` says what is wrong."""
    from pantograph_control.core.composition import build_control_stack

    config = ControllerConfig(settings, build_control_stack(settings,
                                                            payload_estimation=settings.controller.payload_estimation))
    config.period_ns  # noqa: B018 - refuses a rate without a whole-ns period here, not in the node
    return config


@dataclass(frozen=True)
class StepOutput:
    """One tick's command ``force_N`` [N], setpoint ``desired``, measured ``q_m`` [m] and flags.

    ``saturated``: an axis at the force limit; ``holding``: no setpoint covered the tick (the last one held
    at rest). ``E_m``, ``E_desired_m``, ``error_m = E_desired_m - E_m`` [m] (eq. 9-10) are computed when read.
    """

    force_N: np.ndarray
    desired: Any
    saturated: bool
    holding: bool
    q_m: np.ndarray
    magnification: np.ndarray

    @cached_property
    def E_m(self) -> np.ndarray:
        return self.magnification * self.q_m

    @cached_property
    def E_desired_m(self) -> np.ndarray:
        return self.magnification * self.desired.q_m

    @cached_property
    def error_m(self) -> np.ndarray:
        return self.E_desired_m - self.E_m


class ControlLoop:
    """Setpoint buffer + the in-process loop's tick (``tracking_step``) + bumpless reconfiguration.

    ``hold_when_uncovered``: a tick no setpoint covers holds the last setpoint at rest (real time), else
    returns None (lockstep waits). ``plant_braked`` (set per real-time state) makes every tick a cold start.
    """

    def __init__(self, config: ControllerConfig, hold_when_uncovered: bool = True):
        self.config = config
        self.kinematics = PantographKinematics(config.settings.geometry)
        # Interpolate only between neighbouring grid points a few periods apart at most.
        self.setpoints = SetpointBuffer(max_gap_ns=MAX_SETPOINT_SPACING_PERIODS * config.period_ns)
        self.hold_when_uncovered = hold_when_uncovered
        self._pending: ControllerConfig | None = None
        self._needs_reset = True
        self._held: Any = None
        self.switches = 0
        self.refused_windows = 0
        self.clamped_ticks = 0  # ticks whose setpoint was outside the workspace (last valid one held)
        self.last_refusal = ""
        self._last_desired: Any = None  # the setpoint issued last
        self.rejoin = Rejoin()
        self.plant_braked = False
        self.warmup = ReleaseWarmup(int(RELEASE_WARMUP_S * 1e9))
        self.idle_reason = "waiting for a trajectory"  # why the last step returned None (the node's status)
        stack = config.stack
        self.tracking_step = TrackingStep(stack.controller, stack.estimator, stack.payload_estimator)

    def screen(self, window: SetpointWindow) -> ScreenedWindow:
        """The costly half of :meth:`add_window` (workspace check, lists), which may run outside the ticks' lock."""
        reason = window_violation(self.kinematics, window)
        if reason is None:
            window.lists  # noqa: B018 - converted here, cached on the window
        return ScreenedWindow(window, reason)

    def add_window(self, window: SetpointWindow | ScreenedWindow) -> None:
        """Merge a window (screened here unless a :class:`ScreenedWindow`); ``SetpointRefused`` if it is not."""
        screened = window if isinstance(window, ScreenedWindow) else self.screen(window)
        if screened.refusal is not None:
            self.refused_windows += 1
            self.last_refusal = screened.refusal
            raise SetpointRefused(screened.refusal)
        if self._last_desired is not None:
            self.rejoin.check_window(self.setpoints, screened.window)
        self.setpoints.add(screened.window)

    def reconfigure(self, config: ControllerConfig) -> None:
        """Use ``config`` from the next tick on (bumpless if the law changes)."""
        self._pending = config

    def suspend(self) -> None:
        """Stop: the next tick starts the controller afresh (no wind-up across a gap)."""
        self._needs_reset = True
        self.rejoin.blend = None  # the next tick is a cold start
        self.warmup.pause()

    def safety_report(self) -> dict:
        """Counters of refused or clamped setpoints and rejoins, for the node's diagnostics."""
        return {"refused_windows_workspace": self.refused_windows, "clamped_ticks": self.clamped_ticks,
                "rejoins": self.rejoin.count, "rejoining": self.rejoin.blend is not None,
                "plant_braked": self.plant_braked, "last_setpoint_refusal": self.last_refusal}

    def payload_estimate(self):
        """The payload estimator's ``PayloadEstimate``, or None when ``controller.payload_estimation`` is off."""
        estimator = self.tracking_step.payload_estimator
        return None if estimator is None else estimator.state()

    def payload_report(self) -> dict:
        """Diagnostics of the payload estimation (estimate, uncertainty, status, fallback reason)."""
        state = self.payload_estimate()
        return {"payload_estimation_status": "off"} if state is None else state.diagnostic_values()

    @property
    def last_force_N(self):
        """Force of the last tick [N], or None (none yet, or suspended since)."""
        force = self.tracking_step.last_force_N
        return None if force is None or self._needs_reset else force.copy()

    def _apply_pending(self, handover_at) -> None:
        """Swap in the pending stack's changed parts; bumpless (``handover_at = (t, q, qd, desired)``) if running."""
        if self._pending is None:
            return
        pending, self._pending = self._pending, None
        step, stack = self.tracking_step, pending.stack
        if not self.config.same_estimator(pending):
            if stack.estimator is not None and handover_at is not None:
                stack.estimator.reset(*handover_at[1:3])  # the new estimator continues from this tick's estimate
            step.estimator = stack.estimator
        if stack.payload_estimator is not None and step.payload_estimator is not None and handover_at is not None:
            stack.payload_estimator.continue_from(step.payload_estimator)  # the learnt payload survives
        step.payload_estimator = stack.payload_estimator
        if not self.config.same_controller(pending):
            if handover_at is not None and step.last_force_N is not None:
                stack.controller.handover(step.last_force_N, *handover_at)  # from the force applied last
            step.controller = stack.controller
            self.switches += 1
        self.config = pending

    def desired_at(self, t_ns: int):
        """``(setpoint or None, holding)`` at ``t_ns``: a core ``Setpoint``, with the holding rule."""
        sample = self.setpoints.sample_floats(t_ns)
        if sample is not None:
            self.setpoints.prune(t_ns)
            return Setpoint.from_floats(*sample), False
        end = self.setpoints.end_ns
        if self.hold_when_uncovered and end is not None and t_ns > end:
            if self._held is None or self._held[0] != end:
                self._held = (end, Setpoint(np.array(self.setpoints.sample_floats(end)[0]), np.zeros(3), np.zeros(3)))
            return self._held[1], True
        return None, False

    def step(self, t_ns: int, q, qd) -> StepOutput | None:
        """The command of the tick at ``t_ns`` from measured ``q`` [m], ``qd`` [m/s]; None without a setpoint."""
        desired, holding = self.desired_at(t_ns)
        if desired is None:
            self.idle_reason = "waiting for a trajectory"
            return None
        braked = self.plant_braked
        if not self.warmup.may_command(t_ns, braked, self.config.state_timeout_ns):
            # Not yet: no command, so the plant keeps its brake until this loop keeps up.
            self.idle_reason = "plant braked: warming up before asking for the release"
            self._needs_reset = True
            return None
        previously_braked, self.warmup.was_braked = self.warmup.was_braked, braked
        cold = self._needs_reset or braked
        if cold:
            # Cold start (first tick, or after a suspension): switch first, then reset everything.
            self._apply_pending(None)
            self.tracking_step.reset(q, qd)
            self._needs_reset = False
            desired = self.rejoin.cold_start(t_ns, q, qd, desired, holding, count=not previously_braked)
        else:
            desired = self.rejoin.running(t_ns, desired, holding, self._last_desired)
        violation = self.kinematics.workspace_violation(desired.q_m)
        if violation is not None:
            # Never hand the model a point past the singularity margins: hold the last valid one.
            self.clamped_ticks += 1
            self.last_refusal = f"setpoint at t = {t_ns} ns: {violation}"
            if self._last_desired is None:
                return None
            last = self._last_desired
            desired = Setpoint(last.q_m, np.zeros(3), np.zeros(3))
        self._last_desired = desired
        t = t_ns * 1e-9
        handover = None if cold or self._pending is None else (
            lambda q_used, qd_used: self._apply_pending((t, q_used, qd_used, desired)))
        force = self.tracking_step.step(t, q, qd, desired, handover).force_N
        # The core clips at the limit, so reaching it means the command saturated.
        (fx, fy, fz), (lx, ly, lz) = force.tolist(), self.config.force_limit_N
        saturated = abs(fx) >= lx or abs(fy) >= ly or abs(fz) >= lz
        return StepOutput(force, desired, saturated, holding, np.array(q, dtype=float), self.kinematics.magnification)
