"""The controller node's loop as a plain class (no ROS imports).

Following ``pendulum_control``, the node only wires messages and timers to
:class:`ControlLoop`; the loop itself calls the core (controllers,
kinematics) and can be driven from a test without any middleware.

Configuration changes arrive as a complete, already validated
:class:`ControllerConfig` whose model, controller and estimator were built
together (:mod:`pantograph_control.core.composition`) in the parameter
callback, and take effect at the *next* tick, which only swaps references: the
new controller takes over with the core's bumpless ``handover`` (its integrator
is set so that it continues from the force applied last) and the new estimator
continues from the last estimate.

Safety (docs/reliability.md): a setpoint window with a point outside the
workspace (past the singularity margins) is refused whole
(:class:`SetpointRefused`, the buffer is untouched), and a tick whose setpoint
is outside it anyway holds the last valid setpoint at rest, so the model never
sees a point where the mechanism's angles are undefined. When the setpoint and
the robot disagree (a cold start away from the trajectory, e.g. a restarted
controller, or a restarted trajectory whose new window does not continue the
old one) the loop *rejoins*: the setpoint starts at the robot's state (or the
last setpoint issued) and a quintic offset brings it onto the trajectory, over
:data:`REJOIN_TIME_S` or less for a small disagreement and no faster than
:data:`REJOIN_SPEED_M_S` for a large one, so neither the robot nor the force jumps.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, Mapping

import numpy as np

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.settings import Geometry, Rates
from pantograph_control.core.control_step import TrackingStep
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.setpoints import MAX_SETPOINT_SPACING_PERIODS, SetpointBlend, SetpointBuffer, SetpointWindow

#: Rejoin: time [s] over which a setpoint that disagrees with the robot is blended onto the trajectory (at
#: most, from the velocity difference; a position disagreement above ~13 mm takes longer: REJOIN_SPEED_M_S).
REJOIN_TIME_S = 0.5
#: Rejoin: a position disagreement above this [m] (per axis) triggers it (well above sensor noise).
REJOIN_THRESHOLD_M = 1.0e-3
#: Rejoin: the blend of a velocity difference dv lasts at most this / |dv| [m], so it overshoots by < ~20 % of it.
REJOIN_VELOCITY_BUDGET_M = 0.01
#: Rejoin: shortest blend [s].
REJOIN_MIN_TIME_S = 0.02
#: Rejoin: the position disagreement is blended out no faster than this peak speed [m/s] (sine_2's own
#: speed), so a large one takes longer than REJOIN_TIME_S (57 mm: 2.1 s) instead of moving the robot fast.
REJOIN_SPEED_M_S = 0.05
#: Braked plant: the loop answers braked states, keeping up with them, for this long [s] of plant time before
#: it commands, i.e. before it asks the plant to release the brake (:class:`ReleaseWarmup`), so a controller
#: that just (re)started releases the robot only once it keeps up with the plant.
RELEASE_WARMUP_S = 0.2

__all__ = [
    "REJOIN_TIME_S",
    "ReleaseWarmup",
    "SetpointRefused",
    "ScreenedWindow",
    "window_violation",
    "ControllerConfig",
    "build_controller_config",
    "control_period_ns",
    "StepOutput",
    "ControlLoop",
]


class ReleaseWarmup:
    """When the loop may ask a braked plant for the release: once it has kept up with it for a while.

    Progress is the plant time between consecutive braked states the loop answered at most
    ``max_gap_ns`` apart (over such an interval it kept up). A longer gap, or a suspension for stale
    states, pauses the count but does not restart it: on a loaded machine whose states come in
    bursts with stale gaps more often than every ``duration_ns``, a restart would keep the robot
    braked for as long as the load lasts. A state of the released plant starts the next warm-up
    from zero.

    Parameters
    ----------
    duration_ns : int
        Plant time [ns] to keep up before the release (:data:`RELEASE_WARMUP_S`).
    """

    def __init__(self, duration_ns: int):
        self.duration_ns = int(duration_ns)
        self.reset()

    def reset(self) -> None:
        """The plant is released: the next brake needs a whole warm-up."""
        self.progress_ns = 0
        self._last_ns: int | None = None

    def pause(self) -> None:
        """A gap (stale states): the next braked state starts a new stretch, progress is kept."""
        self._last_ns = None

    @property
    def done(self) -> bool:
        """True once the loop kept up for ``duration_ns``."""
        return self.progress_ns >= self.duration_ns

    def braked_state(self, t_ns: int, max_gap_ns: int) -> bool:
        """Count a braked state stamped ``t_ns`` [ns]; True if the release may be asked for."""
        t_ns = int(t_ns)
        if self._last_ns is not None and 0 < t_ns - self._last_ns <= max_gap_ns:
            self.progress_ns += t_ns - self._last_ns
        self._last_ns = t_ns
        return self.done


class SetpointRefused(ValueError):
    """A setpoint window the controller must not follow (the reason is the message)."""


def window_violation(kinematics: PantographKinematics, window: SetpointWindow) -> str | None:
    """Why ``window`` has a point outside the workspace, or None."""
    found = kinematics.first_violation(window.q)
    if found is None:
        return None
    k, reason = found
    return f"setpoint {k} of the window (t = {int(window.times_ns[k])} ns, q = {window.q[k].tolist()} m): {reason}"


@dataclass(frozen=True)
class ScreenedWindow:
    """A setpoint window whose workspace check is done (:meth:`ControlLoop.screen`), ready to merge.

    Attributes
    ----------
    window : SetpointWindow
    refusal : str or None
        Why it is refused (:func:`window_violation`), or None.
    """

    window: SetpointWindow
    refusal: str | None


def control_period_ns(control_hz: float) -> int:
    """Control period in whole nanoseconds; refuses rates that do not divide 1 s exactly."""
    period = 1e9 / control_hz
    if abs(period - round(period)) > 1e-6:
        raise ConfigError(
            f"rates.control_hz = {control_hz} Hz gives a period of {period} ns; the nodes need a "
            "whole number of nanoseconds (e.g. 500, 1000, 2000 Hz)"
        )
    return int(round(period))


@dataclass(frozen=True)
class ControllerConfig:
    """A complete, validated configuration of the controller node.

    Attributes
    ----------
    controller_settings : ControllerSettings
        The ``controller`` section (active type and every controller's gains).
    controller : TrackingController
        A fresh controller built from it (not yet running).
    payload_kg : float
        Payload assumed by the nominal model [kg].
    geometry : Geometry
    rates : Rates
    force_limit_N : tuple of 3 floats
        Actuator saturation [N].
    period_ns : int
        Control period [ns].
    state_timeout_s : float
        Age [s] beyond which a joint state is stale (real time).
    estimator_settings : EstimatorSettings
        The ``estimator`` section (velocity estimation from measured positions).
    model : NominalPlant
        The nominal plant the controller uses; the velocity observer predicts with it.
    estimator : velocity estimator
        A fresh estimator built with ``model`` (:func:`~pantograph_control.core.composition.build_control_stack`).
    payload_estimator : PayloadEstimator or None
        Sets ``model``'s payload on line (``controller.payload_estimation.enabled``), else None.
    """

    controller_settings: Any
    controller: Any
    payload_kg: float
    geometry: Geometry
    rates: Rates
    force_limit_N: tuple
    period_ns: int
    state_timeout_s: float
    estimator_settings: Any = None
    model: Any = None
    estimator: Any = None
    payload_estimator: Any = None

    @property
    def name(self) -> str:
        """Name of the active controller."""
        return self.controller_settings.type

    @property
    def stack(self):
        """The model, controller and estimator of this configuration, as one :class:`ControlStack`."""
        from pantograph_control.core.composition import ControlStack

        return ControlStack(self.model, self.controller, self.estimator, self.payload_estimator)

    def same_controller(self, other: "ControllerConfig") -> bool:
        """True if ``other`` runs the same law with the same gains and model."""
        return (
            self.controller_settings == other.controller_settings
            and self.payload_kg == other.payload_kg
            and self.force_limit_N == other.force_limit_N
            # with payload estimation the controller's model belongs to its stack's payload estimator
            and self.payload_estimator is None and other.payload_estimator is None
        )

    def same_estimator(self, other: "ControllerConfig") -> bool:
        """True if ``other`` estimates the velocity the same way, with the same model.

        With payload estimation the model is the stack's own (its payload estimated on line):
        the estimator is then always swapped with the stack, so it predicts with the model
        the running payload estimator updates.
        """
        return (self.estimator_settings == other.estimator_settings and self.payload_kg == other.payload_kg
                and self.payload_estimator is None and other.payload_estimator is None)


def build_controller_config(document: Mapping[str, Any]) -> ControllerConfig:
    """Build and validate a :class:`ControllerConfig` from the nested parameters.

    The model, controller and estimator come from the composition root
    (:func:`~pantograph_control.core.composition.build_control_stack`), built together
    here, in the parameter callback, never in the control tick.

    Raises
    ------
    ConfigError
        With the core's reason (unknown controller, negative gain,
        ``Kp^2 <= 2 Ki``, wrong array length, non-finite value, payload out of range, ...).
    """
    from pantograph_control.core.composition import build_control_stack
    from pantograph_control.core.settings import Settings

    s = Settings.from_document(document, source="controller_node parameters")
    stack = build_control_stack(s, payload_estimation=s.controller.payload_estimation)
    return ControllerConfig(
        controller_settings=s.controller,
        controller=stack.controller,
        payload_kg=float(s.payload_kg),
        geometry=s.geometry,
        rates=s.rates,
        force_limit_N=tuple(s.actuators.force_limit_N),
        period_ns=control_period_ns(s.rates.control_hz),
        state_timeout_s=s.state_timeout_s,
        estimator_settings=s.estimator,
        model=stack.model,
        estimator=stack.estimator,
        payload_estimator=stack.payload_estimator,
    )


@dataclass(frozen=True)
class StepOutput:
    """What one tick produced.

    Attributes
    ----------
    force_N : ndarray (3,)
        Command [N].
    desired : Setpoint
        Setpoint used [m, m/s, m/s^2].
    saturated : bool
        Some axis hit the force limit.
    holding : bool
        No setpoint covered the tick; the last one was held at rest.
    q_m : ndarray (3,)
        Measured slider positions of the tick [m].
    magnification : ndarray (3,)
        ``E = magnification * q`` (eq. 9-10; :attr:`PantographKinematics.magnification`).
    E_desired_m, E_m, error_m : ndarray (3,)
        Desired and actual end-effector position and ``E_des - E`` [m]; computed when first read
        (only the ticks that publish them, ``monitor_decimation``, pay for them).
    """

    force_N: np.ndarray
    desired: Any
    saturated: bool
    holding: bool
    q_m: np.ndarray
    magnification: np.ndarray

    @cached_property
    def E_m(self) -> np.ndarray:
        """Actual end-effector position [m]."""
        return self.magnification * self.q_m

    @cached_property
    def E_desired_m(self) -> np.ndarray:
        """Desired end-effector position [m]."""
        return self.magnification * self.desired.q_m

    @cached_property
    def error_m(self) -> np.ndarray:
        """``E_des - E`` [m]."""
        return self.E_desired_m - self.E_m


class ControlLoop:
    """Setpoint buffer + controller + bumpless reconfiguration.

    Parameters
    ----------
    config : ControllerConfig
        Initial configuration.
    hold_when_uncovered : bool
        What to do on a tick that no setpoint covers (after at least one was
        received): True holds the last setpoint at rest (real time); False
        returns None so the caller waits (lockstep).
    """

    def __init__(self, config: ControllerConfig, hold_when_uncovered: bool = True):
        from pantograph_control.core.trajectories import Setpoint

        self._Setpoint = Setpoint
        self.config = config
        self.kinematics = PantographKinematics(config.geometry)
        # Interpolate only between neighbouring grid points a few periods apart at most.
        self.setpoints = SetpointBuffer(max_gap_ns=MAX_SETPOINT_SPACING_PERIODS * config.period_ns)
        self.hold_when_uncovered = hold_when_uncovered
        self._pending: ControllerConfig | None = None
        self._needs_reset = True
        self._held: Any = None
        self.switches = 0
        self.refused_windows = 0
        self.clamped_ticks = 0  # ticks whose setpoint was outside the workspace (last valid one held)
        self.rejoins = 0
        self.last_refusal = ""
        self._last_desired: Any = None  # the setpoint issued last
        self._rejoin_pending = False  # a new window does not continue the setpoints issued so far
        self._blend: SetpointBlend | None = None  # rejoin offset decaying to zero
        #: Set by the node from each real-time joint state: the plant's holding brake is engaged.
        #: Every tick is then a cold start at the braked robot (the command is the holding force,
        #: nothing integrates), so that at the release the setpoint starts where the robot is.
        self.plant_braked = False
        self._was_braked = False
        self._was_holding = False  # the last tick held the end of the setpoints at rest
        self.warmup = ReleaseWarmup(int(RELEASE_WARMUP_S * 1e9))
        self._idle_reason = "waiting for a trajectory"
        # The very tick closed_loop.run_closed_loop runs, so lockstep runs match in-process ones.
        self.tick = TrackingStep(config.controller, config.estimator, config.payload_estimator)

    @property
    def controller(self):
        """The controller running now."""
        return self.tick.controller

    # -- inputs
    def screen(self, window: SetpointWindow) -> ScreenedWindow:
        """The costly half of :meth:`add_window`: the workspace check and the conversion to the buffer's lists.

        It reads nothing the ticks change, so a node may run it outside the lock its ticks hold
        and hand the result to :meth:`add_window`, which then only merges.
        """
        reason = window_violation(self.kinematics, window)
        if reason is None:
            window.lists  # noqa: B018 - converted here, cached on the window
        return ScreenedWindow(window, reason)

    def add_window(self, window: SetpointWindow | ScreenedWindow) -> None:
        """Merge a setpoint window from the trajectory node (screened here unless it is a :class:`ScreenedWindow`).

        Raises
        ------
        SetpointRefused
            If a point is outside the workspace; nothing is merged.
        """
        screened = window if isinstance(window, ScreenedWindow) else self.screen(window)
        window = screened.window
        if screened.refusal is not None:
            self.refused_windows += 1
            self.last_refusal = screened.refusal
            raise SetpointRefused(screened.refusal)
        if self._last_desired is not None:
            # Does it continue what was being followed? (Same trajectory: bit-identical samples.)
            before = self.setpoints.sample_floats(window.start_ns)
            end = self.setpoints.end_ns
            if before is None and end is not None and window.start_ns > end:
                before = self.setpoints.sample_floats(end)  # after the buffer's end: its last point is held
            if before is not None:
                first = window.lists[1][0]
                if max(abs(first[k] - before[0][k]) for k in range(3)) > REJOIN_THRESHOLD_M:
                    self._rejoin_pending = True
        self.setpoints.add(window)

    def reconfigure(self, config: ControllerConfig) -> None:
        """Use ``config`` from the next tick on (bumpless if the law changes)."""
        self._pending = config

    def suspend(self) -> None:
        """Stop: the next tick starts the controller afresh (no wind-up across a gap)."""
        self._needs_reset = True
        self._blend = None
        self.warmup.pause()

    def _start_blend(self, t_ns: int, start, raw, count: bool = True) -> None:
        """Rejoin: from ``start = (q, qd, qdd)`` at ``t_ns`` onto the setpoint ``raw`` (a Setpoint)."""
        if count:
            self.rejoins += 1
        self._blend = SetpointBlend(t_ns, start, raw, REJOIN_TIME_S, REJOIN_MIN_TIME_S, REJOIN_VELOCITY_BUDGET_M,
                                    REJOIN_SPEED_M_S)

    def _blended(self, t_ns: int, raw):
        """The setpoint with the rejoin offset applied (``raw`` once it has decayed)."""
        if self._blend.finished(t_ns):
            self._blend = None
            return raw
        return self._blend.apply(t_ns, raw)

    def idle_reason(self) -> str:
        """Why the last :meth:`step` returned None (for the node's status)."""
        return self._idle_reason

    def safety_report(self) -> dict:
        """Counters of refused or clamped setpoints and rejoins, for the node's diagnostics."""
        return {"refused_windows_workspace": self.refused_windows, "clamped_ticks": self.clamped_ticks,
                "rejoins": self.rejoins, "rejoining": self._blend is not None,
                "plant_braked": self.plant_braked,
                "last_setpoint_refusal": self.last_refusal}

    def payload_estimate(self):
        """The payload estimator's :class:`~pantograph_control.core.payload_estimation.PayloadEstimate`,
        or None when ``controller.payload_estimation`` is off."""
        estimator = self.tick.payload_estimator
        return None if estimator is None else estimator.state()

    def payload_report(self) -> dict:
        """Diagnostics of the payload estimation: estimate, uncertainty, status and fallback reason."""
        state = self.payload_estimate()
        return {"payload_estimation_status": "off"} if state is None else state.diagnostic_values()

    @property
    def last_force_N(self):
        """Force of the last tick [N], or None (none yet, or suspended since)."""
        force = self.tick.last_force_N
        return None if force is None or self._needs_reset else force.copy()

    def _apply_pending(self, handover_at) -> None:
        """Swap in the pending configuration's stack; bumpless (``handover_at = (t, q, qd, desired)``) if running.

        Only references change here: the stack was built in the parameter callback
        (:func:`build_controller_config`), so a tick with a change costs what a normal tick costs.
        A part whose ingredients did not change keeps running (nothing to hand over).
        """
        if self._pending is None:
            return
        pending, self._pending = self._pending, None
        if not self.config.same_estimator(pending):
            # The new estimator (new model) continues from the estimate of this tick.
            self.tick.replace_estimator(pending.estimator, *(handover_at[1:3] if handover_at else ()))
        new_payload, old_payload = pending.payload_estimator, self.tick.payload_estimator
        if new_payload is not None and old_payload is not None and handover_at is not None:
            new_payload.continue_from(old_payload)  # the learnt payload survives the rebuilt stack
        self.tick.payload_estimator = new_payload
        if not self.config.same_controller(pending):
            new = pending.controller
            last = self.tick.last_force_N
            if handover_at is not None and last is not None:
                # Bumpless: the new law continues from the force applied last.
                new.handover(last, *handover_at)
            self.tick.replace_controller(new)
            self.switches += 1
        self.config = pending

    # -- one tick
    def desired_at(self, t_ns: int):
        """Setpoint at ``t_ns`` as a core ``Setpoint``, with the holding rule; None if none.

        Returns
        -------
        tuple
            ``(setpoint or None, holding)``.
        """
        sample = self.setpoints.sample_floats(t_ns)
        if sample is not None:
            self.setpoints.prune(t_ns)
            return self._Setpoint.from_floats(*sample), False
        end = self.setpoints.end_ns
        if self.hold_when_uncovered and end is not None and t_ns > end:
            if self._held is None or self._held[0] != end:
                q, _, _ = self.setpoints.sample(end)
                self._held = (end, self._Setpoint(q, np.zeros(3), np.zeros(3)))
            return self._held[1], True
        return None, False

    def step(self, t_ns: int, q, qd) -> StepOutput | None:
        """Compute the command for the tick at ``t_ns`` from measured ``q`` [m], ``qd`` [m/s].

        Returns None (and changes nothing) when no setpoint is available.
        """
        desired, holding = self.desired_at(t_ns)
        if desired is None:
            self._idle_reason = "waiting for a trajectory"
            return None
        t = t_ns * 1e-9
        braked = self.plant_braked
        if not braked:
            self.warmup.reset()
        elif not self.warmup.braked_state(t_ns, int(self.config.state_timeout_s * 1e9)):
            # Not yet: no command, so the plant keeps its brake until this loop keeps up.
            self._idle_reason = "plant braked: warming up before asking for the release"
            self._needs_reset = True
            return None
        previously_braked, self._was_braked = self._was_braked, braked
        first = self._needs_reset or braked
        if first:
            # Cold start (first tick, or after a suspension): switch first, then reset everything.
            self._apply_pending(None)
            self.tick.reset(q, qd)
            self._needs_reset = False
            self._rejoin_pending = False
            had_blend, self._blend = self._blend is not None, None
            if np.max(np.abs(np.asarray(q, dtype=float) - desired.q_m)) > REJOIN_THRESHOLD_M:
                # Away from the trajectory (restarted controller, resumed states): start where
                # the robot is, at its velocity, and blend onto the trajectory.
                self._start_blend(t_ns, (q, qd, np.zeros(3)), desired,
                                  count=not (previously_braked and had_blend))
        elif self._rejoin_pending and self._last_desired is not None:
            # The new window does not continue the old one: start from the setpoint issued last.
            self._rejoin_pending = False
            last = self._last_desired
            self._start_blend(t_ns, (last.q_m, last.qd_m_s, last.qdd_m_s2), desired)
        elif holding and not self._was_holding and self._last_desired is not None:
            # The setpoints ran out mid-motion (a dead trajectory node): come to rest along a blend
            # from the last setpoint, not with a step of the velocity to zero (a force spike).
            last = self._last_desired
            self._start_blend(t_ns, (last.q_m, last.qd_m_s, last.qdd_m_s2), desired, count=False)
        self._was_holding = holding
        if self._blend is not None:
            desired = self._blended(t_ns, desired)
        violation = self.kinematics.workspace_violation(desired.q_m)
        if violation is not None:
            # Never hand the model a point past the singularity margins: hold the last valid one.
            self.clamped_ticks += 1
            self.last_refusal = f"setpoint at t = {t_ns} ns: {violation}"
            if self._last_desired is None:
                return None
            last = self._last_desired
            desired = self._Setpoint(last.q_m, np.zeros(3), np.zeros(3))
        self._last_desired = desired
        q_used, qd_used = self.tick.estimate(q, qd)
        if not first:
            self._apply_pending((t, q_used, qd_used, desired))
        if self.tick.payload_estimator is not None:  # as TrackingStep.step: the model's payload first
            self.tick.payload_estimator.update(q_used, qd_used, self.tick.last_force_N)
        force = np.asarray(self.tick.controller.update(t, q_used, qd_used, desired), dtype=float)
        self.tick.record_applied(force, desired)
        # The core clips at the limit, so reaching it means the command saturated.
        saturated = any(abs(f) >= limit for f, limit in zip(force.tolist(), self.config.force_limit_N))
        return StepOutput(force, desired, saturated, holding, np.array(q, dtype=float), self.kinematics.magnification)
