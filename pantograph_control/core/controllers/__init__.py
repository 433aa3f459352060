"""Trajectory-tracking controllers in slider space (paper section 6, docs/controllers.md): each module registers
its class in :data:`CONTROLLERS` (``ipid``: Choi et al.'s inverse-optimal PID, eq. 42; ``ffopid``: nominal
feed-forward plus IPID, eq. 41; ``nric``: Kim et al.'s internal nominal model plus IPID, eq. 45).
"""

from __future__ import annotations

from typing import Sequence

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.controllers.base import TrackingController
from pantograph_control.core.controllers.gains import (ControllerSettings, IPIDGains, NRICGains, choi_gains,
                                                      closed_loop_poles)
from pantograph_control.core.controllers.registry import CONTROLLERS, ControllerEntry, register_controller
from pantograph_control.core.registry import import_submodules

# The built-in controllers register in the order of the YAML sections; any other module of this
# package (a new controller) registers when it is imported just after.
from pantograph_control.core.controllers.ipid import IPIDController  # noqa: E402  (isort: skip)
from pantograph_control.core.controllers.ffopid import FFOPIDController  # noqa: E402  (isort: skip)
from pantograph_control.core.controllers.nric import NRICController  # noqa: E402  (isort: skip)

import_submodules(__name__, __path__)

__all__ = ["CONTROLLERS", "ControllerEntry", "ControllerSettings", "FFOPIDController", "IPIDController",
           "IPIDGains", "NRICController", "NRICGains", "TrackingController", "choi_gains", "closed_loop_poles",
           "make_controller", "register_controller"]


def make_controller(name: str | None, controller_settings: ControllerSettings, model, rate_hz: float,
                    force_limit_N: float | Sequence[float]) -> TrackingController:
    """Registered controller ``name`` (None: ``controller_settings.type``) with its gains, at ``rate_hz`` [Hz] with
    ``force_limit_N`` [N]; ``model`` has ``inverse_dynamics(q, qd, qdd)`` (ignored without a model: IPID).
    ConfigError for an unknown name, a missing model or gains that do not suit the rate.
    """
    if name is None:
        name = controller_settings.type
    cls = CONTROLLERS.entry(name).controller_class
    gains = controller_settings.gains(name)
    if not cls.needs_model:
        return cls(gains, rate_hz, force_limit_N)
    if model is None or not hasattr(model, "inverse_dynamics"):
        raise ConfigError(f"controller {name!r} needs a nominal model with inverse_dynamics(), got {model!r}")
    return cls(gains, model, rate_hz, force_limit_N)
