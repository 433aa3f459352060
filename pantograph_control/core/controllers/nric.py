"""NRIC of Kim et al. (paper eq. 44-45): internal nominal plant plus IPID on real-vs-nominal."""

from __future__ import annotations

import numpy as np

from pantograph_control.core.schema import finite_floats3
from pantograph_control.core.controllers.base import TrackingController, difference3, floats3
from pantograph_control.core.controllers.gains import NRICGains
from pantograph_control.core.controllers.registry import register_controller

__all__ = ["NRICController"]


@register_controller("nric", NRICGains)
class NRICController(TrackingController):
    """Nonlinear robust internal-loop compensator (paper eq. 45).

    An internal copy of the nominal plant, state ``(q_N, qd_N)``, is driven by
    computed-torque control toward the desired trajectory::

        a_k     = qdd_D + k1 (qd_D - qd_N) + k2 (q_D - q_N)
        tau_N,k = M_N(q_N) a_k + C_N qd_N + g_N = ID_N(q_N, qd_N, a_k)

    and the real plant is made to follow the internal one by the IPID term on
    ``e_RN = q_N - q``::

        u_k = tau_N,k + (K + I/gamma^2)(edot_RN + Kp e_RN + Ki int e_RN).

    Internal model integration
    --------------------------
    Computed torque on the model itself cancels its dynamics exactly, so
    ``qdd_N = M_N^{-1}(tau_N - bias) = a``; no forward-dynamics solve is
    needed. Over each period the model's acceleration is the feedback part
    ``b_k = k1 edot_DN,k + k2 e_DN,k`` held constant (zero-order hold, as the
    force is held) plus ``qdd_D`` interpolated linearly between the samples
    (first-order hold), and it is integrated exactly::

        qd_N,k+1 = qd_N,k + T b_k + T (qdd_D,k + qdd_D,k+1) / 2
        q_N,k+1  = q_N,k + T qd_N,k + T^2/2 b_k + T^2 (2 qdd_D,k + qdd_D,k+1) / 6

    ``T`` is the time between the two samples in whole control periods (at least one, at most
    ``1 / (T_c k1)``, so that the held ``b`` keeps the step stable; a state the loop did not answer is
    a period the model still steps over). The step to ``k+1`` is taken at the start of update ``k+1``,
    when ``qdd_D,k+1`` is known. The discrete ``e_DN`` loop is stable iff ``T k1 < 2`` and
    ``T k2 < 2 k1`` (:meth:`NRICGains.check_rate`).

    :meth:`reset` and :meth:`handover` put the internal model on the measured state (``e_RN = 0``);
    :meth:`set_internal_state` puts it anywhere, e.g. on the desired trajectory, where NRIC coincides
    with FFOPID (docs/controllers.md).
    """

    def __init__(self, gains: NRICGains, plant, rate_hz: float, force_limit_N):
        self.plant = plant
        self._qN = np.zeros(3)
        self._qdN = np.zeros(3)
        self._pending = None
        self._sample_time_s = 0.0  # time of the sample being computed [s]
        self._tau = np.empty(3)  # the feed-forward's buffer (inverse_dynamics(..., out=)) [N]
        super().__init__(gains, rate_hz, force_limit_N)

    def set_gains(self, gains: NRICGains) -> None:
        """As :meth:`TrackingController.set_gains`, plus the internal loop's ``k1, k2``."""
        super().set_gains(gains)
        self._k1 = np.asarray(gains.k1)
        self._k2 = np.asarray(gains.k2)
        self._k12 = tuple(zip(self._k1.astype(float).tolist(), self._k2.astype(float).tolist()))
        # Longest model step over unanswered states: h k1 <= 1, half the discrete loop's limit h k1 < 2.
        self._max_step_periods = max(1, int(1.0 / (self.period_s * float(np.max(self._k1)))))

    def reset(self, q, qd=None) -> None:
        """Clear history; internal model at the measured state ``(q, qd)`` (``qd`` default 0)."""
        super().reset(q, qd)
        self.set_internal_state(q, np.zeros(3) if qd is None else qd)

    def set_internal_state(self, q_N, qd_N) -> None:
        """Place the internal nominal model at ``q_N`` [m], ``qd_N`` [m/s] for the next update."""
        self._qN = finite_floats3(q_N, "q_N")
        self._qdN = finite_floats3(qd_N, "qd_N")
        self._pending = None  # no step to take before the next output

    def update(self, t: float, q, qd, desired) -> np.ndarray:
        """As :meth:`TrackingController.update`; the internal model steps the whole periods to ``t`` [s].

        So that a missed tick does not leave the model a period behind (docs/controllers.md, "NRIC in real time").
        """
        self._sample_time_s = float(t)
        return super().update(t, q, qd, desired)

    @property
    def internal_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The internal nominal model's ``(q_N [m], qd_N [m/s])`` (copies), as of the last model step."""
        return np.array(self._qN), np.array(self._qdN)

    def _begin_sample(self, desired) -> None:
        if self._pending is None:
            return
        b, qdd0, t0 = self._pending
        qdd1 = floats3(desired.qdd_m_s2)
        periods = round((self._sample_time_s - t0) / self.period_s)
        T = self.period_s * min(max(1, periods), self._max_step_periods)
        half_T2, T2_6, half_T = 0.5 * T * T, T * T / 6.0, 0.5 * T
        qN, qdN = self._qN, self._qdN
        self._qN = tuple(qN[k] + T * qdN[k] + half_T2 * b[k] + T2_6 * (2.0 * qdd0[k] + qdd1[k]) for k in range(3))
        self._qdN = tuple(qdN[k] + T * b[k] + half_T * (qdd0[k] + qdd1[k]) for k in range(3))
        self._pending = None

    def _feedforward_and_error(self, q, qd, desired):
        qD, qdD, qddD = floats3(desired.q_m), floats3(desired.qd_m_s), floats3(desired.qdd_m_s2)
        qN, qdN = self._qN, self._qdN
        b = tuple(k1 * (qdD[k] - qdN[k]) + k2 * (qD[k] - qN[k]) for k, (k1, k2) in enumerate(self._k12))
        tau = self.plant.inverse_dynamics(qN, qdN, [qddD[k] + b[k] for k in range(3)], out=self._tau).tolist()
        # The model step is taken at the next update (_begin_sample); handover
        # resets first, which drops it, so handover leaves the model in place.
        self._pending = (b, qddD, self._sample_time_s)
        return tau, difference3(qN, q), difference3(qdN, qd)

    def handover(self, force, t, q, qd, desired):
        """Bumpless transfer with the internal model on the measured state ``(q, qd)``.

        See :meth:`TrackingController.handover`; the model is not stepped, so
        ``update(t, q, qd, desired)`` right after returns ``force``.
        """
        achieved = super().handover(force, t, q, qd, desired)
        self._pending = None
        return achieved
