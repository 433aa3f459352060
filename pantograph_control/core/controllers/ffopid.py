"""FFOPID, the paper's controller (eq. 41): nominal feed-forward plus IPID."""

from __future__ import annotations

import numpy as np

from pantograph_control.core.controllers.base import TrackingController, floats3
from pantograph_control.core.controllers.gains import IPIDGains
from pantograph_control.core.controllers.registry import register_controller

__all__ = ["FFOPIDController"]


@register_controller("ffopid", IPIDGains)
class FFOPIDController(TrackingController):
    """``u = ID_N(q_D, qd_D, qdd_D) + (K + I/gamma^2)(edot + Kp e + Ki int e)`` (eq. 41). ``model.inverse_dynamics``
    (eq. 32) is evaluated along the *desired* trajectory, never on measurements, so sensor noise does not enter the
    feed-forward."""

    def __init__(self, gains: IPIDGains, model, rate_hz: float, force_limit_N):
        self.model = model
        self._ff = np.empty(3)  # the feed-forward's buffer (inverse_dynamics(..., out=)) [N]
        super().__init__(gains, rate_hz, force_limit_N)

    def _feedforward(self, desired):
        return self.model.inverse_dynamics(floats3(desired.q_m), floats3(desired.qd_m_s), floats3(desired.qdd_m_s2),
                                           out=self._ff).tolist()
