"""The nominal model: five lumped masses at A, A1, B, D, E (paper section 5, Fig. 4, Table 1): slider forces
``f = sum_i m_i J_i^T (J_i qdd + Jdot_i qd - g)`` [N], ``J_i = dp_i/dq``, ``g = (0, -9.81, 0) m/s^2`` (eq. 18-27);
the apex D's terms in closed form in scalar ``math`` (derivation: docs/nominal_plant.md)."""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from pantograph_control.core.schema import ConfigError, require_positive
from pantograph_control.core.settings import GRAVITY_M_S2, Geometry, LumpedMasses
from pantograph_control.core.kinematics import PantographKinematics, vector3

__all__ = ["GRAVITY_M_S2", "NominalModel"]

_MASS_KEYS = ("A", "A1", "B", "D", "E")


def _masses_from(masses: Any) -> LumpedMasses:
    """``masses`` validated: a ``LumpedMasses``, or a mapping with the keys A, A1, B, D, E or A_kg, ..., E_kg [kg]."""
    if isinstance(masses, LumpedMasses):
        return masses
    if not isinstance(masses, Mapping):
        raise ConfigError(f"masses must be a LumpedMasses or a mapping with keys {list(_MASS_KEYS)} [kg], "
                          f"got {type(masses).__name__}")
    normalised: dict[str, Any] = {}
    for key, value in masses.items():
        short = key[:-3] if isinstance(key, str) and key.endswith("_kg") else key
        if short not in _MASS_KEYS:
            raise ConfigError(f"unknown lumped mass {key!r}; expected the keys {list(_MASS_KEYS)} [kg]")
        if short in normalised:
            raise ConfigError(f"lumped mass {short!r} is given twice (as {short!r} and {short + '_kg'!r})")
        normalised[short] = value
    missing = [k for k in _MASS_KEYS if k not in normalised]
    if missing:
        raise ConfigError(f"lumped masses {missing} are missing; expected all of {list(_MASS_KEYS)} [kg]")
    return LumpedMasses(**{f"{k}_kg": require_positive(f"masses[{k!r}]", normalised[k], allow_zero=True)
                           for k in _MASS_KEYS})


def _apex_terms(a2: float, kappa: float, xa, ya, za, xd, yd, zd):
    """Apex ``D`` (3) [m], row-major ``dD/dq`` (9) [-] and ``Jdot_D qd`` (3) [m/s^2] in closed form;
    ``a2 = a^2`` [m^2], ``kappa = (a + b) / a``, positions [m] inside the workspace, velocities [m/s]."""
    L2 = xa * xa + ya * ya + za * za
    r2 = xa * xa + za * za
    # t = w / (L r) with t^2 = n / d: every nonlinear term of D is a product of t
    # with polynomials, so one sqrt and one division carry all the geometry.
    n = a2 - 0.25 * L2
    d = L2 * r2
    inv_d = 1.0 / d
    T = n * inv_d
    t = math.sqrt(T)
    inv_2t = 0.5 / t
    # Gradient of t: grad T = (grad n - T grad d) / d with grad n = -q/2 and
    # grad d = 2 (xa (r2 + L2), ya r2, za (r2 + L2)); grad t = grad T / (2 t).
    b_xz = (-0.5 - 2.0 * T * (r2 + L2)) * inv_d * inv_2t
    b_y = (-0.5 - 2.0 * T * r2) * inv_d * inv_2t
    tx, ty, tz = xa * b_xz, ya * b_y, za * b_xz

    g1 = ya * t  # D_x = kappa xa s and D_z = za (1 - kappa s), s = 1/2 + ya t
    s = 0.5 + g1
    P = t * r2  # D_y = ya (1 - kappa/2) + kappa P, P = w r / L
    Dx = kappa * xa * s
    Dy = ya * (1.0 - 0.5 * kappa) + kappa * P
    Dz = za * (1.0 - kappa * s)

    gx, gy, gz = ya * tx, t + ya * ty, ya * tz  # grad g1
    Px, Py, Pz = r2 * tx + 2.0 * t * xa, r2 * ty, r2 * tz + 2.0 * t * za  # grad P
    kxa = kappa * xa
    kza = kappa * za
    Jxx, Jxy, Jxz = kappa * s + kxa * gx, kxa * gy, kxa * gz
    Jyx, Jyy, Jyz = kappa * Px, 1.0 - 0.5 * kappa + kappa * Py, kappa * Pz
    Jzx, Jzy, Jzz = -kza * gx, -kza * gy, 1.0 - kappa * s - kza * gz

    # Second-order Taylor jet along q(t) = q + qd t (zero acceleration), whose
    # second derivative is exactly Jdot qd: (u, u', u'') through each operation.
    L2_1 = 2.0 * (xa * xd + ya * yd + za * zd)
    L2_2 = 2.0 * (xd * xd + yd * yd + zd * zd)
    r2_1 = 2.0 * (xa * xd + za * zd)
    r2_2 = 2.0 * (xd * xd + zd * zd)
    d1 = L2_1 * r2 + L2 * r2_1
    d2 = L2_2 * r2 + 2.0 * L2_1 * r2_1 + L2 * r2_2
    t1 = tx * xd + ty * yd + tz * zd
    T1 = 2.0 * t * t1
    T2 = (-0.25 * L2_2 - 2.0 * T1 * d1 - T * d2) * inv_d  # (n/d)'' with n'' = -L2''/4
    t2 = (T2 - 2.0 * t1 * t1) * inv_2t  # (sqrt T)''
    s1 = yd * t + ya * t1
    s2 = 2.0 * yd * t1 + ya * t2
    P2 = t2 * r2 + 2.0 * t1 * r2_1 + t * r2_2
    hx = kappa * (2.0 * xd * s1 + xa * s2)
    hy = kappa * P2
    hz = -kappa * (2.0 * zd * s1 + za * s2)
    return (Dx, Dy, Dz, Jxx, Jxy, Jxz, Jyx, Jyy, Jyz, Jzx, Jzy, Jzz, hx, hy, hz)


class NominalModel:
    """Lumped-mass nominal model ``f = ID_N(q, qd, qdd)`` of paper section 5. ``masses`` [kg], E's without the
    payload (Table 1); ``a = AC = BC = DF``, ``b = CD = BF = FE`` [m]; ``payload`` at E [kg]; the margins as in
    ``Geometry``. Bad settings raise ConfigError, a position outside the workspace WorkspaceError, another bad vector
    ValueError; no method returns NaN."""

    def __init__(self, masses: LumpedMasses | Mapping[str, float], a: float = 0.1, b: float = 0.475,
                 payload: float = 0.0, *, max_reach_ratio: float = 0.95, min_plane_radius_m: float = 0.02):
        self.masses = _masses_from(masses)
        self.geometry = Geometry(a_m=a, b_m=b, max_reach_ratio=max_reach_ratio, min_plane_radius_m=min_plane_radius_m)
        self.kinematics = PantographKinematics(self.geometry)
        self.a, self.b = float(a), float(b)
        self._a2 = self.a * self.a
        self._kappa = (self.a + self.b) / self.a
        # Hot-path workspace limits, squared so the check needs no sqrt.
        reach = max_reach_ratio * 2.0 * self.a
        self._reach2 = reach * reach
        self._radius2 = min_plane_radius_m * min_plane_radius_m
        self.payload = payload  # validates and computes the constant terms

    @classmethod
    def from_settings(cls, settings) -> "NominalModel":
        """The nominal model of a :class:`~pantograph_control.core.settings.Settings` (geometry, masses, payload)."""
        g = settings.geometry
        return cls(settings.nominal_masses, a=g.a_m, b=g.b_m, payload=settings.payload_kg,
                   max_reach_ratio=g.max_reach_ratio, min_plane_radius_m=g.min_plane_radius_m)

    @property
    def payload(self) -> float:
        """Payload lumped at the end-effector E [kg], finite and >= 0 (settable)."""
        return self._payload

    @payload.setter
    def payload(self, value: float) -> None:
        payload = require_positive("payload [kg]", value, allow_zero=True)
        m = self.masses
        kx = 1.0 + self.b / self.a
        ky = self.b / self.a
        mE = m.E_kg + payload
        # Constant (non-D) parts: sum over A, A1, B, E of m_i J_i^T J_i (diagonal) and of -m_i J_i^T g (y only).
        self._m0 = (m.B_kg + mE * kx * kx, m.A_kg + m.A1_kg + mE * ky * ky, m.A_kg + mE * ky * ky)
        self._g0y = GRAVITY_M_S2 * (m.A_kg + m.A1_kg - mE * ky)
        self._mD = m.D_kg
        self._mD_g = m.D_kg * GRAVITY_M_S2
        self._payload = payload

    @property
    def end_effector_mass(self) -> float:
        """Mass lumped at E including the payload [kg]."""
        return self.masses.E_kg + self._payload

    def _check_q(self, q) -> list[float]:
        """Slow-path position check: shape, finiteness and workspace."""
        return self.kinematics.check_workspace(q, name="slider position q").tolist()

    def _raise_bad_hot_input(self, q, qd, qdd) -> None:
        """Explain why the hot path rejected its input (always raises)."""
        self._check_q(q)
        vector3(qd, "slider velocity qd", "m/s", ValueError)
        vector3(qdd, "slider acceleration qdd", "m/s^2", ValueError)
        raise ValueError(f"inverse_dynamics produced a non-finite force for q={q}, qd={qd}, qdd={qdd}")  # pragma: no cover

    def inverse_dynamics(self, q, qd, qdd, out=None):
        """Slider forces ``f = ID_N(q, qd, qdd)`` [N] (eq. 16-20), the feed-forward's hot path (eq. 41); ``q`` [m],
        ``qd`` [m/s], ``qdd`` [m/s^2] 3 floats each; ``out`` (ndarray (3,)), if given, receives the forces."""
        try:
            # float() makes numpy scalars plain floats (3x faster arithmetic) and
            # rejects nested sequences; unpacking rejects wrong lengths.
            xa, ya, za = q
            xd, yd, zd = qd
            xdd, ydd, zdd = qdd
            xa, ya, za = float(xa), float(ya), float(za)
            xd, yd, zd = float(xd), float(yd), float(zd)
            xdd, ydd, zdd = float(xdd), float(ydd), float(zdd)
            L2 = xa * xa + ya * ya + za * za
            r2 = xa * xa + za * za
        except (TypeError, ValueError):
            self._raise_bad_hot_input(q, qd, qdd)
        # The same limits as workspace_violation, squared. NaN fails every comparison, so it lands here too; the slow
        # check then names the limit (or lets a point that only rounding put outside pass).
        if not (L2 <= self._reach2 and r2 >= self._radius2 and xa > 0.0):
            self._check_q(q)
        _, _, _, Jxx, Jxy, Jxz, Jyx, Jyy, Jyz, Jzx, Jzy, Jzz, hx, hy, hz = _apex_terms(self._a2, self._kappa,
                                                                                      xa, ya, za, xd, yd, zd)
        # m_D J_D^T (a_D - g) with a_D = J_D qdd + Jdot_D qd and -g = (0, 9.81, 0).
        mD = self._mD
        vx = mD * (Jxx * xdd + Jxy * ydd + Jxz * zdd + hx)
        vy = mD * (Jyx * xdd + Jyy * ydd + Jyz * zdd + hy) + self._mD_g
        vz = mD * (Jzx * xdd + Jzy * ydd + Jzz * zdd + hz)
        m0x, m0y, m0z = self._m0
        fx = m0x * xdd + Jxx * vx + Jyx * vy + Jzx * vz
        fy = m0y * ydd + self._g0y + Jxy * vx + Jyy * vy + Jzy * vz
        fz = m0z * zdd + Jxz * vx + Jyz * vy + Jzz * vz
        if not math.isfinite(fx + fy + fz):  # a NaN/inf velocity or acceleration
            self._raise_bad_hot_input(q, qd, qdd)
        if out is None:
            return np.array((fx, fy, fz))
        out[0] = fx
        out[1] = fy
        out[2] = fz
        return out

    def _terms(self, q, qd=(0.0, 0.0, 0.0)):
        xa, ya, za = self._check_q(q)
        xd, yd, zd = vector3(qd, "slider velocity qd", "m/s", ValueError).tolist()
        return _apex_terms(self._a2, self._kappa, xa, ya, za, xd, yd, zd)

    def apex_position(self, q) -> np.ndarray:
        """Position of the apex D [m] (eq. 22a-c), shape (3,)."""
        return np.array(self._terms(q)[0:3])

    def apex_jacobian(self, q) -> np.ndarray:
        """Jacobian ``J_D = dD/dq`` [-], shape (3, 3), row i = d(D_i)/d(xa, ya, za)."""
        return np.array(self._terms(q)[3:12]).reshape(3, 3)

    def mass_matrix(self, q) -> np.ndarray:
        """Inertia matrix ``M_N(q) = sum_i m_i J_i^T J_i`` [kg], (3, 3), SPD: the paper's ``M(q)`` (eq. 21)."""
        J = self.apex_jacobian(q)
        return np.diag(self._m0) + self._mD * (J.T @ J)

    def gravity(self, q) -> np.ndarray:
        """Gravity force ``g_N(q) = dU/dq`` [N], shape (3,): the slider forces that hold the plant at rest."""
        Jy = self.apex_jacobian(q)[1]
        return np.array((0.0, self._g0y, 0.0)) + self._mD_g * Jy

    def bias(self, q, qd) -> np.ndarray:
        """``C_N(q, qd) qd + g_N(q)`` [N]: ``inverse_dynamics(q, qd, qdd) == mass_matrix(q) @ qdd + bias(q, qd)``."""
        terms = self._terms(q, qd)
        J = np.array(terms[3:12]).reshape(3, 3)
        h = np.array(terms[12:15])
        return np.array((0.0, self._g0y, 0.0)) + self._mD * (J.T @ h) + self._mD_g * J[1]

    def forward_dynamics(self, q, qd, f) -> np.ndarray:
        """Slider accelerations ``qdd = M_N(q)^-1 (f - C_N qd - g_N)`` [m/s^2]; ``q`` [m], ``qd`` [m/s], ``f`` [N]."""
        fx, fy, fz = vector3(f, "slider force f", "N", ValueError).tolist()
        (_, _, _, Jxx, Jxy, Jxz, Jyx, Jyy, Jyz, Jzx, Jzy, Jzz, hx, hy, hz) = self._terms(q, qd)
        mD = self._mD
        m0x, m0y, m0z = self._m0
        # Right-hand side f - bias, with bias = g0 + m_D J^T (h + (0, 9.81, 0)).
        hy_g = hy + GRAVITY_M_S2
        rx = fx - mD * (Jxx * hx + Jyx * hy_g + Jzx * hz)
        ry = fy - self._g0y - mD * (Jxy * hx + Jyy * hy_g + Jzy * hz)
        rz = fz - mD * (Jxz * hx + Jyz * hy_g + Jzz * hz)
        # M = diag(m0) + m_D J^T J, then a scalar Cholesky solve (M is SPD).
        M00 = m0x + mD * (Jxx * Jxx + Jyx * Jyx + Jzx * Jzx)
        M11 = m0y + mD * (Jxy * Jxy + Jyy * Jyy + Jzy * Jzy)
        M22 = m0z + mD * (Jxz * Jxz + Jyz * Jyz + Jzz * Jzz)
        M01 = mD * (Jxx * Jxy + Jyx * Jyy + Jzx * Jzy)
        M02 = mD * (Jxx * Jxz + Jyx * Jyz + Jzx * Jzz)
        M12 = mD * (Jxy * Jxz + Jyy * Jyz + Jzy * Jzz)
        if not (M00 > 0.0):
            raise ValueError("the mass matrix is singular: every lumped mass moving along x is zero")
        l00 = math.sqrt(M00)
        l10 = M01 / l00
        l20 = M02 / l00
        d11 = M11 - l10 * l10
        if not (d11 > 0.0):
            raise ValueError("the mass matrix is singular: no lumped mass resists motion along y")
        l11 = math.sqrt(d11)
        l21 = (M12 - l20 * l10) / l11
        d22 = M22 - l20 * l20 - l21 * l21
        if not (d22 > 0.0):
            raise ValueError("the mass matrix is singular: no lumped mass resists motion along z")
        l22 = math.sqrt(d22)
        y0 = rx / l00
        y1 = (ry - l10 * y0) / l11
        y2 = (rz - l20 * y0 - l21 * y1) / l22
        z2 = y2 / l22
        z1 = (y1 - l21 * z2) / l11
        z0 = (y0 - l10 * z1 - l20 * z2) / l00
        return np.array((z0, z1, z2))

    def kinetic_energy(self, q, qd) -> float:
        """Kinetic energy ``T = qd^T M_N(q) qd / 2`` [J] of the five point masses (eq. 23-24)."""
        qd = vector3(qd, "slider velocity qd", "m/s", ValueError)
        return 0.5 * float(qd @ self.mass_matrix(q) @ qd)

    def potential_energy(self, q) -> float:
        """Potential energy ``U = 9.81 * sum_i m_i y_i`` [J] (eq. 25-26), zero at y = 0."""
        Dy = self._terms(q)[1]
        ya = self._check_q(q)[1]
        m = self.masses
        yE = -(self.b / self.a) * ya
        return GRAVITY_M_S2 * ((m.A_kg + m.A1_kg) * ya + m.D_kg * Dy + self.end_effector_mass * yE)

    def __repr__(self) -> str:
        m = self.masses
        return (f"NominalModel(masses=(A={m.A_kg}, A1={m.A1_kg}, B={m.B_kg}, D={m.D_kg}, E={m.E_kg}) kg, "
                f"a={self.a} m, b={self.b} m, payload={self._payload} kg)")
