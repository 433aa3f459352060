"""The perturbed worlds of the robustness study: distributions, their YAML section, the draws.

Each sample ``k`` of a study with seed ``S`` is one perturbed world, drawn
from its own generator ``numpy.random.default_rng([S, k])``: a sample's
world depends on ``(S, k)`` only, never on which process drew it, in which
order, or how many samples the study has. That is what makes the study
reproducible on any backend and lets ``--resume`` and ``--only`` rerun
exactly the same worlds.

The YAML section ``robustness:`` of ``config/pantograph.yaml`` holds one
distribution per drawn parameter, e.g.::

    payload_kg: {distribution: "uniform", low: 0.0, high: 4.0}
    noise_variance_m2: {distribution: "choice", values: [0.0, 1.0e-9]}
    delay_periods: {distribution: "integers", low: 0, high: 2}

This module imports no PyBullet and no rclpy.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any, Mapping

import numpy as np

from pantograph_control.core.schema import (
    ConfigError,
    mapping_to_dataclass,
    require_finite,
    require_int,
    require_positive,
)
from pantograph_control.core.settings import MAX_PAYLOAD_KG
from pantograph_control.core.mechanism import MechanismSettings

__all__ = [
    "DISTRIBUTIONS",
    "PAPER_TRAJECTORIES",
    "controller_names",
    "trajectory_names",
    "VELOCITY_SOURCES",
    "LINK_MASS_FIELDS",
    "Distribution",
    "RobustnessSettings",
    "World",
    "draw_world",
]

#: The paper's trajectories (section 7): what a sample chooses from by default.
PAPER_TRAJECTORIES = ("quintic", "sine_2", "sine_6", "sine_20", "pick_and_place")


def controller_names() -> tuple[str, ...]:
    """Every registered controller, in the registry's order."""
    from pantograph_control.core.controllers import CONTROLLERS

    return tuple(CONTROLLERS)


def trajectory_names() -> tuple[str, ...]:
    """Every registered trajectory."""
    from pantograph_control.core.trajectories import TRAJECTORIES

    return tuple(TRAJECTORIES)


#: Distribution kinds of the ``robustness:`` section.
DISTRIBUTIONS = ("uniform", "integers", "choice")

#: ``kalman``: the controller sees the velocity estimated from the measured positions by the
#: core's model-based observer; ``plant``: the plant's own (exact) velocity.
VELOCITY_SOURCES = ("kalman", "plant")

#: The real plant's link masses, each scaled by its own draw (fields of MechanismSettings).
LINK_MASS_FIELDS = tuple(f.name for f in fields(MechanismSettings) if f.name.endswith("_kg"))


@dataclass(frozen=True)
class Distribution:
    """One drawn parameter's distribution.

    Attributes
    ----------
    distribution : {'uniform', 'integers', 'choice'}
        ``uniform``: a float in ``[low, high)``; ``integers``: an integer in
        ``[low, high]`` (both ends included), each equally likely; ``choice``:
        one of ``values``, each equally likely.
    low, high : float or int
        Bounds of ``uniform`` and ``integers`` (``low <= high``).
    values : tuple
        The values of ``choice`` (at least one).
    key : str
        The YAML key, for error messages (not a setting).
    """

    distribution: str
    low: Any = None
    high: Any = None
    values: tuple = ()
    key: str = field(default="robustness", repr=False, compare=False)

    def __post_init__(self):
        name = self.key
        if self.distribution not in DISTRIBUTIONS:
            raise ConfigError(
                f"{name}.distribution must be one of {list(DISTRIBUTIONS)}, got {self.distribution!r}"
            )
        if self.distribution == "choice":
            if self.low is not None or self.high is not None:
                raise ConfigError(f"{name}: a 'choice' takes 'values', not 'low'/'high'")
            values = self.values
            if isinstance(values, (str, bytes)) or not hasattr(values, "__len__") or len(values) == 0:
                raise ConfigError(f"{name}.values must be a non-empty list, got {values!r}")
            object.__setattr__(self, "values", tuple(values))
            return
        if self.values:
            raise ConfigError(f"{name}: a '{self.distribution}' distribution takes 'low' and 'high', not 'values'")
        if self.low is None or self.high is None:
            raise ConfigError(f"{name}: a '{self.distribution}' distribution needs both 'low' and 'high'")
        if self.distribution == "integers":
            low = require_int(f"{name}.low", self.low, -(2**31))
            high = require_int(f"{name}.high", self.high, low)
        else:
            low = require_finite(f"{name}.low", self.low)
            high = require_finite(f"{name}.high", self.high)
            if high < low:
                raise ConfigError(f"{name}.high must be >= low = {low}, got {high}")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any] | None, key: str) -> "Distribution":
        """Build from a YAML mapping ``{distribution: ..., low/high or values}``; unknown keys raise."""
        if not isinstance(mapping, Mapping):
            raise ConfigError(
                f"{key} must be a mapping like {{distribution: uniform, low: 0.0, high: 1.0}}, got {mapping!r}"
            )
        if "distribution" not in mapping:
            raise ConfigError(f"{key} needs a 'distribution' (one of {list(DISTRIBUTIONS)})")
        unknown = sorted(set(mapping) - {"distribution", "low", "high", "values"})
        if unknown:
            raise ConfigError(f"unknown key(s) {unknown} in '{key}'; expected distribution and low/high or values")
        return cls(**dict(mapping), key=key)

    def support(self) -> tuple:
        """Every value the distribution can give (``choice``) or its bounds ``(low, high)``."""
        return self.values if self.distribution == "choice" else (self.low, self.high)

    def draw(self, rng: np.random.Generator):
        """One draw from ``rng`` (a Python float, int or the chosen value)."""
        if self.distribution == "uniform":
            return float(rng.uniform(self.low, self.high))
        if self.distribution == "integers":
            return int(rng.integers(self.low, self.high, endpoint=True))
        return self.values[int(rng.integers(len(self.values)))]

    def to_mapping(self) -> dict:
        """The YAML form (what ``meta.distributions`` of robustness.json records)."""
        if self.distribution == "choice":
            return {"distribution": "choice", "values": list(self.values)}
        return {"distribution": self.distribution, "low": self.low, "high": self.high}


def _check_support(dist: Distribution, check) -> None:
    for value in dist.support():
        check(value)


def _default(distribution: str, **kwargs):
    return field(default_factory=lambda: Distribution(distribution, **kwargs))


@dataclass(frozen=True)
class RobustnessSettings:
    """The YAML section ``robustness:``: what a perturbed world draws, and how long it runs.

    Attributes
    ----------
    link_mass_scale : Distribution
        Factor [-] applied to each link mass of the real plant (``mechanism:``),
        one independent draw per link; > 0. The controllers' nominal model keeps
        its masses: the scaled masses are model error.
    payload_kg : Distribution
        Real payload at E [kg], within ``[0, MAX_PAYLOAD_KG]``; the model assumes
        the file's ``payload_kg``.
    noise_variance_m2 : Distribution
        Variance of the Gaussian noise on the measured slider positions [m^2], >= 0.
    delay_periods : Distribution
        Loop delay [control periods], an integer >= 0: the force computed at
        ``t_k`` is applied over ``[t_{k+d}, t_{k+d+1})``.
    trajectory : Distribution
        A ``choice`` of trajectory names (default: the paper's, :data:`PAPER_TRAJECTORIES`).
    speed_scale : Distribution
        Factor [-] on the trajectory's speed, > 0: the same path in
        ``duration / speed_scale`` seconds.
    velocity_source : {'kalman', 'plant'}
        What velocity the controllers see (the same for every sample).
    duration_scale : float
        Share of each (speed-scaled) trajectory that is run, in (0, 1]; below 1
        only for quick checks (the CLI's ``--duration-scale`` overrides it).
    """

    link_mass_scale: Distribution = _default("uniform", low=0.8, high=1.2)
    payload_kg: Distribution = _default("uniform", low=0.0, high=MAX_PAYLOAD_KG)
    noise_variance_m2: Distribution = _default("choice", values=(0.0, 1.0e-9))
    delay_periods: Distribution = _default("integers", low=0, high=2)
    trajectory: Distribution = _default("choice", values=PAPER_TRAJECTORIES)
    speed_scale: Distribution = _default("uniform", low=0.5, high=1.5)
    velocity_source: str = "kalman"
    duration_scale: float = 1.0

    def __post_init__(self):
        for name, check in (
            ("link_mass_scale", lambda v: require_positive("robustness.link_mass_scale", v)),
            ("payload_kg", _payload_check),
            ("noise_variance_m2", lambda v: require_positive("robustness.noise_variance_m2", v, allow_zero=True)),
            ("delay_periods", lambda v: require_int("robustness.delay_periods", v, 0)),
            ("trajectory", _trajectory_check),
            ("speed_scale", lambda v: require_positive("robustness.speed_scale", v)),
        ):
            dist = getattr(self, name)
            if not isinstance(dist, Distribution):  # the YAML mapping (its errors name the key)
                dist = Distribution.from_mapping(dist, f"robustness.{name}")
                object.__setattr__(self, name, dist)
            expected_kind = {"delay_periods": ("integers", "choice"), "trajectory": ("choice",)}.get(name)
            if expected_kind and dist.distribution not in expected_kind:
                raise ConfigError(
                    f"robustness.{name}.distribution must be one of {list(expected_kind)}, got {dist.distribution!r}"
                )
            if name in ("link_mass_scale", "payload_kg", "noise_variance_m2", "speed_scale") \
                    and dist.distribution == "integers":
                raise ConfigError(f"robustness.{name}.distribution must be 'uniform' or 'choice', got 'integers'")
            _check_support(dist, check)
        if self.velocity_source not in VELOCITY_SOURCES:
            raise ConfigError(
                f"robustness.velocity_source must be one of {list(VELOCITY_SOURCES)}, got {self.velocity_source!r}"
            )
        scale = require_positive("robustness.duration_scale", self.duration_scale)
        if scale > 1.0:
            raise ConfigError(f"robustness.duration_scale must be in (0, 1], got {scale}")

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any] | None) -> "RobustnessSettings":
        """Build from the YAML section ``robustness:`` (missing keys: the defaults); unknown keys raise."""
        return mapping_to_dataclass(cls, mapping, "robustness")

    def distributions(self) -> dict[str, dict]:
        """Every drawn parameter's distribution in its YAML form."""
        return {name: getattr(self, name).to_mapping() for name in DRAW_ORDER}


def _payload_check(value) -> None:
    payload = require_positive("robustness.payload_kg", value, allow_zero=True)
    if payload > MAX_PAYLOAD_KG:
        raise ConfigError(f"robustness.payload_kg must lie in [0, {MAX_PAYLOAD_KG}] kg, got {payload}")


def _trajectory_check(value) -> None:
    known = trajectory_names()
    if value not in known:
        raise ConfigError(f"robustness.trajectory values must be among {list(known)}, got {value!r}")


#: The order in which a world's parameters are drawn (changing it changes every world).
DRAW_ORDER = ("trajectory", "speed_scale", "payload_kg", "noise_variance_m2", "delay_periods", "link_mass_scale")


@dataclass(frozen=True)
class World:
    """One perturbed world: everything a sample draws.

    Attributes
    ----------
    sample : int
        Sample index ``k`` (the world is a function of the seed and ``k``).
    trajectory : str
    speed_scale : float
        [-]
    payload_kg : float
        Real payload [kg].
    noise_variance_m2 : float
        Position-noise variance [m^2].
    delay_periods : int
        Loop delay [control periods].
    link_mass_scale : dict
        ``{mechanism field: factor}`` [-], one per link of :data:`LINK_MASS_FIELDS`.
    noise_seed : int
        Seed of the plant's noise generator.
    """

    sample: int
    trajectory: str
    speed_scale: float
    payload_kg: float
    noise_variance_m2: float
    delay_periods: int
    link_mass_scale: dict
    noise_seed: int

    def parameters(self) -> dict:
        """The drawn parameters as a JSON-able dict (every field but ``sample``, in field order)."""
        return {name: value for name, value in asdict(self).items() if name != "sample"}

    @property
    def mean_link_mass_scale(self) -> float:
        """Mean of the link-mass factors [-] (one number for plots)."""
        return float(np.mean(list(self.link_mass_scale.values())))


def draw_world(settings: RobustnessSettings, seed: int, sample: int) -> World:
    """Sample ``sample`` of the study with ``seed``: its own generator, draws in :data:`DRAW_ORDER`."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be an integer >= 0, got {seed!r}")
    if isinstance(sample, bool) or not isinstance(sample, (int, np.integer)) or sample < 0:
        raise ConfigError(f"sample must be an integer >= 0, got {sample!r}")
    rng = np.random.default_rng([int(seed), int(sample)])
    drawn = {name: getattr(settings, name).draw(rng) for name in DRAW_ORDER[:-1]}
    scale = settings.link_mass_scale
    link = {name: float(scale.draw(rng)) for name in LINK_MASS_FIELDS}
    return World(
        sample=int(sample),
        trajectory=str(drawn["trajectory"]),
        speed_scale=float(drawn["speed_scale"]),
        payload_kg=float(drawn["payload_kg"]),
        noise_variance_m2=float(drawn["noise_variance_m2"]),
        delay_periods=int(drawn["delay_periods"]),
        link_mass_scale=link,
        noise_seed=int(rng.integers(2**31)),
    )
