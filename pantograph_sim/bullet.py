"""The plant's PyBullet world: a physics client, the URDF tree loaded with its loops closed by
``createConstraint``, and the tree's joint positions at a slider configuration.

Why each PyBullet default is overridden: ``docs/real_plant.md`` ("PyBullet settings ...").
"""

from __future__ import annotations

import functools
import math
import os
import tempfile
from dataclasses import dataclass

import numpy as np
import pybullet

from pantograph_control.core.settings import GRAVITY_M_S2, Geometry
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.mechanism import MechanismSettings, PlantSettings, body_inertias
from pantograph_sim.urdf import JOINTS, SLIDER_JOINTS, generate_urdf

__all__ = ["Client", "World", "build_world", "joint_positions", "rotate", "wrap"]

#: The links of the two point-to-point closures, in the order :attr:`World.closure_links` reads them.
CLOSURE_LINKS = ("link_ACD", "link_BC", "link_DFE", "link_BF")


class Client:
    """One PyBullet physics server: ``client.f(...)`` calls ``pybullet.f(..., physicsClientId=id)``."""

    def __init__(self, mode: int):
        self.id = pybullet.connect(mode)
        if self.id < 0:
            raise RuntimeError("could not start a PyBullet physics server")

    def __getattr__(self, name: str):
        attribute = getattr(pybullet, name)
        if callable(attribute):
            attribute = functools.partial(attribute, physicsClientId=self.id)
            setattr(self, name, attribute)  # cache: __getattr__ runs once per name
        return attribute


@dataclass(frozen=True)
class World:
    """Handles into one loaded mechanism; ``closures``: (label, parent link, point on parent, child link,
    point on child [m], URDF link frames) of each point-to-point closure."""

    body: int
    joint_index: dict
    link_index: dict
    all_joints: list
    sliders: list
    closures: tuple
    constraints: dict
    closure_links: list
    platform: int


def build_world(p: Client, geometry: Geometry, mechanism: MechanismSettings, settings: PlantSettings,
                physics_dt_s: float, gui: bool) -> World:
    """Configure the solver of client ``p``, load the mechanism's tree and close its loops."""
    if gui:
        p.configureDebugVisualizer(pybullet.COV_ENABLE_Y_AXIS_UP, 1)
    p.setGravity(0.0, -GRAVITY_M_S2, 0.0)
    p.setPhysicsEngineParameter(
        fixedTimeStep=physics_dt_s, numSubSteps=0, numSolverIterations=settings.solver_iterations,
        numNonContactInnerIterations=settings.inner_iterations, erp=settings.erp,
        solverResidualThreshold=settings.solver_residual_threshold, deterministicOverlappingPairs=1)
    body, joint_index, link_index = _load_tree(p, geometry, mechanism)
    all_joints = [joint_index[name] for name in JOINTS]
    # Default velocity motors lock every joint (passive ones too): switch them off.
    p.setJointMotorControlArray(body, all_joints, pybullet.VELOCITY_CONTROL, forces=[0.0] * len(all_joints))
    # Default damping 0.04 bleeds energy; zero it everywhere (base included).
    for link in [-1, *all_joints]:
        p.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0)
    closures, constraints = _close_loops(p, body, link_index, geometry, mechanism, settings)
    return World(body=body, joint_index=joint_index, link_index=link_index, all_joints=all_joints,
                 sliders=[joint_index[name] for name in SLIDER_JOINTS], closures=closures,
                 constraints=constraints, closure_links=[link_index[name] for name in CLOSURE_LINKS],
                 platform=link_index["platform_E"])


def _load_tree(p: Client, geometry: Geometry, mechanism: MechanismSettings) -> tuple[int, dict, dict]:
    """Load the generated URDF (inertias from the file, fixed base); returns body, joint and link indices."""
    handle, path = tempfile.mkstemp(suffix=".urdf", prefix="pantograph_")
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as stream:
            stream.write(generate_urdf(geometry, mechanism))
        body = p.loadURDF(path, useFixedBase=True, flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
    finally:
        os.unlink(path)
    infos = [p.getJointInfo(body, j) for j in range(p.getNumJoints(body))]
    joint_index = {info[1].decode(): j for j, info in enumerate(infos)}
    # A link's index is its inbound joint's index; links are named after their child.
    link_index = {info[12].decode(): j for j, info in enumerate(infos)}
    missing = set(JOINTS) - set(joint_index)
    if missing:
        raise RuntimeError(f"generated URDF lacks joints {sorted(missing)}")
    return body, joint_index, link_index


def _close_loops(p: Client, body: int, link_index: dict, geometry: Geometry, mechanism: MechanismSettings,
                 settings: PlantSettings) -> tuple[tuple, dict]:
    """Point-to-point closures at C and F, gears for the orientation parallelograms (high maxForce and ERP)."""
    inertia = body_inertias(mechanism, geometry)
    a, b = geometry.a_m, geometry.b_m

    def com_frame(link_name, point_in_link):
        # createConstraint pivots are in the link's centre-of-mass frame.
        return tuple(np.subtract(point_in_link, inertia[link_name].com_m))

    closures = (
        ("C", "link_ACD", (a, 0.0, 0.0), "link_BC", (a, 0.0, 0.0)),
        ("F", "link_DFE", (a, 0.0, 0.0), "link_BF", (b, 0.0, 0.0)),
    )
    constraints = {}
    for label, parent, at_parent, child, at_child in closures:
        cid = p.createConstraint(body, link_index[parent], body, link_index[child], pybullet.JOINT_POINT2POINT,
                                 [0.0, 0.0, 0.0], com_frame(parent, at_parent), com_frame(child, at_child))
        p.changeConstraint(cid, maxForce=settings.constraint_max_force_N, erp=settings.erp)
        constraints[label] = cid
    # Orientation parallelograms as 1:1 transmissions: q_a + q_b = 0 for each pair.
    gears = (
        ("rocker_D", "rocker_D", "link_ACD"),  # in-plane parallelogram A -> D
        ("hinge_E", "hinge_E", "link_DFE"),  # in-plane parallelogram D -> E
        ("yaw_E", "platform_E", "yoke_A"),  # vertical-axis parallelograms A -> E
    )
    for label, link_a, link_b in gears:
        cid = p.createConstraint(body, link_index[link_a], body, link_index[link_b], pybullet.JOINT_GEAR,
                                 [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        p.changeConstraint(cid, gearRatio=1.0, maxForce=settings.constraint_max_force_N, erp=settings.erp)
        constraints[label] = cid
    return closures, constraints


def wrap(angle: float) -> float:
    """``angle`` wrapped to (-pi, pi] [rad]."""
    return math.atan2(math.sin(angle), math.cos(angle))


def joint_positions(kinematics: PantographKinematics, q) -> dict[str, float]:
    """Every tree joint's position [m or rad] at slider configuration ``q`` [m], in the URDF's frames.

    Yaws are ``phi`` (minus at E); bar pitches the in-plane directions of the bars; the rocker at D
    and the hinge at E undo the pitch of the bar they ride on.
    """
    points = kinematics.points(q)
    theta1, _theta2, phi = kinematics.angles(q)
    h = np.array([math.cos(phi), 0.0, -math.sin(phi)])

    def pitch(vector):
        return math.atan2(float(vector[1]), float(np.dot(vector, h)))

    pitch_de = pitch(points.E - points.D)
    return {"slider_x": float(q[0]), "yaw_B": phi, "pitch_BC": pitch(points.C - points.B),
            "pitch_BF": pitch(points.F - points.B), "slider_y": float(q[1]), "slider_z": float(q[2]), "yaw_A": phi,
            "pitch_A": theta1, "rocker_D": -theta1, "pitch_D": pitch_de, "pitch_E": -pitch_de, "yaw_E": -phi}


def rotate(quaternion, vector) -> tuple[float, float, float]:
    """Rotate ``vector`` by the unit quaternion (x, y, z, w) (plain floats: numpy is slow at size 3)."""
    x, y, z, w = quaternion
    vx, vy, vz = vector
    # t = 2 u x v; v' = v + w t + u x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx)
