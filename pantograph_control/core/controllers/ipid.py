"""IPID of Choi et al. (paper section 6, eq. 42-43): PID only, no model."""

from __future__ import annotations

from pantograph_control.core.controllers.base import TrackingController
from pantograph_control.core.controllers.gains import IPIDGains
from pantograph_control.core.controllers.registry import register_controller

__all__ = ["IPIDController"]


@register_controller("ipid", IPIDGains)
class IPIDController(TrackingController):
    """Inverse-optimal PID ``u = (K + I/gamma^2)(edot + Kp e + Ki int e)``, ``e = q_D - q``. Gravity (about 200 N
    static) is carried by the integral action alone, so ``integral_limit_N`` must exceed the static forces."""

    needs_model = False

    def _feedforward(self, desired):
        return (0.0, 0.0, 0.0)
