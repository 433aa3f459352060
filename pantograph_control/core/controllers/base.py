"""The IPID core shared by every controller, and the controller interface.

At each control sample ``k`` (period ``T = 1/rate_hz``) a controller computes::

    f_k = sat( ff_k + Kd (edot_k + Kp e_k + Ki I_k) ),   Kd = K + 1/gamma^2

where only the feed-forward ``ff`` and the tracking error ``(e, edot)`` differ between
controllers (paper eq. 41-45), so they share :class:`TrackingController` and its
:meth:`TrackingController._ipid` core. The discrete-time rules (velocity errors from velocities,
trapezoidal integral, conditional integration and clamp, per-actuator saturation, nominal
period) are in docs/controllers.md.
"""


from __future__ import annotations

from typing import Protocol, Sequence, runtime_checkable

import numpy as np

from pantograph_control.core.config import ConfigError, finite_vector3, require_positive, require_vector3
from pantograph_control.core.controllers.gains import IPIDGains

__all__ = ["Controller", "TrackingController"]


@runtime_checkable
class Controller(Protocol):
    """What a node needs from a controller (docs/architecture.md)."""

    name: str

    def reset(self, q, qd=None) -> None:
        """Forget all history; start from the measured state ``q`` [m], ``qd`` [m/s]."""

    def update(self, t: float, q, qd, desired) -> np.ndarray:
        """Slider forces [N], shape (3,), for one control sample."""

    def handover(self, force, t: float, q, qd, desired) -> np.ndarray:
        """Set the state so that ``update(t, q, qd, desired)`` returns ``force`` [N]."""


class TrackingController:
    """Base class: the IPID core plus feed-forward supplied by a subclass.

    Parameters
    ----------
    gains : IPIDGains
        Validated gains (see :mod:`pantograph_control.core.controllers.gains`).
    rate_hz : float
        Controller rate [Hz], > 0; the period ``T = 1/rate_hz`` is used by the
        integral (and by NRIC's internal model).
    force_limit_N : float or 3 floats
        Per-actuator saturation [N], > 0.

    Notes
    -----
    Subclasses implement :meth:`_feedforward_and_error` (and may extend
    :meth:`reset`, :meth:`_begin_sample`), set :attr:`needs_model` and are
    registered with :func:`~pantograph_control.core.controllers.registry.register_controller`,
    which sets ``name`` and ``gains_type``.
    """

    name = "base"
    gains_type: type = IPIDGains
    #: Whether the constructor takes the nominal plant: ``cls(gains, plant, rate_hz, force_limit_N)``
    #: if True, ``cls(gains, rate_hz, force_limit_N)`` if False.
    needs_model: bool = True

    def __init__(self, gains: IPIDGains, rate_hz: float, force_limit_N: float | Sequence[float]):
        self.rate_hz = require_positive("rate_hz", rate_hz)
        self.period_s = 1.0 / self.rate_hz
        if np.ndim(force_limit_N) == 0:
            force_limit_N = (force_limit_N,) * 3
        self.force_limit_N = np.asarray(
            require_vector3("actuators.force_limit_N", force_limit_N, positive=True)
        )
        self.set_gains(gains)
        self.reset(np.zeros(3))
        # Until reset() is called, the first update resets to its measured state.
        self._fresh = True

    # -------------------------------------------------------------- gains
    def set_gains(self, gains: IPIDGains) -> None:
        """Swap gains at run time (keeps the integrator value ``I``).

        For a bumpless gain change, call :meth:`handover` with the force last
        applied right after this (the node does so): changing ``Kd`` or ``Ki``
        with the same ``I`` would otherwise step the output.
        """
        if not isinstance(gains, self.gains_type):
            raise ConfigError(
                f"{self.name} needs {self.gains_type.__name__}, got {type(gains).__name__}"
            )
        gains.check_rate(self.rate_hz)
        self.gains = gains
        self._Kd = gains.Kd
        self._Kp = np.asarray(gains.Kp)
        self._Ki = np.asarray(gains.Ki)
        self._KdKi = self._Kd * self._Ki
        self._integral_max = gains.integral_limit_N / self._KdKi  # [m s]

    # --------------------------------------------------------------- state
    def reset(self, q, qd=None) -> None:
        """Clear the integrator and history.

        Parameters
        ----------
        q : 3 floats
            Measured slider positions [m] (used by NRIC's internal model).
        qd : 3 floats, optional
            Measured slider velocities [m/s] (default zero).

        Notes
        -----
        After a reset, the first update integrates with ``e_{-1} = e_0``, i.e.
        ``I_0 = T e_0``: a rectangle for the first sample, trapezoids afterwards.
        """
        self._fresh = False
        self._integral = np.zeros(3)  # int e dt [m s]
        self._e_prev: np.ndarray | None = None
        self._saturated = np.zeros(3, dtype=bool)  # axes clipped at the last sample
        self._held = np.zeros(3, dtype=bool)  # axes whose increment was dropped or clamped

    # ------------------------------------------------------------ control
    def _feedforward_and_error(self, q, qd, desired):
        """Return ``(ff [N], e [m], edot [m/s])`` for this sample.

        Must not change the controller's state except to stash what the next
        :meth:`_begin_sample` needs (NRIC's model step), so that :meth:`handover`
        can call it too.
        """
        raise NotImplementedError

    def _begin_sample(self, desired) -> None:
        """Hook called once per update before the output is computed (NRIC's model step)."""

    def update(self, t: float, q, qd, desired) -> np.ndarray:
        """Slider forces for one control sample.

        Parameters
        ----------
        t : float
            Sample time [s] (not used by the law: the nominal period is integrated).
        q, qd : 3 floats
            Measured (or estimated) slider positions [m] and velocities [m/s].
        desired : Setpoint-like
            Object with ``q_m``, ``qd_m_s``, ``qdd_m_s2`` (3 each) in slider space.

        Returns
        -------
        ndarray, shape (3,)
            Saturated forces along +x, +y, +z [N] (a new array).

        Notes
        -----
        If :meth:`reset` was never called, the first update calls
        ``reset(q, qd)`` itself.
        """
        q = finite_vector3(q, "q")
        qd = finite_vector3(qd, "qd")
        if self._fresh:
            self.reset(q, qd)
        self._begin_sample(desired)
        ff, e, edot = self._feedforward_and_error(q, qd, desired)
        return self._ipid(ff, e, edot)

    def _ipid(self, ff: np.ndarray, e: np.ndarray, edot: np.ndarray) -> np.ndarray:
        """The IPID core with anti-windup and saturation (module docstring)."""
        T = self.period_s
        e_prev = e if self._e_prev is None else self._e_prev
        increment = 0.5 * T * (e + e_prev)  # trapezoidal rule
        pd = ff + self._Kd * (edot + self._Kp * e)
        tentative = self._integral + increment
        u_try = pd + self._KdKi * tentative
        # Conditional integration: drop the increment on axes where it pushes
        # the output further beyond the limit (it would only wind up).
        over = np.abs(u_try) > self.force_limit_N
        hold = over & (np.sign(increment) == np.sign(u_try)) & (increment != 0.0)
        integral = np.where(hold, self._integral, tentative)
        clamped = np.clip(integral, -self._integral_max, self._integral_max)
        self._held = hold | (clamped != integral)
        self._integral = clamped
        self._e_prev = e
        u_raw = pd + self._KdKi * clamped
        u = np.clip(u_raw, -self.force_limit_N, self.force_limit_N)
        self._saturated = u != u_raw
        return u

    # ----------------------------------------------------------- handover
    def handover(self, force, t: float, q, qd, desired) -> np.ndarray:
        """Bumpless transfer: make ``update(t, q, qd, desired)`` return ``force``.

        Used when switching controllers or gains at run time. The integrator is
        set so that ``ff + Kd (edot + Kp e + Ki I) = force`` at this sample; the
        next update with the same arguments returns ``force`` and later samples
        move on continuously from it. Without saturation or clamping, the step
        to the sample after is exactly the law's own increment (per axis)::

            u_{k+1} - force = Delta ff + Kd (Delta edot + (Kp + Ki T/2) Delta e)

        the same size as any sample-to-sample change: no bump.

        Node usage: ``f_prev`` is the force applied last; at the switching
        sample call ``new.handover(f_prev, t, q, qd, desired)`` and then
        ``new.update(t, q, qd, desired)`` (which returns ``f_prev``). For a
        gain change: ``ctrl.set_gains(g)`` then the same two calls.

        Parameters
        ----------
        force : 3 floats
            Force to continue from [N] (normally the force applied last).
        t, q, qd, desired
            As in :meth:`update`, for the sample at which the new law takes over.

        Returns
        -------
        ndarray, shape (3,)
            The force the next update will return for these arguments: ``force``,
            unless reaching it needs an integral beyond ``integral_limit_N`` or a
            force beyond the actuator limit (then the nearest reachable value).
        """
        force = finite_vector3(force, "force")
        q = finite_vector3(q, "q")
        qd = finite_vector3(qd, "qd")
        self.reset(q, qd)
        ff, e, edot = self._feedforward_and_error(q, qd, desired)
        target = np.clip(force, -self.force_limit_N, self.force_limit_N)
        integral = (target - ff - self._Kd * (edot + self._Kp * e)) / self._KdKi
        integral = np.clip(integral, -self._integral_max, self._integral_max)
        # The next update adds T (e + e_prev)/2 with e_prev = e: pre-subtract it.
        self._integral = integral - self.period_s * e
        self._e_prev = e
        achieved = ff + self._Kd * (edot + self._Kp * e) + self._KdKi * integral
        return np.clip(achieved, -self.force_limit_N, self.force_limit_N)
