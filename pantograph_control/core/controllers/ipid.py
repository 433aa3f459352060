"""IPID of Choi et al. (paper section 6, eq. 42-43): PID only, no model."""

from __future__ import annotations

from pantograph_control.core.controllers.base import TrackingController, difference3, floats3
from pantograph_control.core.controllers.gains import IPIDGains
from pantograph_control.core.controllers.registry import register_controller

__all__ = ["IPIDController"]


@register_controller("ipid", IPIDGains)
class IPIDController(TrackingController):
    """Inverse-optimal PID ``u = (K + I/gamma^2)(edot + Kp e + Ki int e)``, ``e = q_D - q``.

    Gravity (about 200 N static) is carried by the integral action alone, so
    ``integral_limit_N`` must exceed the static forces. See
    :class:`~pantograph_control.core.controllers.base.TrackingController` for
    parameters and the discrete-time rules.
    """

    needs_model = False

    def _feedforward_and_error(self, q, qd, desired):
        return (0.0, 0.0, 0.0), difference3(floats3(desired.q_m), q), difference3(floats3(desired.qd_m_s), qd)
