"""Link masses and inertias of the real plant, and the paper's lumping rule.

The paper gives no link masses (and its 6.67 kg total disagrees with Table 1's
13.5 kg), so the real plant's bodies are chosen here, in the YAML section
``mechanism:``. They were chosen so that the paper's section-5 lumping rule,
implemented by :func:`lump_masses`, gives back Table 1 (to < 1e-4 kg):

* a pantograph bar (A-C-D, D-F-E, B-C, B-F) is split half onto each end point;
  a share landing on an intermediate point of a rigid bar is moved onto that
  bar's end points by the lever rule (C lies on A-D with ``AC = a``,
  ``CD = b``: C's share goes ``b/(a+b)`` to A and ``a/(a+b)`` to D; F lies on
  D-E with ``DF = a``, ``FE = b``: F's share goes ``b/(a+b)`` to D (the ratio
  FE to FD) and ``a/(a+b)`` to E);
* sliders, yokes, hinge bodies and the platform (the "links perpendicular to
  the pantograph plane") sit at their midpoint, which is the point they carry:
  the x slider and yoke B at B, the vertical slider at A1, the horizontal
  slider and yoke A at A, the rocker at D, the hinge and the platform at E.

The bodies themselves (frames, joints, closures) are described in
``docs/real_plant.md`` and built by :mod:`pantograph_sim.urdf`.

This module imports no rclpy and no messages.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Mapping

from pantograph_control.core.config import (
    ConfigError,
    Geometry,
    LumpedMasses,
    mapping_to_dataclass,
    require_int,
    require_positive,
    require_vector3,
)

__all__ = ["MechanismSettings", "PlantSettings", "BodyInertia", "lump_masses", "body_inertias", "BODY_NAMES"]

#: Every body of the URDF tree (the fixed world link excluded), in tree order.
BODY_NAMES = (
    "slider_B",
    "yoke_B",
    "link_BC",
    "link_BF",
    "slider_A1",
    "slider_A",
    "yoke_A",
    "link_ACD",
    "rocker_D",
    "link_DFE",
    "hinge_E",
    "platform_E",
)


@dataclass(frozen=True)
class MechanismSettings:
    """Masses [kg] and box dimensions [m] of every body of the real plant.

    Box sizes are ``(x, y, z)`` in the body's own frame: the sliders' frames
    are the world axes; the bars' local x runs along the bar, local y is the
    in-plane thickness, local z the thickness along the plane normal.

    Attributes
    ----------
    slider_x_kg, slider_y_kg, slider_z_kg : float
        The x slider (carries B), the vertical slider (A1) and the horizontal
        z slider carried by it (A) [kg].
    yoke_A_kg, yoke_B_kg : float
        The vertical-axis (phi) yokes at A and B [kg].
    link_ACD_kg, link_DFE_kg, link_BC_kg, link_BF_kg : float
        The pantograph bars [kg]; A-C-D and D-F-E include the in-plane
        orientation parallelograms' rods (they move with these bars).
    rocker_D_kg : float
        The crossbar at D shared by the orientation parallelograms [kg].
    hinge_E_kg, platform_E_kg : float
        The in-plane hinge body and the end-effector platform at E, payload
        excluded [kg].
    slider_x_size_m, slider_y_size_m, slider_z_size_m : (float, float, float)
        Slider boxes [m] (world axes), centred on B, A1 and A.
    bar_section_m : (float, float)
        Cross-section of every bar: (in-plane, normal-to-plane) thickness [m].
    joint_body_size_m : (float, float, float)
        Box of the yokes, rocker, hinge and platform [m], centred on their point.
    """

    slider_x_kg: float = 0.3683
    slider_y_kg: float = 1.232
    slider_z_kg: float = 0.42368
    yoke_A_kg: float = 0.1
    yoke_B_kg: float = 0.1
    link_ACD_kg: float = 4.0
    link_DFE_kg: float = 4.0
    link_BC_kg: float = 0.4
    link_BF_kg: float = 1.6
    rocker_D_kg: float = 0.56715
    hinge_E_kg: float = 0.1
    platform_E_kg: float = 0.64687
    slider_x_size_m: tuple = (0.1, 0.04, 0.08)
    slider_y_size_m: tuple = (0.08, 0.1, 0.08)
    slider_z_size_m: tuple = (0.06, 0.06, 0.1)
    bar_section_m: tuple = (0.04, 0.03)
    joint_body_size_m: tuple = (0.04, 0.04, 0.04)

    def __post_init__(self):
        for f in fields(self):
            name = f"mechanism.{f.name}"
            value = getattr(self, f.name)
            if f.name.endswith("_kg"):
                # Every body of a PyBullet multibody needs a positive mass.
                require_positive(name, value)
            elif f.name == "bar_section_m":
                if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
                    raise ConfigError(f"{name} must be 2 positive numbers (in-plane, normal) [m], got {value!r}")
                object.__setattr__(self, f.name, tuple(require_positive(f"{name}[{i}]", v) for i, v in enumerate(value)))
            else:
                object.__setattr__(self, f.name, require_vector3(name, value, positive=True))

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any] | None) -> "MechanismSettings":
        """Build from the YAML section ``mechanism:``; unknown keys raise ConfigError."""
        return mapping_to_dataclass(cls, mapping, "mechanism")

    def mass_of(self, body: str) -> float:
        """Mass [kg] of the named body (one of :data:`BODY_NAMES`)."""
        key = {
            "slider_B": "slider_x_kg",
            "slider_A1": "slider_y_kg",
            "slider_A": "slider_z_kg",
        }.get(body, f"{body}_kg")
        return float(getattr(self, key))

    @property
    def total_kg(self) -> float:
        """Mass of the whole mechanism, payload excluded [kg]."""
        return sum(self.mass_of(name) for name in BODY_NAMES)


def lump_masses(mechanism: MechanismSettings, geometry: Geometry) -> LumpedMasses:
    """Lump the link masses onto A, A1, B, D, E by the paper's section-5 rule.

    Parameters
    ----------
    mechanism : MechanismSettings
        Body masses [kg].
    geometry : Geometry
        Link lengths ``a``, ``b`` [m] (the lever ratios).

    Returns
    -------
    LumpedMasses
        The five point masses [kg]; their sum equals ``mechanism.total_kg``.
    """
    a, b = geometry.a_m, geometry.b_m
    near_a = b / (a + b)  # share of a point at distance a from the A (or D) end kept there
    near_far = a / (a + b)
    m = mechanism
    half_bc = 0.5 * m.link_BC_kg  # at B and at C
    half_bf = 0.5 * m.link_BF_kg  # at B and at F
    mass_A = m.slider_z_kg + m.yoke_A_kg + 0.5 * m.link_ACD_kg + half_bc * near_a
    mass_A1 = m.slider_y_kg
    mass_B = m.slider_x_kg + m.yoke_B_kg + half_bc + half_bf
    mass_D = 0.5 * m.link_ACD_kg + 0.5 * m.link_DFE_kg + half_bc * near_far + half_bf * near_a + m.rocker_D_kg
    mass_E = 0.5 * m.link_DFE_kg + half_bf * near_far + m.hinge_E_kg + m.platform_E_kg
    return LumpedMasses(A_kg=mass_A, A1_kg=mass_A1, B_kg=mass_B, D_kg=mass_D, E_kg=mass_E)


@dataclass(frozen=True)
class BodyInertia:
    """Mass properties of one body in its URDF link frame.

    Attributes
    ----------
    mass_kg : float
        Mass [kg].
    com_m : (float, float, float)
        Centre of mass in the link frame [m].
    inertia_kg_m2 : (float, float, float)
        Principal moments (ixx, iyy, izz) about the centre of mass, along the
        link-frame axes [kg m^2] (uniform solid boxes).
    size_m : (float, float, float)
        The box [m], centred on ``com_m`` (used for the visual geometry).
    """

    mass_kg: float
    com_m: tuple
    inertia_kg_m2: tuple
    size_m: tuple


def _box(mass: float, size, com=(0.0, 0.0, 0.0)) -> BodyInertia:
    lx, ly, lz = (float(s) for s in size)
    inertia = (
        mass * (ly * ly + lz * lz) / 12.0,
        mass * (lx * lx + lz * lz) / 12.0,
        mass * (lx * lx + ly * ly) / 12.0,
    )
    return BodyInertia(mass, tuple(float(c) for c in com), inertia, (lx, ly, lz))


def body_inertias(mechanism: MechanismSettings, geometry: Geometry) -> dict[str, BodyInertia]:
    """Mass properties of every body, keyed by :data:`BODY_NAMES`.

    Bars are uniform boxes from their joint at the frame origin along local +x
    (``A-C-D`` and ``D-F-E`` of length a+b, ``B-C`` of length a, ``B-F`` of
    length b), so the centre of mass is at mid-length; the other bodies are
    boxes centred on their frame origin.
    """
    a, b = geometry.a_m, geometry.b_m
    m = mechanism
    sy, sz = m.bar_section_m
    bars = {"link_ACD": a + b, "link_DFE": a + b, "link_BC": a, "link_BF": b}
    sizes = {
        "slider_B": m.slider_x_size_m,
        "slider_A1": m.slider_y_size_m,
        "slider_A": m.slider_z_size_m,
    }
    out = {}
    for name in BODY_NAMES:
        mass = m.mass_of(name)
        if name in bars:
            length = bars[name]
            out[name] = _box(mass, (length, sy, sz), com=(0.5 * length, 0.0, 0.0))
        else:
            out[name] = _box(mass, sizes.get(name, m.joint_body_size_m))
    return out


@dataclass(frozen=True)
class PlantSettings:
    """Solver and measurement settings of the PyBullet plant (YAML section ``plant:``).

    Attributes
    ----------
    solver_iterations : int
        PyBullet ``numSolverIterations`` (outer iterations) [-].
    inner_iterations : int
        PyBullet ``numNonContactInnerIterations`` [-].
    solver_residual_threshold : float
        PyBullet ``solverResidualThreshold``: the solver stops iterating below
        this residual. PyBullet's 1e-7 stops too early for this mechanism (a
        1 % impulse loss on force steps at 2 kHz, a 7e-5 m/s velocity limit
        cycle at 8 kHz with 4 kg); 1e-9 removes both.
    erp : float
        Error-reduction parameter of every loop-closure constraint, in (0, 1] [-].
    constraint_max_force_N : float
        ``maxForce`` of every closure constraint [N] (or [N m] for gears); far
        above any force the mechanism needs, so that it never saturates.
    max_closure_error_m : float
        A run whose loop-closure error exceeds this is declared diverged [m].
    noise_variance_m2 : float
        Variance of the Gaussian noise added to measured slider positions
        [m^2] (the paper uses 1e-9; 0 disables it).
    noise_seed : int
        Seed of the noise generator; it is re-seeded at every :meth:`Plant.reset`.
    brake_force_N : float
        Largest force [N] the holding brake (:meth:`Plant.engage_brake`) exerts on each
        slider. It must exceed the holding force against gravity with the full payload
        (about 530 N on the y slider over the workspace with 4 kg); the default also stops
        a slider moving at 1 m/s within a few millimetres.
    staggered_correction : bool
        Make the zero-order hold second order in the physics step: the first
        physics step of a period gets the mean of the previous and the new force,
        and reported velocities are extrapolated half a physics step to the
        control instant (PyBullet's semi-implicit Euler is a leapfrog whose
        velocities lag by half a step). Without it, errors move by ~O(dt):
        see ``docs/real_plant.md``.
    """

    solver_iterations: int = 50
    inner_iterations: int = 5
    solver_residual_threshold: float = 1.0e-9
    erp: float = 0.9
    constraint_max_force_N: float = 1.0e7
    max_closure_error_m: float = 1.0e-4
    noise_variance_m2: float = 0.0
    noise_seed: int = 0
    staggered_correction: bool = True
    brake_force_N: float = 2000.0

    def __post_init__(self):
        if not isinstance(self.staggered_correction, bool):
            raise ConfigError(f"plant.staggered_correction must be true or false, got {self.staggered_correction!r}")
        require_int("plant.solver_iterations", self.solver_iterations, 1)
        require_int("plant.inner_iterations", self.inner_iterations, 1)
        require_int("plant.noise_seed", self.noise_seed, 0)
        erp = require_positive("plant.erp", self.erp)
        if erp > 1.0:
            raise ConfigError(f"plant.erp must be in (0, 1], got {erp!r}")
        require_positive("plant.constraint_max_force_N", self.constraint_max_force_N)
        require_positive("plant.solver_residual_threshold", self.solver_residual_threshold)
        require_positive("plant.max_closure_error_m", self.max_closure_error_m)
        require_positive("plant.noise_variance_m2", self.noise_variance_m2, allow_zero=True)
        require_positive("plant.brake_force_N", self.brake_force_N)

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any] | None) -> "PlantSettings":
        """Build from the YAML section ``plant:``; unknown keys raise ConfigError."""
        return mapping_to_dataclass(cls, mapping, "plant")
