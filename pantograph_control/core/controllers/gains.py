"""Controller gains and the ``controller:`` YAML section.

Gains are diagonal, per axis of slider space ``(x, y, z)`` (paper section 6; Choi et al.'s conditions
``K, Kp, Ki > 0``, ``Kp^2 > 2 Ki``, ``gamma > 0``). :func:`choi_gains` places the roots of the IPID loop;
:mod:`pantograph_control.tools.tuning` chooses the masses and poles (docs/tuning.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Mapping, Sequence

import numpy as np

from pantograph_control.core.controllers.registry import CONTROLLERS
from pantograph_control.core.payload_estimation import PayloadEstimationSettings
from pantograph_control.core.schema import (ConfigError, Section, entries, init_with_entries, param, require_positive,
                                            section)

__all__ = ["IPIDGains", "NRICGains", "ControllerSettings", "choi_gains", "closed_loop_poles", "HOME_EFFECTIVE_MASS_KG",
           "TUNED_EFFECTIVE_MASS_KG", "DEFAULT_SLIDING_POLE_RAD_S", "DEFAULT_ERROR_POLE_RAD_S", "DEFAULT_GAMMA",
           "DEFAULT_NOMINAL_POLE_RAD_S"]

#: Slider-space effective masses [kg] (x, y, z): the diagonal of ``M_N(q)`` of the Table 1 nominal plant,
#: no payload, at the trajectories' home pose ``p = (0.1487, 0.0031, 0.0) m`` (Table 2's start).
HOME_EFFECTIVE_MASS_KG = (190.6, 125.1, 87.4)

#: Effective masses [kg] of the shipped tuning (docs/tuning.md): ``max M_ii`` over the trajectories' poses
#: over ``max lambda_max(M^-1 diag(m))``, the fastest coupled mode at ``p + 2w`` over the whole region.
TUNED_EFFECTIVE_MASS_KG = (102.3, 64.9, 41.8)

#: Poles of the shipped defaults (docs/tuning.md): ``p`` the tuning's noise bound, ``w = p/6``, NRIC's at ``w``.
DEFAULT_SLIDING_POLE_RAD_S = 288.0
DEFAULT_ERROR_POLE_RAD_S = 48.0
DEFAULT_GAMMA = 0.05
DEFAULT_NOMINAL_POLE_RAD_S = 48.0


def _pole_placement(masses, p: float, w: float, gamma: float):
    """``(Kd, K, Kp, Ki)`` placing ``(s + p)(s + w)^2`` (:func:`choi_gains`): ``Kd``, ``K`` per axis."""
    Kd = [m * (p + 2.0 * w) for m in masses]
    Kp, Ki = w * (2.0 * p + w) / (p + 2.0 * w), p * w * w / (p + 2.0 * w)
    return Kd, tuple(float(kd - 1.0 / gamma**2) for kd in Kd), float(Kp), float(Ki)


_, _DEFAULT_K, _DEFAULT_KP, _DEFAULT_KI = _pole_placement(TUNED_EFFECTIVE_MASS_KG, DEFAULT_SLIDING_POLE_RAD_S,
                                                          DEFAULT_ERROR_POLE_RAD_S, DEFAULT_GAMMA)

_AXES = "xyz"


@dataclass(frozen=True)
class IPIDGains(Section):
    """Gains of the inverse-optimal PID of Choi et al. (paper eq. 41-42), diagonal per axis (x, y, z).

    Choi's condition ``Kp^2 > 2 Ki`` per axis makes the inverse-optimal ``Q`` of section 6 positive definite.
    """

    K: tuple[float, float, float] = param(
        _DEFAULT_K, unit="N s/m", gt=0.0, le=1.0e8,
        description="{OWNER} gain K per axis (x, y, z); effective derivative gain Kd = K + 1/gamma^2 (eq. 41).")
    Kp: tuple[float, float, float] = param(
        (_DEFAULT_KP,) * 3, unit="1/s", gt=0.0, le=1.0e5, constraints="Kp^2 > 2 Ki per axis (Choi)",
        description="{OWNER} proportional gain Kp per axis (x, y, z) of the sliding variable edot + Kp e + Ki int e.")
    Ki: tuple[float, float, float] = param(
        (_DEFAULT_KI,) * 3, unit="1/s^2", gt=0.0, le=1.0e9, constraints="Ki < Kp^2 / 2 per axis (Choi)",
        description="{OWNER} integral gain Ki per axis (x, y, z) of the sliding variable.")
    gamma: float = param(
        DEFAULT_GAMMA, unit="sqrt(m/(N s))", gt=0.0, le=1.0e3,
        description="{OWNER} L2 gain gamma of the H-infinity index (eq. 37); adds 1/gamma^2 to K.")
    integral_limit_N: float = param(
        1500.0, unit="N", ge=0.0, le=1.0e12,
        description="{OWNER} clamp of the integral action |Kd Ki int e| per axis (0: no integral action).")
    key: str = field(default="controller.ipid", repr=False, compare=False)

    def __post_init__(self):
        super().__post_init__()
        p = self.key
        for i, axis in enumerate(_AXES):
            kp, ki = self.Kp[i], self.Ki[i]
            if not kp * kp > 2.0 * ki:
                raise ConfigError(f"{p}.Ki[{axis}] = {ki!r} violates Choi's condition Kp^2 > 2 Ki "
                                  f"(Kp[{axis}] = {kp!r}, so Ki[{axis}] must be < {kp * kp / 2.0!r})")

    # Gains as arrays for the control law (computed once per gain change).
    @property
    def Kd(self) -> np.ndarray:
        """Effective derivative gain ``K + 1/gamma^2`` per axis [N s/m]."""
        return np.asarray(self.K, dtype=float) + 1.0 / self.gamma**2

    @classmethod
    def gain_names(cls) -> list[str]:
        """Names of the YAML keys (every field except ``key``)."""
        return [f.name for f in fields(cls) if f.compare]

    @classmethod
    def from_poles(cls, mass_kg, sliding_pole_rad_s: float, error_pole_rad_s: float, gamma: float, *,
                   integral_limit_N: float = 1500.0, key: str | None = None):
        """The tuning's gains of this class: the IPID part by :func:`choi_gains`; keys a subclass adds keep their
        defaults unless it overrides this method."""
        key = key or cls.__dataclass_fields__["key"].default
        base = choi_gains(mass_kg, sliding_pole_rad_s, error_pole_rad_s, gamma, integral_limit_N=integral_limit_N,
                          key=key)
        return base if type(base) is cls else cls(**{name: getattr(base, name) for name in base.gain_names()}, key=key)

    def check_rate(self, rate_hz: float) -> None:
        """Conditions that depend on the controller rate [Hz] (none for the IPID part)."""


@dataclass(frozen=True)
class NRICGains(IPIDGains):
    """IPID gains plus the internal loop ``qdd_N = qdd_D + k1 edot_DN + k2 e_DN`` of NRIC (paper eq. 45)."""

    k1: tuple[float, float, float] = param(
        (2.0 * DEFAULT_NOMINAL_POLE_RAD_S,) * 3, unit="1/s", gt=0.0, le=1.0e5,
        constraints="k1 < 2 rates.control_hz (discrete stability)",
        description="{OWNER} internal loop velocity gain k1 per axis (x, y, z) (eq. 45).")
    k2: tuple[float, float, float] = param(
        (DEFAULT_NOMINAL_POLE_RAD_S**2,) * 3, unit="1/s^2", gt=0.0, le=1.0e9,
        constraints="k2 < 2 k1 rates.control_hz (discrete stability)",
        description="{OWNER} internal loop position gain k2 per axis (x, y, z) (eq. 45).")
    key: str = field(default="controller.nric", repr=False, compare=False)

    @classmethod
    def from_poles(cls, mass_kg, sliding_pole_rad_s: float, error_pole_rad_s: float, gamma: float, *,
                   integral_limit_N: float = 1500.0, key: str | None = None):
        """IPID part as :meth:`IPIDGains.from_poles`, internal loop critically damped at the error pole ``w``:
        ``k1 = 2 w``, ``k2 = w^2``."""
        ipid = super().from_poles(mass_kg, sliding_pole_rad_s, error_pole_rad_s, gamma,
                                  integral_limit_N=integral_limit_N, key=key)
        w = require_positive("nominal_pole_rad_s", error_pole_rad_s)
        return replace(ipid, k1=(2.0 * w,) * 3, k2=(w * w,) * 3)

    def check_rate(self, rate_hz: float) -> None:
        """Raise ConfigError unless the internal model's discrete loop is stable at ``rate_hz``: integrated exactly
        over each period, ``e_DN`` has the characteristic polynomial ``z^2 - (2 - T k1 - T^2 k2/2) z + (1 - T k1 +
        T^2 k2/2)``, stable iff (Jury) ``T k1 < 2`` and ``T k2 < 2 k1``."""
        T = 1.0 / rate_hz
        for i, axis in enumerate(_AXES):
            if not T * self.k1[i] < 2.0:
                raise ConfigError(f"{self.key}.k1[{axis}] = {self.k1[i]!r} makes the internal model unstable at "
                                  f"{rate_hz} Hz: need k1 < 2 rate = {2.0 * rate_hz!r}")
            if not T * self.k2[i] < 2.0 * self.k1[i]:
                raise ConfigError(f"{self.key}.k2[{axis}] = {self.k2[i]!r} makes the internal model unstable at "
                                  f"{rate_hz} Hz: need k2 < 2 k1 rate = {2.0 * self.k1[i] * rate_hz!r}")


def closed_loop_poles(mass_kg: float, Kd: float, Kp: float, Ki: float) -> np.ndarray:
    """Roots [rad/s] of ``m s^3 + Kd s^2 + Kd Kp s + Kd Ki``, the loop ``m edd = -Kd (edot + Kp e + Ki int e)``."""
    return np.roots([mass_kg, Kd, Kd * Kp, Kd * Ki])


def choi_gains(mass_kg: Sequence[float] = TUNED_EFFECTIVE_MASS_KG,
               sliding_pole_rad_s: float = DEFAULT_SLIDING_POLE_RAD_S,
               error_pole_rad_s: float = DEFAULT_ERROR_POLE_RAD_S, gamma: float = DEFAULT_GAMMA, *,
               integral_limit_N: float = 1500.0, nominal_pole_rad_s: float | None = None,
               key: str = "controller.ipid") -> IPIDGains | NRICGains:
    """IPID gains placing the roots of ``m s^3 + Kd s^2 + Kd Kp s + Kd Ki`` per axis (Choi et al.'s structure).

    The roots are ``-p`` (the sliding variable ``edot + Kp e + Ki int e``) and ``-w`` twice (the error
    dynamics it converges onto): ``Kd = m (p + 2w)``, ``Kp = w (2p + w) / (p + 2w)``, ``Ki = p w^2 / (p + 2w)``,
    ``K = Kd - 1/gamma^2``; Choi's ``Kp^2 > 2 Ki`` holds for every ``p, w > 0``. ``mass_kg`` [kg]: effective
    slider masses. With ``nominal_pole_rad_s`` ``w_N``: :class:`NRICGains`, ``k1 = 2 w_N``, ``k2 = w_N^2``.
    ConfigError if a pole, mass or gamma is not positive, or ``1/gamma^2 >= Kd`` on an axis.
    """
    m = [require_positive(f"mass_kg[{axis}]", mass) for axis, mass in zip(_AXES, mass_kg)]
    p = require_positive("sliding_pole_rad_s", sliding_pole_rad_s)
    w = require_positive("error_pole_rad_s", error_pole_rad_s)
    gamma = require_positive("gamma", gamma)
    Kd, K, Kp, Ki = _pole_placement(m, p, w, gamma)
    for i, axis in enumerate(_AXES):
        if K[i] <= 0.0:
            raise ConfigError(f"gamma = {gamma!r} gives 1/gamma^2 = {1.0 / gamma**2!r} N s/m >= Kd[{axis}] = "
                              f"{float(Kd[i])!r}; increase gamma or the poles")
    common = dict(K=K, Kp=(Kp,) * 3, Ki=(Ki,) * 3, gamma=gamma, integral_limit_N=integral_limit_N, key=key)
    if nominal_pole_rad_s is None:
        return IPIDGains(**common)
    wn = require_positive("nominal_pole_rad_s", nominal_pole_rad_s)
    return NRICGains(**common, k1=(2.0 * wn,) * 3, k2=(wn * wn,) * 3)


@dataclass(frozen=True, init=False)
class ControllerSettings(Section):
    """The ``controller:`` YAML section: the active controller and one ``controller.<name>`` gains section
    per registered controller (defaults if not given; ``settings.ffopid``, :meth:`gains`)."""

    key = "controller"

    type: str = param(
        "ffopid", choices=CONTROLLERS.names,
        description="Active controller. A change hands over bumplessly (integrators reset, no force jump).")
    payload_estimation: PayloadEstimationSettings = section(PayloadEstimationSettings)
    sections: Mapping[str, IPIDGains] = entries(CONTROLLERS)

    __init__ = init_with_entries

    def gains(self, name: str | None = None) -> IPIDGains:
        """Gains of controller ``name`` (default: the active ``type``)."""
        return self.sections[CONTROLLERS.entry(self.type if name is None else name).name]
