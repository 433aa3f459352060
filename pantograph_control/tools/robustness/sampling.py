"""The perturbed worlds of the robustness study: distributions, their YAML section, the draws. Sample ``k`` of
seed ``S`` draws from ``numpy.random.default_rng([S, k])``: its world depends on ``(S, k)`` only, so ``--resume``
and ``--only`` rerun the same worlds on any backend. No PyBullet, no rclpy."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any, Mapping

import numpy as np

from pantograph_control.core.schema import ConfigError, Section, require_finite, require_int, require_positive
from pantograph_control.core.settings import MAX_PAYLOAD_KG
from pantograph_control.core.mechanism import MechanismSettings

__all__ = ["PAPER_TRAJECTORIES", "LINK_MASS_FIELDS", "controller_names", "Distribution",
           "RobustnessSettings", "World", "draw_world"]

#: The paper's trajectories (section 7): what a sample chooses from by default.
PAPER_TRAJECTORIES = ("quintic", "sine_2", "sine_6", "sine_20", "pick_and_place")


def controller_names() -> tuple[str, ...]:
    """Every registered controller, in the registry's order."""
    from pantograph_control.core.controllers import CONTROLLERS

    return tuple(CONTROLLERS)


#: Distribution kinds of the ``robustness:`` section.
DISTRIBUTIONS = ("uniform", "integers", "choice")

#: ``kalman``: the controller sees the velocity estimated from the measured positions by the
#: core's model-based observer; ``plant``: the plant's own (exact) velocity.
VELOCITY_SOURCES = ("kalman", "plant")

#: The real plant's link masses, each scaled by its own draw (fields of MechanismSettings).
LINK_MASS_FIELDS = tuple(f.name for f in fields(MechanismSettings) if f.name.endswith("_kg"))


@dataclass(frozen=True)
class Distribution:
    """One drawn parameter's distribution: ``uniform``, a float in ``[low, high)``; ``integers``, an integer
    in ``[low, high]``; ``choice``, one of ``values``. ``key`` names the YAML key in error messages."""

    distribution: str
    low: Any = None
    high: Any = None
    values: tuple = ()
    key: str = field(default="robustness", repr=False, compare=False)

    def __post_init__(self):
        name, kind = self.key, self.distribution
        if kind not in DISTRIBUTIONS:
            raise ConfigError(f"{name}.distribution must be one of {list(DISTRIBUTIONS)}, got {kind!r}")
        if kind == "choice":
            if self.low is not None or self.high is not None:
                raise ConfigError(f"{name}: a 'choice' takes 'values', not 'low'/'high'")
            if isinstance(self.values, (str, bytes)) or not hasattr(self.values, "__len__") or not self.values:
                raise ConfigError(f"{name}.values must be a non-empty list, got {self.values!r}")
            object.__setattr__(self, "values", tuple(self.values))
            return
        if self.values:
            raise ConfigError(f"{name}: a '{kind}' distribution takes 'low' and 'high', not 'values'")
        if self.low is None or self.high is None:
            raise ConfigError(f"{name}: a '{kind}' distribution needs both 'low' and 'high'")
        if kind == "integers":
            low = require_int(f"{name}.low", self.low, -(2**31))
            high = require_int(f"{name}.high", self.high, low)
        else:
            low, high = require_finite(f"{name}.low", self.low), require_finite(f"{name}.high", self.high)
            if high < low:
                raise ConfigError(f"{name}.high must be >= low = {low}, got {high}")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any] | None, key: str) -> "Distribution":
        """Build from a YAML mapping ``{distribution: ..., low/high or values}``; unknown keys raise."""
        if not isinstance(mapping, Mapping):
            raise ConfigError(f"{key} must be a mapping like {{distribution: uniform, low: 0.0, high: 1.0}}, "
                              f"got {mapping!r}")
        if "distribution" not in mapping:
            raise ConfigError(f"{key} needs a 'distribution' (one of {list(DISTRIBUTIONS)})")
        unknown = sorted(set(mapping) - {"distribution", "low", "high", "values"})
        if unknown:
            raise ConfigError(f"unknown key(s) {unknown} in '{key}'; expected distribution and low/high or values")
        return cls(**mapping, key=key)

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


def _default(distribution: str, **kwargs):
    return field(default_factory=lambda: Distribution(distribution, **kwargs))


@dataclass(frozen=True)
class RobustnessSettings(Section):
    """The YAML section ``robustness:``: what a perturbed world draws, and how long it runs.

    ``link_mass_scale`` [-] scales each link mass of the real plant (one draw per link; the model keeps its
    masses); ``payload_kg``, the real payload in ``[0, MAX_PAYLOAD_KG]``; ``noise_variance_m2`` [m^2];
    ``delay_periods`` ``d`` >= 0 (the force of ``t_k`` over ``[t_{k+d}, t_{k+d+1})``); ``speed_scale`` [-] runs
    the path in ``duration / speed_scale``; ``velocity_source``, what the controllers see; ``duration_scale``
    in (0, 1], the share of each path run.
    """

    key = "robustness"

    link_mass_scale: Distribution = _default("uniform", low=0.8, high=1.2)
    payload_kg: Distribution = _default("uniform", low=0.0, high=MAX_PAYLOAD_KG)
    noise_variance_m2: Distribution = _default("choice", values=(0.0, 1.0e-9))
    delay_periods: Distribution = _default("integers", low=0, high=2)
    trajectory: Distribution = _default("choice", values=PAPER_TRAJECTORIES)
    speed_scale: Distribution = _default("uniform", low=0.5, high=1.5)
    velocity_source: str = "kalman"
    duration_scale: float = 1.0

    def __post_init__(self):
        super().__post_init__()
        for name, (kinds, check) in _DRAWN.items():
            if not isinstance(dist := getattr(self, name), Distribution):  # the YAML mapping (errors name the key)
                object.__setattr__(self, name, dist := Distribution.from_mapping(dist, f"robustness.{name}"))
            if dist.distribution not in kinds:
                raise ConfigError(f"robustness.{name}.distribution must be one of {list(kinds)}, "
                                  f"got {dist.distribution!r}")
            for value in dist.values if dist.distribution == "choice" else (dist.low, dist.high):
                check(value)
        if self.velocity_source not in VELOCITY_SOURCES:
            raise ConfigError(f"robustness.velocity_source must be one of {list(VELOCITY_SOURCES)}, "
                              f"got {self.velocity_source!r}")
        scale = require_positive("robustness.duration_scale", self.duration_scale)
        if scale > 1.0:
            raise ConfigError(f"robustness.duration_scale must be in (0, 1], got {scale}")

    def distributions(self) -> dict[str, dict]:
        """Every drawn parameter's distribution in its YAML form."""
        return {name: getattr(self, name).to_mapping() for name in DRAW_ORDER}


def _payload_check(value) -> None:
    if require_positive("robustness.payload_kg", value, allow_zero=True) > MAX_PAYLOAD_KG:
        raise ConfigError(f"robustness.payload_kg must lie in [0, {MAX_PAYLOAD_KG}] kg, got {value}")


def _trajectory_check(value) -> None:
    from pantograph_control.core.trajectories import TRAJECTORIES

    if value not in TRAJECTORIES:
        raise ConfigError(f"robustness.trajectory values must be among {list(TRAJECTORIES)}, got {value!r}")


_FLOATS = ("uniform", "choice")
#: Each drawn parameter's allowed distributions and the check of each value of its support.
_DRAWN = {
    "link_mass_scale": (_FLOATS, lambda v: require_positive("robustness.link_mass_scale", v)),
    "payload_kg": (_FLOATS, _payload_check),
    "noise_variance_m2": (_FLOATS, lambda v: require_positive("robustness.noise_variance_m2", v, allow_zero=True)),
    "delay_periods": (("integers", "choice"), lambda v: require_int("robustness.delay_periods", v, 0)),
    "trajectory": (("choice",), _trajectory_check),
    "speed_scale": (_FLOATS, lambda v: require_positive("robustness.speed_scale", v)),
}

#: The order in which a world's parameters are drawn (changing it changes every world).
DRAW_ORDER = ("trajectory", "speed_scale", "payload_kg", "noise_variance_m2", "delay_periods", "link_mass_scale")


@dataclass(frozen=True)
class World:
    """Sample ``k``'s draws (units as in :class:`RobustnessSettings`); ``link_mass_scale``: ``{mechanism field:
    factor}``; ``noise_seed`` seeds the plant's noise."""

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


def draw_world(settings: RobustnessSettings, seed: int, sample: int) -> World:
    """Sample ``sample`` of the study with ``seed``: its own generator, draws in :data:`DRAW_ORDER`."""
    for name, value in (("seed", seed), ("sample", sample)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise ConfigError(f"{name} must be an integer >= 0, got {value!r}")
    rng = np.random.default_rng([int(seed), int(sample)])
    drawn = {name: getattr(settings, name).draw(rng) for name in DRAW_ORDER[:-1]}
    link = {name: float(settings.link_mass_scale.draw(rng)) for name in LINK_MASS_FIELDS}
    return World(int(sample), str(drawn["trajectory"]), float(drawn["speed_scale"]), float(drawn["payload_kg"]),
                 float(drawn["noise_variance_m2"]), int(drawn["delay_periods"]), link, int(rng.integers(2**31)))
