"""Kinematics of the 3D translational pantograph (paper section 3).

Frames and symbols follow the paper and ``docs/nominal_plant.md``:

* actuated joints ``p = (xa, ya, za)`` [m]: slider B at ``(xa, 0, 0)``, the
  vertical slider point ``A1 = (0, ya, 0)`` and the horizontal slider point
  ``A = (0, ya, za)``;
* end-effector ``E = (qx, qy, qz)`` [m];
* redundant angles ``(theta1, theta2, phi)`` [rad]: ``phi`` turns the
  pantograph plane about the vertical y axis (eq. 11), ``theta1`` is the
  direction of A->D and ``theta2`` the direction of E->D inside that plane,
  measured from the in-plane horizontal ``h = (cos phi, 0, -sin phi)``.

Assembly mode: the elbow C (and with it D) stands *above* the line AB, i.e.
``n`` below is the in-plane normal of AB with a positive y component. With
``xa > 0`` this is the mode whose gravity forces give the paper's Table 2 (see
``test/test_kinematics.py::test_table2_forces_fit_the_chosen_mode``). The mode
can never change inside the workspace, because the two modes meet only on the
stretched singularity ``|AB| = 2a`` that the workspace check keeps away from.

Geometry (eq. 9-10): ``E = (1 + b/a) B - (b/a) A``, so
``qx = (1 + b/a) xa``, ``qy = -(b/a) ya``, ``qz = -(b/a) za``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pantograph_control.core.settings import Geometry

__all__ = [
    "WorkspaceError",
    "MechanismPoints",
    "PantographKinematics",
]

SLIDER_JOINTS = ("slider_x", "slider_y", "slider_z")  # joint names of the sliders p = (xa, ya, za), in this order


class WorkspaceError(ValueError):
    """A configuration lies outside the workspace (or is not finite).

    The message names the limit that was crossed and by how much.
    """


@dataclass(frozen=True)
class MechanismPoints:
    """Positions [m] of the mechanism's named points in the world frame.

    ``A``, ``A1``, ``B`` are slider points; ``C`` the elbow on link A-C-D; ``D``
    the apex; ``F`` the knee on link D-F-E; ``E`` the end-effector. Each field
    is a numpy array of shape (3,).
    """

    A: np.ndarray
    A1: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    E: np.ndarray
    F: np.ndarray


def _as_vector3(value, name: str) -> np.ndarray:
    vector = np.asarray(value, dtype=float)
    if vector.shape != (3,):
        raise ValueError(f"{name} must be a 3-vector [m], got shape {vector.shape}")
    if not np.isfinite(vector).all():
        raise WorkspaceError(f"{name} must be finite, got {vector.tolist()}")
    return vector


class PantographKinematics:
    """Forward, inverse and redundant-angle kinematics with a workspace check.

    Parameters
    ----------
    geometry : Geometry
        Link lengths ``a``, ``b`` [m] and workspace margins.
    """

    def __init__(self, geometry: Geometry):
        self.geometry = geometry
        a, b = geometry.a_m, geometry.b_m
        self.a = a
        self.b = b
        #: Magnification factors of eq. (9)-(10): E = gains * p.
        self.magnification = np.array([1.0 + b / a, -b / a, -b / a])

    # ------------------------------------------------------------------ checks
    def workspace_violation(self, p) -> str | None:
        """Return why ``p`` is outside the workspace, or None if it is inside.

        The two limits are the stretched singularity ``|AB| -> 2a`` (kept to
        ``|AB| <= max_reach_ratio * 2a``), the undefined plane angle at
        ``xa = za = 0`` (kept to ``sqrt(xa^2 + za^2) >= min_plane_radius_m``)
        and ``xa > 0`` (the side of the assembly mode).
        """
        xa, ya, za = map(float, p)  # called several times per tick: no generator, no temporaries
        if not (math.isfinite(xa) and math.isfinite(ya) and math.isfinite(za)):
            return f"slider position is not finite: {(xa, ya, za)}"
        g = self.geometry
        reach = math.sqrt(xa * xa + ya * ya + za * za)
        reach_limit = g.max_reach_ratio * 2.0 * g.a_m
        if reach > reach_limit:
            return (
                f"|AB| = {reach:.6f} m exceeds the stretched-singularity limit "
                f"{reach_limit:.6f} m ({g.max_reach_ratio:g} x 2a)"
            )
        if xa <= 0.0:
            return f"xa = {xa:.6f} m must be > 0 (assembly mode with B in front of A)"
        plane_radius = math.sqrt(xa * xa + za * za)
        if plane_radius < g.min_plane_radius_m:
            return (
                f"sqrt(xa^2 + za^2) = {plane_radius:.6f} m is below the plane-angle "
                f"singularity margin {g.min_plane_radius_m:.6f} m"
            )
        return None

    def first_violation(self, points) -> tuple[int, str] | None:
        """``(index, reason)`` of the first of the (n, 3) slider positions [m] outside the workspace, or None.

        One vectorised pass with :meth:`workspace_violation`'s limits and operation order; it words the reason.
        """
        q = np.asarray(points, dtype=float).reshape(-1, 3)
        inside = self.inside_many(q)
        if np.all(inside):
            return None
        k = int(np.argmin(inside))
        return k, self.workspace_violation(q[k]) or "outside the workspace"

    def inside_many(self, points) -> np.ndarray:
        """Per point of an (n, 3) array [m]: inside the workspace (bool, shape (n,)).

        The screen of :meth:`first_violation`: row by row, so a point's answer does not
        depend on the other points it is screened with.
        """
        q = np.asarray(points, dtype=float).reshape(-1, 3)
        xa, ya, za = q[:, 0], q[:, 1], q[:, 2]
        g = self.geometry
        with np.errstate(invalid="ignore"):
            inside = np.all(np.isfinite(q), axis=1)
            inside &= np.sqrt(xa * xa + ya * ya + za * za) <= g.max_reach_ratio * 2.0 * g.a_m
            inside &= xa > 0.0
            inside &= np.sqrt(xa * xa + za * za) >= g.min_plane_radius_m
        return inside

    def check_workspace(self, p, name: str = "slider position") -> np.ndarray:
        """Return ``p`` as an array, or raise :class:`WorkspaceError` naming the limit."""
        p = _as_vector3(p, name)
        reason = self.workspace_violation(p)
        if reason is not None:
            raise WorkspaceError(f"{name} {p.tolist()} is outside the workspace: {reason}")
        return p

    def in_workspace(self, p) -> bool:
        """True if ``p`` satisfies every workspace limit."""
        return self.workspace_violation(p) is None

    # -------------------------------------------------------------- kinematics
    def forward(self, p) -> np.ndarray:
        """End-effector position E [m] from slider positions p [m] (eq. 9-10)."""
        p = self.check_workspace(p)
        return self.magnification * p

    def inverse(self, E) -> np.ndarray:
        """Slider positions p [m] from the end-effector position E [m]."""
        E = _as_vector3(E, "end-effector position")
        p = E / self.magnification
        self.check_workspace(p, name=f"slider position for E = {E.tolist()}")
        return p

    @property
    def jacobian(self) -> np.ndarray:
        """Constant Jacobian dE/dp (3x3, diagonal) of the decoupled kinematics."""
        return np.diag(self.magnification)

    def velocity_forward(self, pd) -> np.ndarray:
        """End-effector velocity [m/s] from slider velocities [m/s]."""
        return self.magnification * np.asarray(pd, dtype=float)

    def velocity_inverse(self, Ed) -> np.ndarray:
        """Slider velocities [m/s] from end-effector velocities [m/s]."""
        return np.asarray(Ed, dtype=float) / self.magnification

    # --------------------------------------------------------- redundant angles
    def _plane_frame(self, p):
        """``|AB|``, the plane radius ``sqrt(xa^2 + za^2)`` and the elbow's height above AB [m]."""
        xa, ya, za = p
        a = self.a
        reach = math.sqrt(xa * xa + ya * ya + za * za)
        plane_radius = math.sqrt(xa * xa + za * za)
        elbow_height = math.sqrt(a * a - 0.25 * reach * reach)
        return reach, plane_radius, elbow_height

    def angles(self, p) -> tuple[float, float, float]:
        """Redundant angles ``(theta1, theta2, phi)`` [rad] (eq. 11-12).

        ``u1 = (cos theta1, sin theta1)`` is the in-plane direction A->D and
        ``u2 = (cos theta2, sin theta2)`` the direction E->D, both in the
        in-plane frame (h, y). They satisfy ``a (u1 - u2) = (r, -ya)`` with
        ``r = sqrt(xa^2 + za^2)``; the chosen mode puts the elbow above AB.
        """
        p = self.check_workspace(p)
        xa, ya, za = p
        reach, r, w = self._plane_frame(p)
        a = self.a
        # u1 = d/(2a) + (w/a) n, with d = (r, -ya) and n = (ya, r)/|d| (points up).
        u1h = r / (2 * a) + (w / a) * ya / reach
        u1y = -ya / (2 * a) + (w / a) * r / reach
        u2h = u1h - r / a
        u2y = u1y + ya / a
        theta1 = math.atan2(u1y, u1h)
        theta2 = math.atan2(u2y, u2h)
        phi = math.atan2(za, xa)
        return theta1, theta2, phi

    # ------------------------------------------------------------------ points
    def points(self, p) -> MechanismPoints:
        """World positions [m] of every named point of the mechanism at ``p``."""
        p = self.check_workspace(p)
        xa, ya, za = p
        a, b = self.a, self.b
        th1, th2, phi = self.angles(p)
        h = np.array([math.cos(phi), 0.0, -math.sin(phi)])
        y = np.array([0.0, 1.0, 0.0])
        u1 = math.cos(th1) * h + math.sin(th1) * y
        u2 = math.cos(th2) * h + math.sin(th2) * y
        A = np.array([0.0, ya, za])
        D = A + (a + b) * u1
        return MechanismPoints(
            A=A,
            A1=np.array([0.0, ya, 0.0]),
            B=np.array([xa, 0.0, 0.0]),
            C=A + a * u1,
            D=D,
            E=D - (a + b) * u2,
            F=D - a * u2,
        )
