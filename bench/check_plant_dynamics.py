"""Independent check of the PyBullet plant's dynamics (docs/real_plant.md; test/test_plant.py uses it).

A rigid-body model sharing no code with PyBullet or the URDF generator: each body's centre of mass and
orientation from ``PantographKinematics.points`` / ``angles``, Jacobians by central finite differences in
slider space, inertias from the YAML box sizes:

    M(q) = sum_i m_i Jv_i^T Jv_i + Jw_i^T I_i,world Jw_i,     g(q) = sum_i m_i 9.81 dy_i/dq,

so that ``qdd = M^-1 (f - g)`` at rest. PyBullet's acceleration is measured from rest (held by g a few
physics steps to warm-start the solver, then f for ``steps`` steps). Printed: the relative disagreement
per configuration and payload.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # test/test_plant.py loads this file on its own
from _common import bench_parser, bench_settings, write_result  # noqa: E402
from pantograph_control.core.settings import Geometry, Rates  # noqa: E402
from pantograph_control.core.kinematics import PantographKinematics  # noqa: E402

G = 9.81


def _box_inertia(mass, lx, ly, lz):
    return np.diag([mass * (ly**2 + lz**2), mass * (lx**2 + lz**2), mass * (lx**2 + ly**2)]) / 12.0


def _yaw(phi):
    c, s = math.cos(phi), math.sin(phi)
    # Rotation about the vertical y by phi: x -> (cos phi, 0, -sin phi) = h.
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _bar_frame(start, end, phi):
    ex = (end - start) / np.linalg.norm(end - start)
    ez = np.array([math.sin(phi), 0.0, math.cos(phi)])  # plane normal h x y
    ey = np.cross(ez, ex)
    return np.column_stack([ex, ey, ez])


#: Body: (mass field of ``mechanism:``, its box size: a field, or "joint" / a bar over "a", "b" or "a+b").
BODIES = {
    "slider_B": ("slider_x_kg", "slider_x_size_m"), "slider_A1": ("slider_y_kg", "slider_y_size_m"),
    "slider_A": ("slider_z_kg", "slider_z_size_m"), "yoke_A": ("yoke_A_kg", "joint"),
    "yoke_B": ("yoke_B_kg", "joint"), "rocker_D": ("rocker_D_kg", "joint"), "hinge_E": ("hinge_E_kg", "joint"),
    "platform_E": ("platform_E_kg", "joint"), "link_ACD": ("link_ACD_kg", "a+b"),
    "link_DFE": ("link_DFE_kg", "a+b"), "link_BC": ("link_BC_kg", "a"), "link_BF": ("link_BF_kg", "b"),
}


class IndependentModel:
    """Rigid-body slider-space dynamics of the mechanism at rest (no PyBullet): ``geometry``, the masses [kg]
    and box sizes [m] of ``mechanism`` (MechanismSettings) and a point mass ``payload_kg`` at E [kg]."""

    def __init__(self, geometry: Geometry, mechanism, payload_kg: float = 0.0):
        self.kin = PantographKinematics(geometry)
        bars = {"a": geometry.a_m, "b": geometry.b_m, "a+b": geometry.a_m + geometry.b_m}
        self.mass, self.inertia = {}, {}
        for body, (mass, size) in BODIES.items():
            m = getattr(mechanism, mass)
            if size == "joint":
                box = mechanism.joint_body_size_m
            elif size in bars:
                box = (bars[size], *mechanism.bar_section_m)
            else:
                box = getattr(mechanism, size)
            self.inertia[body] = _box_inertia(m, *box)
            self.mass[body] = m + (payload_kg if body == "platform_E" else 0.0)

    def poses(self, q) -> dict:
        """{body: (centre of mass [m], rotation matrix)} at slider configuration q."""
        P, phi = self.kin.points(q), self.kin.angles(q)[2]
        yaw, eye = _yaw(phi), np.eye(3)
        bars = {"link_ACD": (P.A, P.D), "link_DFE": (P.D, P.E), "link_BC": (P.B, P.C), "link_BF": (P.B, P.F)}
        return {"slider_B": (P.B, eye), "slider_A1": (P.A1, eye), "slider_A": (P.A, eye),
                "yoke_B": (P.B, yaw), "yoke_A": (P.A, yaw), "rocker_D": (P.D, yaw), "hinge_E": (P.E, yaw),
                "platform_E": (P.E, eye),
                **{name: (0.5 * (a + b), _bar_frame(a, b, phi)) for name, (a, b) in bars.items()}}

    def potential_energy(self, q) -> float:
        """Gravitational potential energy [J] (zero at y = 0)."""
        return sum(self.mass[name] * G * com[1] for name, (com, _R) in self.poses(q).items())

    def kinetic_energy(self, q, qd) -> float:
        """Kinetic energy [J] at slider velocity qd [m/s]: qd^T M(q) qd / 2."""
        qd = np.asarray(qd, dtype=float)
        return 0.5 * float(qd @ self.mass_matrix_and_gravity(q)[0] @ qd)

    def mass_matrix_and_gravity(self, q, h: float = 1e-6):
        """(M(q) [kg], g(q) [N]): slider-space inertia and the force holding the plant at rest."""
        q = np.asarray(q, dtype=float)
        base = self.poses(q)
        plus = [self.poses(q + h * e) for e in np.eye(3)]
        minus = [self.poses(q - h * e) for e in np.eye(3)]
        M, g = np.zeros((3, 3)), np.zeros(3)
        for name, (_com, R) in base.items():
            m = self.mass[name]
            Jv = np.column_stack([(plus[k][name][0] - minus[k][name][0]) / (2 * h) for k in range(3)])
            Jw = np.zeros((3, 3))
            for k in range(3):
                dR = (plus[k][name][1] - minus[k][name][1]) / (2 * h)
                W = dR @ R.T  # skew(omega per unit slider velocity)
                Jw[:, k] = (W[2, 1], W[0, 2], W[1, 0])
            Iw = R @ self.inertia[name] @ R.T
            M += m * Jv.T @ Jv + Jw.T @ Iw @ Jw
            g += m * G * Jv[1]
        return M, g


def _raw_velocity(plant) -> np.ndarray:
    """PyBullet's own slider velocities (the plant's true_state() is only updated by Plant.step)."""
    return np.array([state[1] for state in plant._p.getJointStates(plant.body, plant._sliders)])


def _push(plant, f, steps: int) -> None:
    import pybullet

    for _ in range(steps):
        # Forces are cleared after every physics step: re-apply each time.
        plant._p.setJointMotorControlArray(plant.body, plant._sliders, pybullet.TORQUE_CONTROL,
                                           forces=list(map(float, f)))
        plant._p.stepSimulation()


def pybullet_acceleration(plant, q, f, f_hold, steps: int = 8, warmup: int = 20) -> np.ndarray:
    """Slider acceleration [m/s^2] PyBullet gives at rest at q under force f: ``qdd = (qd_end - qd_start) / (steps
    dt)`` over ``steps`` physics steps, after ``warmup`` steps held by ``f_hold`` (the solver warm-starts from the
    previous step's impulses; right after a reset it has none)."""
    plant.reset(q)
    _push(plant, f_hold, warmup)
    start = _raw_velocity(plant)
    _push(plant, f, steps)
    return (_raw_velocity(plant) - start) / (steps * plant.physics_dt_s)


def drift_under_gravity(plant, q, g, steps: int = 80) -> np.ndarray:
    """Mean slider acceleration [m/s^2] over ``steps`` physics steps from rest under the holding force g."""
    plant.reset(q)
    _push(plant, g, steps)
    return _raw_velocity(plant) / (steps * plant.physics_dt_s)


def compare(configurations, payloads=(0.0, 4.0), accel=(1.0, 2.0, -1.5), physics_hz=2000.0, steps=8):
    """Rows of (q, payload, qdd_expected, qdd_pybullet, relative error) for f = g + M a."""
    from pantograph_sim.plant import Plant

    settings = bench_settings()
    geometry, mechanism = settings.geometry, settings.mechanism
    rows = []
    with Plant(geometry=geometry, mechanism=mechanism, rates=Rates(1000.0, physics_hz)) as plant:
        for payload in payloads:
            plant.set_payload(payload)
            model = IndependentModel(geometry, mechanism, payload)
            for q in configurations:
                M, g = model.mass_matrix_and_gravity(q)
                a = np.asarray(accel, dtype=float)
                f = g + M @ a
                measured = pybullet_acceleration(plant, q, f, g, steps)
                still = drift_under_gravity(plant, q, g)  # holding force: qdd should be ~0
                rows.append({"q_m": list(map(float, q)), "payload_kg": payload, "M_kg": M.tolist(), "g_N": g.tolist(),
                             "f_N": f.tolist(), "qdd_expected_m_s2": a.tolist(),
                             "qdd_pybullet_m_s2": measured.tolist(),
                             "relative_error": float(np.linalg.norm(measured - a) / np.linalg.norm(a)),
                             "qdd_under_g_m_s2": still.tolist()})
    return rows


CONFIGURATIONS = ((0.1487, 0.0031, 0.0), (0.12, -0.04, 0.05), (0.09, 0.06, -0.08), (0.05, -0.1, 0.1))


def main(argv=None) -> int:
    args = bench_parser(__doc__, "plant_dynamics_check.json").parse_args(argv)
    rows = compare(CONFIGURATIONS)
    print(f"{'q [m]':>26} {'payload':>7} {'qdd expected':>22} {'qdd PyBullet':>26} {'rel err':>8} "
          f"{'|qdd| under g':>13}")
    for r in rows:
        q = ", ".join(f"{v:.4f}" for v in r["q_m"])
        e = ", ".join(f"{v:.3f}" for v in r["qdd_expected_m_s2"])
        m = ", ".join(f"{v:.4f}" for v in r["qdd_pybullet_m_s2"])
        print(f"{q:>26} {r['payload_kg']:7.1f} {e:>22} {m:>26} {r['relative_error']:8.2e} "
              f"{np.linalg.norm(r['qdd_under_g_m_s2']):13.2e}")
    write_result(args.out, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
