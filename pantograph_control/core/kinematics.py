"""Kinematics of the 3D translational pantograph (paper section 3; symbols: docs/nominal_plant.md). Sliders
``p = (xa, ya, za)`` [m] (B at ``(xa, 0, 0)``, ``A1 = (0, ya, 0)``, ``A = (0, ya, za)``), end-effector
``E = (1 + b/a) B - (b/a) A`` [m] (eq. 9-10), redundant angles ``(theta1, theta2, phi)`` [rad] (eq. 11). The elbow C
stands above AB (Table 2's assembly mode); it cannot change, the workspace avoids ``|AB| = 2a``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pantograph_control.core.settings import Geometry

__all__ = ["WorkspaceError", "MechanismPoints", "PantographKinematics", "vector3"]

SLIDER_JOINTS = ("slider_x", "slider_y", "slider_z")  # joint names of the sliders p = (xa, ya, za), in this order


class WorkspaceError(ValueError):
    """A configuration lies outside the workspace (or is not finite); the message names the limit."""


@dataclass(frozen=True)
class MechanismPoints:
    """World positions [m], shape (3,) each: sliders ``A``, ``A1``, ``B``, elbow ``C``, apex ``D``, knee ``F``,
    end-effector ``E``."""

    A: np.ndarray
    A1: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    E: np.ndarray
    F: np.ndarray


def vector3(value, name: str, unit: str = "m", error: type = WorkspaceError) -> np.ndarray:
    """``value`` as a float array (3,); a ValueError for a wrong shape or type, ``error`` if not finite."""
    try:
        vector = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 3-vector (x, y, z) of numbers [{unit}], got {value!r}") from None
    if vector.shape != (3,):
        raise ValueError(f"{name} must be a 3-vector [{unit}], got shape {vector.shape}")
    if not np.isfinite(vector).all():
        raise error(f"{name} must be finite [{unit}], got {vector.tolist()}")
    return vector


class PantographKinematics:
    """Forward, inverse and redundant-angle kinematics with a workspace check (``geometry``: lengths, margins)."""

    def __init__(self, geometry: Geometry):
        self.geometry = geometry
        a, b = self.a, self.b = geometry.a_m, geometry.b_m
        #: Magnification factors of eq. (9)-(10): E = gains * p.
        self.magnification = np.array([1.0 + b / a, -b / a, -b / a])

    def workspace_violation(self, p) -> str | None:
        """Why ``p`` is outside the workspace, or None. Limits: ``|AB| <= max_reach_ratio * 2a`` (stretched
        singularity), ``sqrt(xa^2 + za^2) >= min_plane_radius_m`` (undefined plane angle) and ``xa > 0`` (the
        assembly mode's side)."""
        xa, ya, za = map(float, p)  # called several times per tick: no generator, no temporaries
        if not (math.isfinite(xa) and math.isfinite(ya) and math.isfinite(za)):
            return f"slider position is not finite: {(xa, ya, za)}"
        g = self.geometry
        reach = math.sqrt(xa * xa + ya * ya + za * za)
        reach_limit = g.max_reach_ratio * 2.0 * g.a_m
        if reach > reach_limit:
            return (f"|AB| = {reach:.6f} m exceeds the stretched-singularity limit "
                    f"{reach_limit:.6f} m ({g.max_reach_ratio:g} x 2a)")
        if xa <= 0.0:
            return f"xa = {xa:.6f} m must be > 0 (assembly mode with B in front of A)"
        plane_radius = math.sqrt(xa * xa + za * za)
        if plane_radius < g.min_plane_radius_m:
            return (f"sqrt(xa^2 + za^2) = {plane_radius:.6f} m is below the plane-angle "
                    f"singularity margin {g.min_plane_radius_m:.6f} m")
        return None

    def first_violation(self, points) -> tuple[int, str] | None:
        """``(index, reason)`` of the first of (n, 3) slider positions [m] outside the workspace, or None."""
        q = np.asarray(points, dtype=float).reshape(-1, 3)
        inside = self.inside_many(q)
        if np.all(inside):
            return None
        k = int(np.argmin(inside))
        return k, self.workspace_violation(q[k]) or "outside the workspace"

    def inside_many(self, points) -> np.ndarray:
        """Per row of an (n, 3) array [m]: inside the workspace (bool, (n,)), as :meth:`workspace_violation`."""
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
        p = vector3(p, name)
        reason = self.workspace_violation(p)
        if reason is not None:
            raise WorkspaceError(f"{name} {p.tolist()} is outside the workspace: {reason}")
        return p

    def in_workspace(self, p) -> bool:
        """True if ``p`` satisfies every workspace limit."""
        return self.workspace_violation(p) is None

    def forward(self, p) -> np.ndarray:
        """End-effector position E [m] from slider positions p [m] (eq. 9-10)."""
        p = self.check_workspace(p)
        return self.magnification * p

    def inverse(self, E) -> np.ndarray:
        """Slider positions p [m] from the end-effector position E [m]."""
        E = vector3(E, "end-effector position")
        p = E / self.magnification
        self.check_workspace(p, name=f"slider position for E = {E.tolist()}")
        return p

    @property
    def jacobian(self) -> np.ndarray:
        """Constant Jacobian dE/dp (3x3, diagonal) of the decoupled kinematics."""
        return np.diag(self.magnification)

    def velocity_inverse(self, Ed) -> np.ndarray:
        """Slider velocities [m/s] from end-effector velocities [m/s]."""
        return np.asarray(Ed, dtype=float) / self.magnification

    def angles(self, p) -> tuple[float, float, float]:
        """Redundant angles ``(theta1, theta2, phi)`` [rad] (eq. 11-12). ``u1 = (cos theta1, sin theta1)``, the
        direction A->D, and ``u2``, E->D, in the in-plane frame ``(h, y)``, ``h = (cos phi, 0, -sin phi)``, satisfy
        ``a (u1 - u2) = (r, -ya)``, ``r = sqrt(xa^2 + za^2)``."""
        p = self.check_workspace(p)
        xa, ya, za = p
        a = self.a
        reach = math.sqrt(xa * xa + ya * ya + za * za)
        r = math.sqrt(xa * xa + za * za)
        w = math.sqrt(a * a - 0.25 * reach * reach)  # the elbow's height above AB [m]
        # u1 = d/(2a) + (w/a) n, with d = (r, -ya) and n = (ya, r)/|d| (points up).
        u1h = r / (2 * a) + (w / a) * ya / reach
        u1y = -ya / (2 * a) + (w / a) * r / reach
        u2h = u1h - r / a
        u2y = u1y + ya / a
        theta1 = math.atan2(u1y, u1h)
        theta2 = math.atan2(u2y, u2h)
        phi = math.atan2(za, xa)
        return theta1, theta2, phi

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
        return MechanismPoints(A=A, A1=np.array([0.0, ya, 0.0]), B=np.array([xa, 0.0, 0.0]), C=A + a * u1, D=D,
                               E=D - (a + b) * u2, F=D - a * u2)
