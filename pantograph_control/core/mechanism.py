"""Link masses and inertias of the real plant (YAML ``mechanism:``), and the paper's lumping rule.

The bodies are chosen so that the section-5 lumping rule, :func:`lump_masses`, gives back Table 1;
the rule, the masses and the boxes are in docs/real_plant.md, "Link masses and inertias".
"""

from __future__ import annotations

from dataclasses import dataclass

from pantograph_control.core.settings import Geometry, LumpedMasses
from pantograph_control.core.schema import Section, param

__all__ = ["MechanismSettings", "PlantSettings", "BodyInertia", "lump_masses", "body_inertias", "BODY_NAMES"]

#: Every body of the URDF tree (the fixed world link excluded), in tree order.
BODY_NAMES = ("slider_B", "yoke_B", "link_BC", "link_BF", "slider_A1", "slider_A", "yoke_A", "link_ACD",
              "rocker_D", "link_DFE", "hinge_E", "platform_E")


def _body_mass(default: float, body: str):
    return param(default, unit="kg", gt=0.0, le=1000.0, description=f"Real plant: mass of the {body}.")


def _body_size(default: tuple, what: str):
    return param(default, unit="m", gt=0.0, le=10.0, description=f"Real plant (inertias): {what}")


@dataclass(frozen=True)
class MechanismSettings(Section):
    """Masses [kg] and box dimensions [m] of every body of the real plant (``mechanism:``); boxes are
    ``(x, y, z)`` in the body's frame (sliders: world axes; bars: x along, y in-plane, z normal)."""

    key = "mechanism"  # every body of a PyBullet multibody needs a positive mass: the bounds say > 0

    slider_x_kg: float = _body_mass(0.3683, "x slider, carries B")
    slider_y_kg: float = _body_mass(1.232, "vertical slider, point A1")
    slider_z_kg: float = _body_mass(0.42368, "horizontal z slider carried by the vertical one, point A")
    yoke_A_kg: float = _body_mass(0.1, "vertical-axis (phi) yoke at A")
    yoke_B_kg: float = _body_mass(0.1, "vertical-axis (phi) yoke at B")
    link_ACD_kg: float = _body_mass(4.0, "bar A-C-D (length a + b), with the rods of the orientation parallelograms")
    link_DFE_kg: float = _body_mass(4.0, "bar D-F-E (length a + b), with the rods of the orientation parallelograms")
    link_BC_kg: float = _body_mass(0.4, "bar B-C (length a)")
    link_BF_kg: float = _body_mass(1.6, "bar B-F (length b)")
    rocker_D_kg: float = _body_mass(0.56715, "parallelogram crossbar at D")
    hinge_E_kg: float = _body_mass(0.1, "in-plane hinge body at E")
    platform_E_kg: float = _body_mass(0.64687, "end-effector platform, payload excluded")
    slider_x_size_m: tuple = _body_size((0.1, 0.04, 0.08), "box (x, y, z) of the x slider, centred on B.")
    slider_y_size_m: tuple = _body_size((0.08, 0.1, 0.08), "box (x, y, z) of the vertical slider, centred on A1.")
    slider_z_size_m: tuple = _body_size((0.06, 0.06, 0.1), "box (x, y, z) of the z slider, centred on A.")
    bar_section_m: tuple = _body_size((0.04, 0.03), "cross-section of every bar (in-plane, normal-to-plane).")
    joint_body_size_m: tuple = _body_size((0.04, 0.04, 0.04), "box (x, y, z) of the yokes, rocker, hinge, platform.")

    def mass_of(self, body: str) -> float:
        """Mass [kg] of the named body (one of :data:`BODY_NAMES`)."""
        key = {"slider_B": "slider_x_kg", "slider_A1": "slider_y_kg", "slider_A": "slider_z_kg"}.get(body, f"{body}_kg")
        return float(getattr(self, key))

    @property
    def total_kg(self) -> float:
        """Mass of the whole mechanism, payload excluded [kg]."""
        return sum(self.mass_of(name) for name in BODY_NAMES)


def lump_masses(mechanism: MechanismSettings, geometry: Geometry) -> LumpedMasses:
    """The body masses [kg] lumped onto A, A1, B, D, E by the paper's section-5 rule (levers from ``a``, ``b``);
    they sum to ``mechanism.total_kg``."""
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
    """Mass properties of one body in its URDF link frame: a uniform solid box ``size_m`` [m] centred
    on ``com_m`` [m], principal moments ``inertia_kg_m2`` (ixx, iyy, izz) about it [kg m^2]."""

    mass_kg: float
    com_m: tuple
    inertia_kg_m2: tuple
    size_m: tuple


def _box(mass: float, size, com=(0.0, 0.0, 0.0)) -> BodyInertia:
    lx, ly, lz = (float(s) for s in size)
    inertia = (mass * (ly * ly + lz * lz) / 12.0, mass * (lx * lx + lz * lz) / 12.0, mass * (lx * lx + ly * ly) / 12.0)
    return BodyInertia(mass, tuple(float(c) for c in com), inertia, (lx, ly, lz))


def body_inertias(mechanism: MechanismSettings, geometry: Geometry) -> dict[str, BodyInertia]:
    """Mass properties of every body, keyed by :data:`BODY_NAMES`: bars run from their joint at the frame
    origin along local +x (centre of mass at mid-length), the other bodies are boxes centred on the origin."""
    a, b = geometry.a_m, geometry.b_m
    m = mechanism
    bars = {"link_ACD": a + b, "link_DFE": a + b, "link_BC": a, "link_BF": b}
    sizes = {"slider_B": m.slider_x_size_m, "slider_A1": m.slider_y_size_m, "slider_A": m.slider_z_size_m}
    out = {}
    for name in BODY_NAMES:
        if name in bars:
            out[name] = _box(m.mass_of(name), (bars[name], *m.bar_section_m), com=(0.5 * bars[name], 0.0, 0.0))
        else:
            out[name] = _box(m.mass_of(name), sizes.get(name, m.joint_body_size_m))
    return out


@dataclass(frozen=True)
class PlantSettings(Section):
    """Solver and measurement settings of the PyBullet plant (``plant:``; why each value: docs/real_plant.md)."""

    key = "plant"

    solver_iterations: int = param(
        50, unit="-", ge=1, le=10000, description="PyBullet numSolverIterations (outer solver iterations).")
    inner_iterations: int = param(5, unit="-", ge=1, le=10000, description="PyBullet numNonContactInnerIterations.")
    solver_residual_threshold: float = param(
        1.0e-9, unit="-", gt=0.0, le=1.0,
        description="PyBullet solverResidualThreshold; its default 1e-7 stops too early (docs/real_plant.md).")
    erp: float = param(
        0.9, unit="-", gt=0.0, le=1.0, description="Error-reduction parameter of the loop-closure constraints.")
    constraint_max_force_N: float = param(
        1.0e7, unit="N", gt=0.0, le=1.0e12,
        description="maxForce of every closure constraint (N m for gears), far above any force the mechanism needs.")
    max_closure_error_m: float = param(
        1.0e-4, unit="m", gt=0.0, le=1.0, description="A loop-closure gap above this declares the run diverged.")
    noise_variance_m2: float = param(
        0.0, unit="m^2", ge=0.0, le=1.0,
        description="Variance of the Gaussian noise on the measured slider positions (0: none; the paper: 1e-9).")
    noise_seed: int = param(
        0, unit="-", ge=0, le=2**31 - 1, description="Seed of the measurement noise, re-seeded at every reset.")
    staggered_correction: bool = param(
        True, description="Second-order force hold and velocity timing of the physics step (docs/real_plant.md).")
    brake_force_N: float = param(
        2000.0, unit="N", gt=0.0, le=1.0e6,
        description="Largest force of the holding brake on each slider (above the 4 kg holding force, about 530 N).")
