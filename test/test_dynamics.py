"""Tests of the nominal model (paper section 5) against answers that do not share its code.

The reference model here is built only on ``PantographKinematics.points`` (the
angle-based geometry of eq. 11-12 and 22) and finite differences: the
Lagrangian ``L = T - U`` of the five point masses and Euler-Lagrange's
``d/dt dL/dqd - dL/dq`` evaluated numerically. The module under test uses a
separate angle-free closed form with hand-written derivatives.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.settings import TABLE1_MASSES, Geometry, LumpedMasses
from pantograph_control.core.dynamics import GRAVITY_M_S2, NominalModel
from pantograph_control.core.kinematics import PantographKinematics, WorkspaceError

A_M, B_M = 0.1, 0.475
RATIO = B_M / A_M
KIN = PantographKinematics(Geometry(a_m=A_M, b_m=B_M))

#: Configurations spread over the workspace (xa > 0, |p| <= 0.19 m, r >= 0.02 m) [m].
STATES_Q = [
    (0.12, 0.03, 0.05),
    (0.148673, 0.0030546, 2.966e-5),
    (0.05, -0.1, -0.08),
    (0.03, 0.12, 0.06),
    (0.17, -0.05, 0.02),
    (0.021, 0.0, 0.0),
]


@pytest.fixture
def model():
    return NominalModel(TABLE1_MASSES)


# --------------------------------------------------------------- references
def _point_masses(payload=0.0, masses=TABLE1_MASSES):
    return {"A": masses.A_kg, "A1": masses.A1_kg, "B": masses.B_kg, "D": masses.D_kg, "E": masses.E_kg + payload}


def _positions(q):
    pts = KIN.points(q)
    return {"A": pts.A, "A1": pts.A1, "B": pts.B, "D": pts.D, "E": pts.E}


def _velocities(q, qd, h=1e-4):
    """Point velocities d p_i/dt = (d/ds) p_i(q + s qd) by a 4th-order central difference."""
    q, qd = np.asarray(q, float), np.asarray(qd, float)
    samples = {k: _positions(q + k * h * qd) for k in (-2, -1, 1, 2)}
    return {
        name: (-samples[2][name] + 8 * samples[1][name] - 8 * samples[-1][name] + samples[-2][name]) / (12 * h)
        for name in samples[1]
    }


def _lagrangian(q, qd, payload=0.0):
    m = _point_masses(payload)
    T = 0.5 * sum(m[k] * float(v @ v) for k, v in _velocities(q, qd).items())
    U = GRAVITY_M_S2 * sum(m[k] * p[1] for k, p in _positions(q).items())
    return T - U


def _central(fun, x, step):
    """4th-order central-difference gradient of scalar fun at x."""
    x = np.asarray(x, float)
    grad = np.empty(3)
    for j in range(3):
        e = np.zeros(3)
        e[j] = step
        grad[j] = (-fun(x + 2 * e) + 8 * fun(x + e) - 8 * fun(x - e) + fun(x - 2 * e)) / (12 * step)
    return grad


def _euler_lagrange_force(q, qd, qdd, payload=0.0):
    """f = d/dt (dL/dqd) - dL/dq along q(t) = q + qd t + qdd t^2 / 2, all by finite differences."""
    q, qd, qdd = (np.asarray(v, float) for v in (q, qd, qdd))

    def dL_dqd(t):
        qt = q + qd * t + 0.5 * qdd * t * t
        qdt = qd + qdd * t
        return _central(lambda v: _lagrangian(qt, v, payload), qdt, 1e-2)

    tau = 1e-4
    ddt = (-dL_dqd(2 * tau) + 8 * dL_dqd(tau) - 8 * dL_dqd(-tau) + dL_dqd(-2 * tau)) / (12 * tau)
    dL_dq = _central(lambda v: _lagrangian(v, qd, payload), q, 1e-5)
    return ddt - dL_dq


def _fd_jacobian(fun, q, step=1e-6):
    q = np.asarray(q, float)
    cols = []
    for j in range(3):
        e = np.zeros(3)
        e[j] = step
        cols.append((fun(q + e) - fun(q - e)) / (2 * step))
    return np.array(cols).T


# ------------------------------------------------------------------ geometry
@pytest.mark.parametrize("q", STATES_Q)
def test_apex_matches_kinematics_points(model, q):
    np.testing.assert_allclose(model.apex_position(q), KIN.points(q).D, atol=1e-13)


@pytest.mark.parametrize("q", STATES_Q)
def test_apex_jacobian_matches_finite_differences_of_points(model, q):
    expected = _fd_jacobian(lambda v: KIN.points(v).D, q)
    np.testing.assert_allclose(model.apex_jacobian(q), expected, atol=1e-7)


# -------------------------------------------------------- Euler-Lagrange check
@pytest.mark.parametrize(
    "q, qd, qdd",
    [
        ((0.12, 0.03, 0.05), (0.4, -0.3, 0.2), (3.0, -5.0, 2.0)),
        ((0.05, -0.1, -0.08), (-0.5, 0.6, 0.7), (10.0, 8.0, -6.0)),
        ((0.148673, 0.0030546, 2.966e-5), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        ((0.03, 0.12, 0.06), (1.0, 0.0, -1.0), (0.0, 0.0, 0.0)),
    ],
)
@pytest.mark.parametrize("payload", [0.0, 4.0])
def test_inverse_dynamics_equals_numerical_euler_lagrange(q, qd, qdd, payload):
    model = NominalModel(TABLE1_MASSES, payload=payload)
    expected = _euler_lagrange_force(q, qd, qdd, payload)
    np.testing.assert_allclose(model.inverse_dynamics(q, qd, qdd), expected, rtol=0, atol=1e-4)


@pytest.mark.parametrize("q", STATES_Q)
def test_gravity_is_gradient_of_potential_energy_of_points(model, q):
    def U(v):
        m = _point_masses()
        return GRAVITY_M_S2 * sum(m[k] * p[1] for k, p in _positions(v).items())

    np.testing.assert_allclose(model.gravity(q), _central(U, q, 1e-5), atol=1e-6)
    np.testing.assert_allclose(model.potential_energy(q), U(q), atol=1e-12)


@pytest.mark.parametrize("q", STATES_Q)
def test_kinetic_energy_matches_point_velocities(model, q):
    qd = np.array([0.3, -0.7, 0.4])
    m = _point_masses()
    expected = 0.5 * sum(m[k] * float(v @ v) for k, v in _velocities(q, qd).items())
    assert model.kinetic_energy(q, qd) == pytest.approx(expected, rel=1e-9)


# -------------------------------------------------- structure of the model
def test_mass_matrix_spd_and_symmetric_over_workspace_grid(model):
    checked = 0
    for xa in np.linspace(0.021, 0.185, 7):
        for ya in np.linspace(-0.185, 0.185, 7):
            for za in np.linspace(-0.185, 0.185, 7):
                q = (xa, ya, za)
                if not KIN.in_workspace(q):
                    continue
                M = model.mass_matrix(q)
                np.testing.assert_array_equal(M, M.T)
                assert np.linalg.eigvalsh(M).min() > 0.0
                checked += 1
    assert checked > 50


@pytest.mark.parametrize("q", STATES_Q)
def test_inverse_dynamics_is_mass_matrix_times_acceleration_plus_bias(model, q):
    qd = np.array([0.5, -0.2, 0.9])
    qdd = np.array([-4.0, 7.0, 1.5])
    f = model.inverse_dynamics(q, qd, qdd)
    np.testing.assert_allclose(f, model.mass_matrix(q) @ qdd + model.bias(q, qd), rtol=1e-12, atol=1e-10)
    # Velocity terms are quadratic in qd: bias(q, 2 qd) - g = 4 (bias(q, qd) - g).
    g = model.gravity(q)
    np.testing.assert_allclose(model.bias(q, 2 * qd) - g, 4 * (model.bias(q, qd) - g), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(model.bias(q, np.zeros(3)), g, rtol=1e-14)


@pytest.mark.parametrize("q", STATES_Q)
def test_bias_velocity_part_matches_finite_difference_of_apex_jacobian(model, q):
    """m_D J_D^T (Jdot_D qd) with Jdot_D from finite differences of kinematics.points along qd."""
    qd = np.array([0.8, -0.6, 0.3])
    def apex_jacobian(v):
        return _fd_jacobian(lambda u: KIN.points(u).D, v)

    J = apex_jacobian(q)
    h = 1e-4
    Jdot = (apex_jacobian(np.add(q, h * qd)) - apex_jacobian(np.subtract(q, h * qd))) / (2 * h)
    expected = TABLE1_MASSES.D_kg * J.T @ (Jdot @ qd)
    # Nested central differences: about 1e-5 relative error in the reference.
    np.testing.assert_allclose(model.bias(q, qd) - model.gravity(q), expected, rtol=1e-4, atol=1e-3)


def test_non_apex_mass_terms_match_eq29_constants(model):
    """Eq. 28-30's constant coefficients are the A, A1, B, E part of M (Table 1 masses)."""
    q = (0.12, 0.03, 0.05)
    J = model.apex_jacobian(q)
    non_apex = model.mass_matrix(q) - TABLE1_MASSES.D_kg * J.T @ J
    np.testing.assert_allclose(np.diag(non_apex), [96.89, 69.04, 67.81], atol=0.01)
    np.testing.assert_allclose(non_apex - np.diag(np.diag(non_apex)), 0.0, atol=1e-12)
    # Eq. 29's constant 96.03 N: gravity of A, A1 and E along y (sign lost in OCR).
    # Table 1 with g = 9.81 gives 96.016 N; the paper's last digit is 0.014 N off
    # (its rounding). Eq. 27's 51.63 N = m_D g sits in lambda_2.
    non_apex_gravity = model.gravity(q) - TABLE1_MASSES.D_kg * GRAVITY_M_S2 * J[1]
    np.testing.assert_allclose(non_apex_gravity, [0.0, -96.03, 0.0], atol=0.02)
    assert TABLE1_MASSES.D_kg * GRAVITY_M_S2 == pytest.approx(51.63, abs=0.01)


@pytest.mark.parametrize("q", STATES_Q[:3])
def test_payload_adds_end_effector_terms(q):
    empty = NominalModel(TABLE1_MASSES)
    loaded = NominalModel(TABLE1_MASSES, payload=4.0)
    dM = loaded.mass_matrix(q) - empty.mass_matrix(q)
    np.testing.assert_allclose(dM, 4.0 * np.diag([(1 + RATIO) ** 2, RATIO**2, RATIO**2]), atol=1e-12)
    dg = loaded.gravity(q) - empty.gravity(q)
    np.testing.assert_allclose(dg, [0.0, -4.0 * GRAVITY_M_S2 * RATIO, 0.0], atol=1e-12)
    # Set at run time: the same as building with the payload.
    empty.payload = 4.0
    qd, qdd = (0.1, 0.2, -0.3), (1.0, -2.0, 3.0)
    np.testing.assert_allclose(empty.inverse_dynamics(q, qd, qdd), loaded.inverse_dynamics(q, qd, qdd), rtol=1e-15)
    assert loaded.end_effector_mass == pytest.approx(TABLE1_MASSES.E_kg + 4.0)


@pytest.mark.parametrize("q", STATES_Q)
def test_forward_dynamics_inverts_inverse_dynamics(model, q):
    qd = np.array([0.2, -0.4, 0.6])
    f = np.array([30.0, -250.0, 12.0])
    qdd = model.forward_dynamics(q, qd, f)
    np.testing.assert_allclose(model.inverse_dynamics(q, qd, qdd), f, rtol=0, atol=1e-9)
    np.testing.assert_allclose(qdd, np.linalg.solve(model.mass_matrix(q), f - model.bias(q, qd)), rtol=1e-10)


def test_out_buffer_is_written_and_returned(model):
    q, qd, qdd = (0.12, 0.03, 0.05), (0.1, 0.2, 0.3), (1.0, 2.0, 3.0)
    out = np.full(3, np.nan)
    result = model.inverse_dynamics(q, qd, qdd, out=out)
    assert result is out
    np.testing.assert_array_equal(out, model.inverse_dynamics(np.array(q), list(qd), np.array(qdd)))
    # Without out, every call returns its own array (safe to store).
    assert model.inverse_dynamics(q, qd, qdd) is not model.inverse_dynamics(q, qd, qdd)


# ------------------------------------------------------------------ energy
def _rk4_energy_run(model, q0, qd0, force, duration=0.1, dt=1e-3):
    """RK4 of x = (q, qd, W) with W' = qd . f: the actuators' work."""

    def rhs(t, x):
        q, qd = x[:3], x[3:6]
        f = force(t, q)
        return np.concatenate([qd, model.forward_dynamics(q, qd, f), [qd @ f]])

    x = np.concatenate([q0, qd0, [0.0]])
    t = 0.0
    for _ in range(int(round(duration / dt))):
        k1 = rhs(t, x)
        k2 = rhs(t + dt / 2, x + dt / 2 * k1)
        k3 = rhs(t + dt / 2, x + dt / 2 * k2)
        k4 = rhs(t + dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
    return x


def _energy(model, x):
    return model.kinetic_energy(x[:3], x[3:6]) + model.potential_energy(x[:3])


def test_total_energy_is_conserved_without_forces(model):
    q0, qd0 = np.array([0.1, 0.02, 0.03]), np.array([0.3, 0.2, -0.25])
    x = _rk4_energy_run(model, q0, qd0, lambda t, q: np.zeros(3))
    assert np.linalg.norm(x[:3] - q0) > 0.02  # it really moved (and fell)
    e0 = _energy(model, np.concatenate([q0, qd0]))
    assert _energy(model, x) == pytest.approx(e0, abs=1e-8)


def test_energy_balance_with_actuator_forces(model):
    """T + U grows by the actuators' work; T alone by qd . (f - g(q))."""
    q0, qd0 = np.array([0.1, 0.02, 0.03]), np.array([0.3, 0.2, -0.25])

    def force(t, q):
        return model.gravity(q) + np.array([20 * math.sin(20 * t), -15 * math.cos(15 * t), 5.0])

    x = _rk4_energy_run(model, q0, qd0, force)
    e0 = _energy(model, np.concatenate([q0, qd0]))
    work = x[6]
    assert abs(work) > 0.1
    assert _energy(model, x) - e0 == pytest.approx(work, abs=1e-8)


# ---------------------------------------------------------------- Table 2
P_START = (0.148673, 0.0030546, 2.966e-5)
P_END = (0.1386776, -0.00693072, 0.01004116)


def test_table2_nominal_forces_regression(model):
    """Consistency check, not an independent validation.

    The paper does not give its trajectory's start and end points; P_START and
    P_END were solved so that this model's gravity equals Table 2's nominal
    column there. The check that is informative is that such points exist
    inside the workspace for all three components at once with Table 1's masses
    and the chosen assembly mode (the end fx's sign is lost in the OCR).
    """
    np.testing.assert_allclose(model.gravity(P_START), [-164.91, -198.95, -0.0329], atol=5e-3)
    np.testing.assert_allclose(model.gravity(P_END), [-142.791, -178.051, -10.339], atol=5e-3)
    zero = (0.0, 0.0, 0.0)
    np.testing.assert_allclose(model.inverse_dynamics(P_START, zero, zero), model.gravity(P_START), rtol=1e-14)


def _gravity_elbow_below(q):
    """Gravity of the other assembly mode: D mirrored across AB in the pantograph plane."""
    q = np.asarray(q, float)
    m = _point_masses()

    def U(v):
        pts = KIN.points(v)
        A, B, D = pts.A, pts.B, pts.D
        chord = (B - A) / np.linalg.norm(B - A)
        # Mirror D across the line AB inside the pantograph plane (C goes below
        # AB with it); A, A1, B and E do not depend on the mode.
        foot = A + ((D - A) @ chord) * chord
        D_below = 2 * foot - D
        assert D_below[1] < D[1]
        y = {"A": A[1], "A1": pts.A1[1], "B": 0.0, "D": D_below[1], "E": pts.E[1]}
        return GRAVITY_M_S2 * sum(m[k] * y[k] for k in m)

    return _central(U, q, 1e-5)


@pytest.mark.parametrize("q, table", [(P_START, [-164.91, -198.95, -0.0329]), (P_END, [-142.791, -178.051, -10.339])])
def test_other_assembly_mode_does_not_give_table2(q, table):
    """With the elbow below AB, fx and fz flip sign and fy moves by 12-30 N."""
    below = _gravity_elbow_below(q)
    assert np.sign(below[0]) != np.sign(table[0]) and np.sign(below[2]) != np.sign(table[2])
    assert abs(below[1] - table[1]) > 10.0


# ------------------------------------------------------------- bad input
def test_masses_from_dict_and_settings_spellings():
    as_dict = {"A": 2.6889, "A1": 1.232, "B": 1.4683, "D": 5.2628, "E": 2.886}
    q = (0.12, 0.03, 0.05)
    expected = NominalModel(TABLE1_MASSES).mass_matrix(q)
    np.testing.assert_array_equal(NominalModel(as_dict).mass_matrix(q), expected)
    kg = {f"{k}_kg": v for k, v in as_dict.items()}
    np.testing.assert_array_equal(NominalModel(kg).mass_matrix(q), expected)


@pytest.mark.parametrize(
    "masses, message",
    [
        ({"A": 1.0, "A1": 1.0, "B": 1.0, "D": 1.0}, "missing"),
        ({"A": 1.0, "A1": 1.0, "B": 1.0, "D": 1.0, "E": 1.0, "F": 1.0}, "unknown lumped mass 'F'"),
        ({"A": 1.0, "A1": 1.0, "B": -1.0, "D": 1.0, "E": 1.0}, "masses['B'] must be >= 0"),
        ({"A": 1.0, "A1": float("nan"), "B": 1.0, "D": 1.0, "E": 1.0}, "masses['A1'] must be finite"),
        ({"A": 1.0, "A1": 1.0, "B": 1.0, "D": "heavy", "E": 1.0}, "masses['D'] must be a number"),
        ([1.0, 1.0, 1.0, 1.0, 1.0], "must be a LumpedMasses or a mapping"),
    ],
)
def test_bad_masses_raise_config_error(masses, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        NominalModel(masses)


def test_bad_lengths_and_payload_raise(model):
    with pytest.raises(ConfigError, match="geometry.a_m"):
        NominalModel(TABLE1_MASSES, a=0.0)
    with pytest.raises(ConfigError, match="payload"):
        NominalModel(TABLE1_MASSES, payload=-1.0)
    with pytest.raises(ConfigError, match="payload"):
        model.payload = float("inf")
    assert model.payload == 0.0  # a rejected value leaves the model unchanged


@pytest.mark.parametrize(
    "q, limit",
    [
        ((0.15, 0.12, 0.0), "stretched-singularity"),
        ((-0.05, 0.0, 0.05), "must be > 0"),
        ((0.01, 0.05, 0.01), "plane-angle singularity"),
        ((float("nan"), 0.0, 0.05), "must be finite"),
    ],
)
def test_out_of_workspace_raises_on_every_path(model, q, limit):
    zero = (0.0, 0.0, 0.0)
    calls = [
        lambda: model.inverse_dynamics(q, zero, zero),
        lambda: model.inverse_dynamics(q, zero, zero, out=np.empty(3)),
        lambda: model.mass_matrix(q),
        lambda: model.gravity(q),
        lambda: model.bias(q, zero),
        lambda: model.forward_dynamics(q, zero, zero),
        lambda: model.kinetic_energy(q, zero),
        lambda: model.potential_energy(q),
        lambda: model.apex_position(q),
        lambda: model.apex_jacobian(q),
    ]
    for call in calls:
        with pytest.raises(WorkspaceError, match=limit):
            call()


@pytest.mark.parametrize(
    "args, message",
    [
        (((0.12, 0.03), (0, 0, 0), (0, 0, 0)), "shape"),
        (((0.12, 0.03, 0.05), (0, 0, 0, 0), (0, 0, 0)), r"qd must be a 3-vector"),
        (((0.12, 0.03, 0.05), (0, float("nan"), 0), (0, 0, 0)), "qd must be finite"),
        (((0.12, 0.03, 0.05), (0, 0, 0), (float("inf"), 0, 0)), "qdd must be finite"),
        (((0.12, 0.03, 0.05), (0, 0, 0), [[0, 0, 0]]), "qdd must be a 3-vector"),
        ((np.zeros((3, 1)) + 0.05, (0, 0, 0), (0, 0, 0)), "shape"),
        (((0.12, 0.03, 0.05), ("fast", 0, 0), (0, 0, 0)), "qd must be a 3-vector .* of numbers"),
    ],
)
def test_bad_vectors_raise_value_error(model, args, message):
    with pytest.raises(ValueError, match=message):
        model.inverse_dynamics(*args)


def test_forward_dynamics_rejects_non_finite_force(model):
    with pytest.raises(ValueError, match="slider force f must be finite"):
        model.forward_dynamics((0.12, 0.03, 0.05), (0, 0, 0), (0.0, float("nan"), 0.0))


def test_from_settings_uses_geometry_masses_and_payload():
    from types import SimpleNamespace

    settings = SimpleNamespace(
        geometry=Geometry(a_m=A_M, b_m=B_M, max_reach_ratio=0.9, min_plane_radius_m=0.03),
        nominal_masses=LumpedMasses(A_kg=1.0, A1_kg=2.0, B_kg=3.0, D_kg=4.0, E_kg=5.0),
        payload_kg=2.5,
    )
    model = NominalModel.from_settings(settings)
    assert model.payload == 2.5
    assert model.end_effector_mass == 7.5
    q = (0.12, 0.03, 0.05)
    assert model.mass_matrix(q)[0, 0] == pytest.approx(
        3.0 + 7.5 * (1 + RATIO) ** 2 + 4.0 * (model.apex_jacobian(q)[:, 0] @ model.apex_jacobian(q)[:, 0])
    )
    with pytest.raises(WorkspaceError, match="stretched-singularity"):  # 0.9 x 2a = 0.18 m
        model.gravity((0.185, 0.0, 0.0))
