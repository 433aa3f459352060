"""The IPID core shared by every controller, and the controller interface (:class:`TrackingController`). At each
sample (period ``T = 1/rate_hz``) ``f_k = sat(ff_k + Kd (edot_k + Kp e_k + Ki I_k))``, ``Kd = K + 1/gamma^2``; only
the feed-forward ``ff`` and the error ``(e, edot)`` differ between the controllers (paper eq. 41-45). The
discrete-time rules: docs/controllers.md."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from pantograph_control.core.schema import ConfigError, finite_floats3, finite_vector3
from pantograph_control.core.controllers.gains import IPIDGains

__all__ = ["TrackingController", "floats3", "difference3"]


def floats3(vector) -> list:
    """A 3-vector's numbers for the scalar tick: an array's as plain floats, a sequence as it is."""
    return vector.tolist() if isinstance(vector, np.ndarray) else vector


def difference3(a, b) -> tuple[float, float, float]:
    """``a - b`` of two sequences of 3 floats (one IEEE subtraction per axis, as the arrays')."""
    return a[0] - b[0], a[1] - b[1], a[2] - b[2]


class TrackingController:
    """The IPID core; a subclass adds its feed-forward (:meth:`_feedforward` or :meth:`_feedforward_and_error`),
    sets :attr:`needs_model` and is registered with ``register_controller`` (which sets ``name``, ``gains_type``).
    ``rate_hz`` [Hz]: ``rates.control_hz`` (``T = 1/rate_hz`` integrates); ``force_limit_N`` [N] per actuator."""

    name = "base"
    gains_type: type = IPIDGains
    #: Whether the constructor takes the nominal model: ``cls(gains, model, rate_hz, force_limit_N)``
    #: if True, ``cls(gains, rate_hz, force_limit_N)`` if False.
    needs_model: bool = True

    def __init__(self, gains: IPIDGains, rate_hz: float, force_limit_N: float | Sequence[float]):
        self.rate_hz = float(rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self.force_limit_N = np.broadcast_to(np.asarray(force_limit_N, dtype=float), (3,)).copy()
        self.set_gains(gains)
        self.reset(np.zeros(3))
        # Until reset() is called, the first update resets to its measured state.
        self._fresh = True

    def set_gains(self, gains: IPIDGains) -> None:
        """Swap gains at run time, keeping ``I``: call :meth:`handover` next for a bumpless change."""
        if not isinstance(gains, self.gains_type):
            raise ConfigError(f"{self.name} needs {self.gains_type.__name__}, got {type(gains).__name__}")
        gains.check_rate(self.rate_hz)
        self.gains = gains
        self._Kd = gains.Kd
        self._Kp = np.asarray(gains.Kp)
        self._Ki = np.asarray(gains.Ki)
        self._KdKi = self._Kd * self._Ki
        self._integral_max = gains.integral_limit_N / self._KdKi  # [m s]
        # The tick's per-axis constants as plain floats: the scalar core below performs the
        # array arithmetic's IEEE operations one axis at a time, several times faster.
        self._axes = tuple(zip(*(np.asarray(v, dtype=float).tolist() for v in (
            self._Kd, self._Kp, self._KdKi, self._integral_max, self.force_limit_N))))

    def reset(self, q, qd=None) -> None:
        """Clear the integrator and history (``q`` [m], ``qd`` [m/s]: NRIC's model); the first update then
        integrates with ``e_{-1} = e_0`` (``I_0 = T e_0``), trapezoids afterwards."""
        self._fresh = False
        self._integral = [0.0, 0.0, 0.0]  # int e dt per axis [m s]
        self._e_prev: tuple | None = None
        self._saturated = (False, False, False)  # axes clipped at the last sample
        self._held = (False, False, False)  # axes whose increment was dropped or clamped

    def _feedforward(self, desired):
        """The feed-forward [N] of this sample, 3 floats; every subclass gives its own (IPID: zero)."""
        raise NotImplementedError

    def _feedforward_and_error(self, q, qd, desired):
        """``(ff [N], e [m], edot [m/s])``, 3 floats each (``q``, ``qd``: float tuples), ``e = q_D - q``; changes
        no state but what the next :meth:`_begin_sample` needs (:meth:`handover` calls it)."""
        return (self._feedforward(desired), difference3(floats3(desired.q_m), q),
                difference3(floats3(desired.qd_m_s), qd))

    def _begin_sample(self, desired) -> None:
        """Hook called once per update before the output is computed (NRIC's model step)."""

    def update(self, t: float, q, qd, desired) -> np.ndarray:
        """Saturated slider forces [N], a new array (3,), for one sample at ``t`` [s] (the nominal period is
        integrated) from the state ``q`` [m], ``qd`` [m/s] and the ``desired`` Setpoint; a first update resets."""
        q = finite_floats3(q, "q")
        qd = finite_floats3(qd, "qd")
        if self._fresh:
            self.reset(q, qd)
        self._begin_sample(desired)
        ff, e, edot = self._feedforward_and_error(q, qd, desired)
        return self._ipid(ff, e, edot)

    def _ipid(self, ff, e, edot) -> np.ndarray:
        """The IPID core with anti-windup and saturation (module docstring), axis by axis in floats."""
        half_T = 0.5 * self.period_s
        e_prev = e if self._e_prev is None else self._e_prev
        u, integral, held, saturated = [], [], [], []
        for k, (Kd, Kp, KdKi, integral_max, limit) in enumerate(self._axes):
            e_k = e[k]
            increment = half_T * (e_k + e_prev[k])  # trapezoidal rule
            pd = ff[k] + Kd * (edot[k] + Kp * e_k)
            previous = self._integral[k]
            tentative = previous + increment
            u_try = pd + KdKi * tentative
            # Conditional integration: drop the increment where it pushes the output
            # further beyond the limit (it would only wind up).
            hold = abs(u_try) > limit and increment != 0.0 and (increment > 0.0) == (u_try > 0.0)
            value = previous if hold else tentative
            clamped = min(max(value, -integral_max), integral_max)
            u_raw = pd + KdKi * clamped
            u_k = min(max(u_raw, -limit), limit)
            integral.append(clamped)
            held.append(hold or clamped != value)
            saturated.append(u_k != u_raw)
            u.append(u_k)
        self._integral = integral
        self._e_prev = tuple(e)
        self._held = tuple(held)
        self._saturated = tuple(saturated)
        return np.array(u)

    def handover(self, force, t: float, q, qd, desired) -> np.ndarray:
        """Bumpless transfer: set ``I`` so that ``update(t, q, qd, desired)`` returns ``force`` [N].

        The step to the sample after is then the law's own increment (no bump, docs/controllers.md)::

            u_{k+1} - force = Delta ff + Kd (Delta edot + (Kp + Ki T/2) Delta e)

        Returns the force the next update gives: ``force``, or the nearest the integral clamp and limits allow.
        """
        force = finite_vector3(force, "force")
        q, qd = finite_floats3(q, "q"), finite_floats3(qd, "qd")
        self.reset(q, qd)
        ff, e, edot = (np.array(v, dtype=float) for v in self._feedforward_and_error(q, qd, desired))
        target = np.clip(force, -self.force_limit_N, self.force_limit_N)
        integral = (target - ff - self._Kd * (edot + self._Kp * e)) / self._KdKi
        integral = np.clip(integral, -self._integral_max, self._integral_max)
        # The next update adds T (e + e_prev)/2 with e_prev = e: pre-subtract it.
        self._integral = (integral - self.period_s * e).tolist()
        self._e_prev = tuple(e.tolist())
        achieved = ff + self._Kd * (edot + self._Kp * e) + self._KdKi * integral
        return np.clip(achieved, -self.force_limit_N, self.force_limit_N)
