"""NRIC of Kim et al. (paper eq. 44-45): internal nominal model plus IPID on real-vs-nominal."""

from __future__ import annotations

import numpy as np

from pantograph_control.core.schema import finite_floats3
from pantograph_control.core.controllers.base import TrackingController, difference3, floats3
from pantograph_control.core.controllers.gains import NRICGains
from pantograph_control.core.controllers.registry import register_controller

__all__ = ["NRICController"]


@register_controller("nric", NRICGains)
class NRICController(TrackingController):
    """Nonlinear robust internal-loop compensator (paper eq. 45). An internal nominal model ``(q_N, qd_N)`` follows
    the desired trajectory under computed torque, ``tau_N = ID_N(q_N, qd_N, qdd_D + b)``,
    ``b = k1 edot_DN + k2 e_DN``, and the IPID term on ``e_RN = q_N - q`` makes the real plant follow it:
    ``u = tau_N + (K + I/gamma^2)(edot_RN + Kp e_RN + Ki int e_RN)``. The model is integrated exactly over whole
    periods (1 to ``1 / (T_c k1)``), ``b`` held and ``qdd_D`` linear (docs/controllers.md, "NRIC's internal model");
    :meth:`reset` and :meth:`handover` put it on the measured state."""

    def __init__(self, gains: NRICGains, model, rate_hz: float, force_limit_N):
        self.model = model
        self._sample_time_s = 0.0  # time of the sample being computed [s]
        self._tau = np.empty(3)  # the feed-forward's buffer (inverse_dynamics(..., out=)) [N]
        super().__init__(gains, rate_hz, force_limit_N)

    def set_gains(self, gains: NRICGains) -> None:
        """As :meth:`TrackingController.set_gains`, plus the internal loop's ``k1, k2``."""
        super().set_gains(gains)
        self._k12 = tuple(zip(map(float, gains.k1), map(float, gains.k2)))
        # Longest model step over unanswered states: h k1 <= 1, half the discrete loop's limit h k1 < 2.
        self._max_step_periods = max(1, int(1.0 / (self.period_s * max(map(float, gains.k1)))))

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
        """As :meth:`TrackingController.update`; the model steps the whole periods to ``t`` [s] (a missed tick
        does not leave it behind: docs/controllers.md, "NRIC in real time")."""
        self._sample_time_s = float(t)
        force = super().update(t, q, qd, desired)
        self._pending = self._step  # taken at the next update (_begin_sample); handover takes none
        return force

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
        tau = self.model.inverse_dynamics(qN, qdN, [qddD[k] + b[k] for k in range(3)], out=self._tau).tolist()
        self._step = (b, qddD, self._sample_time_s)
        return tau, difference3(qN, q), difference3(qdN, qd)
