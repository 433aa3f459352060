"""Trajectory-tracking controllers in slider space (paper section 6).

``make_controller(name, settings, plant, rate_hz, force_limit_N)`` builds one of

* ``'ipid'``: Choi et al.'s inverse-optimal PID (eq. 42),
* ``'ffopid'``: the paper's nominal feed-forward plus IPID (eq. 41),
* ``'nric'``: Kim et al.'s internal nominal model plus IPID (eq. 45).

All share the IPID core of :mod:`.base`; gains and the ``controller:`` YAML
section live in :mod:`.gains`. See docs/controllers.md.
"""

from __future__ import annotations

from typing import Sequence

from pantograph_control.core.config import ConfigError
from pantograph_control.core.controllers.base import Controller, ControllerState, TrackingController
from pantograph_control.core.controllers.ffopid import FFOPIDController
from pantograph_control.core.controllers.gains import (
    CONTROLLER_NAMES,
    ControllerSettings,
    IPIDGains,
    NRICGains,
    choi_gains,
    closed_loop_poles,
)
from pantograph_control.core.controllers.ipid import IPIDController
from pantograph_control.core.controllers.nric import NRICController

__all__ = [
    "CONTROLLER_NAMES",
    "Controller",
    "ControllerSettings",
    "ControllerState",
    "FFOPIDController",
    "IPIDController",
    "IPIDGains",
    "NRICController",
    "NRICGains",
    "TrackingController",
    "choi_gains",
    "closed_loop_poles",
    "make_controller",
]

_CLASSES = {"ipid": IPIDController, "ffopid": FFOPIDController, "nric": NRICController}


def make_controller(
    name: str | None,
    controller_settings: ControllerSettings,
    plant,
    rate_hz: float,
    force_limit_N: float | Sequence[float],
) -> TrackingController:
    """Build controller ``name`` with its own gains from ``controller_settings``.

    Parameters
    ----------
    name : {'ipid', 'ffopid', 'nric'} or None
        None selects ``controller_settings.type``.
    controller_settings : ControllerSettings
    plant : NominalPlant-like
        ``inverse_dynamics(q, qd, qdd)``; not used by IPID (may be None there).
    rate_hz : float
        Controller rate [Hz] (``settings.rates.control_hz``).
    force_limit_N : float or 3 floats
        Per-actuator saturation [N] (``settings.actuators.force_limit_N``).

    Raises
    ------
    ConfigError
        Unknown name (the message lists the valid ones), a missing plant, or
        gains that do not suit the rate.
    """
    if name is None:
        name = controller_settings.type
    if name not in _CLASSES:
        raise ConfigError(f"unknown controller {name!r}; valid names are {list(CONTROLLER_NAMES)}")
    gains = controller_settings.gains(name)
    if name == "ipid":
        return IPIDController(gains, rate_hz, force_limit_N)
    if plant is None or not hasattr(plant, "inverse_dynamics"):
        raise ConfigError(f"controller {name!r} needs a nominal plant with inverse_dynamics(), got {plant!r}")
    return _CLASSES[name](gains, plant, rate_hz, force_limit_N)
