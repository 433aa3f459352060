"""Tests of ``pantograph_control.core.kinematics`` (paper section 3, eq. 1-15).

References are the design constraints themselves (link lengths, collinear
links, the parallelogram), the loop-closure equations (eq. 13-15), the
decoupled linear map of eq. 9-10 and finite differences.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from pantograph_control.core.settings import TABLE1_MASSES, Geometry
from pantograph_control.core.kinematics import PantographKinematics, WorkspaceError

A_M, B_M = 0.1, 0.475
KIN = PantographKinematics(Geometry(a_m=A_M, b_m=B_M))
REACH_LIMIT = 0.95 * 2 * A_M
RADIUS_LIMIT = 0.02
G = 9.81

SAMPLE_Q = [
    (0.12, 0.03, 0.05),
    (0.148673, 0.0030546, 2.966e-5),
    (0.1386776, -0.00693072, 0.01004116),
    (0.05, -0.1, -0.08),
    (0.03, 0.12, 0.06),
    (0.0201, 0.0, 0.0),  # near the plane-radius margin (finite differences need room)
    (0.0, 0.1, 0.05),  # xa = 0 is outside (xa > 0 required)
]
SAMPLE_Q = [q for q in SAMPLE_Q if KIN.in_workspace(q)]


def _grid(n=15):
    """A dense grid over the workspace plus points on its boundary surfaces."""
    axis = np.linspace(-REACH_LIMIT, REACH_LIMIT, n)
    inside = [q for q in itertools.product(axis, axis, axis) if KIN.in_workspace(q)]
    rng = np.random.default_rng(7)
    shell = []
    for _ in range(200):  # on |AB| = reach limit (just inside), random direction with xa > 0
        u = rng.normal(size=3)
        u[0] = abs(u[0]) + 0.2
        shell.append(tuple(u / np.linalg.norm(u) * REACH_LIMIT * (1 - 1e-12)))
    for phi in np.linspace(-math.pi / 2 + 1e-6, math.pi / 2 - 1e-6, 20):  # on the radius margin
        for ya in np.linspace(-0.18, 0.18, 9):
            shell.append((RADIUS_LIMIT * math.cos(phi) * (1 + 1e-12), ya, RADIUS_LIMIT * math.sin(phi) * (1 + 1e-12)))
    shell = [q for q in shell if KIN.in_workspace(q)]
    assert len(inside) > 500 and len(shell) > 250
    return inside + shell


GRID = _grid()


# ------------------------------------------------------------- forward/inverse
@pytest.mark.parametrize("q", SAMPLE_Q)
def test_forward_is_the_decoupled_linear_map_of_eq9_10(q):
    expected = np.array([(1 + B_M / A_M) * q[0], -(B_M / A_M) * q[1], -(B_M / A_M) * q[2]])
    np.testing.assert_allclose(KIN.forward(q), expected, rtol=1e-15)
    np.testing.assert_allclose(KIN.jacobian, np.diag([5.75, -4.75, -4.75]), rtol=1e-15)


def test_forward_inverse_round_trip_on_grid():
    for q in GRID[::5]:
        np.testing.assert_allclose(KIN.inverse(KIN.forward(q)), q, rtol=1e-14, atol=1e-17)
    E = np.array([0.6, -0.2, 0.3])
    np.testing.assert_allclose(KIN.forward(KIN.inverse(E)), E, rtol=1e-15)
    qd = np.array([0.3, -0.1, 0.2])
    np.testing.assert_allclose(KIN.velocity_inverse(KIN.magnification * qd), qd, rtol=1e-15)


def test_inverse_of_unreachable_end_effector_raises():
    with pytest.raises(WorkspaceError, match="stretched-singularity"):
        KIN.inverse((5.75 * 0.2, 0.0, 0.0))


# ------------------------------------------------------------------ points
def _check_mechanism(q):
    p = KIN.points(q)
    a, b = A_M, B_M
    dist = lambda u, v: float(np.linalg.norm(u - v))  # noqa: E731
    lengths = {
        "AC": (dist(p.A, p.C), a),
        "BC": (dist(p.B, p.C), a),
        "DF": (dist(p.D, p.F), a),
        "CD": (dist(p.C, p.D), b),
        "BF": (dist(p.B, p.F), b),
        "FE": (dist(p.F, p.E), b),
        "AD": (dist(p.A, p.D), a + b),
        "DE": (dist(p.D, p.E), a + b),
    }
    for name, (got, want) in lengths.items():
        assert got == pytest.approx(want, abs=1e-12), f"{name} at q={q}"
    # Parallelogram C-B-F-D: opposite sides equal as vectors.
    np.testing.assert_allclose(p.B - p.C, p.F - p.D, atol=1e-12)
    np.testing.assert_allclose(p.F - p.B, p.D - p.C, atol=1e-12)
    # The slider points are where the sliders put them.
    np.testing.assert_array_equal(p.A, [0.0, q[1], q[2]])
    np.testing.assert_array_equal(p.A1, [0.0, q[1], 0.0])
    np.testing.assert_array_equal(p.B, [q[0], 0.0, 0.0])
    return p


@pytest.mark.parametrize("q", SAMPLE_Q)
def test_points_preserve_every_link_length_and_the_parallelogram(q):
    p = _check_mechanism(q)
    # A-C-D and D-F-E are straight links (collinear points).
    assert np.linalg.norm(np.cross(p.C - p.A, p.D - p.A)) < 1e-13
    assert np.linalg.norm(np.cross(p.F - p.D, p.E - p.D)) < 1e-13


def test_points_lie_in_the_vertical_plane_through_A_and_B():
    for q in GRID[::7]:
        p = KIN.points(q)
        normal = np.cross(p.B - p.A, [0.0, 1.0, 0.0])  # the plane holds AB and the y axis
        normal /= np.linalg.norm(normal)
        for name in "CDEF":
            assert abs((getattr(p, name) - p.A) @ normal) < 1e-13, (name, q)


def test_points_E_equals_forward_on_grid():
    for q in GRID[::3]:
        np.testing.assert_allclose(KIN.points(q).E, KIN.forward(q), atol=1e-13)


def test_elbow_C_and_apex_D_above_AB_everywhere():
    """The chosen assembly mode: C (and D) on the upper side of AB in the pantograph plane."""
    for q in GRID:
        p = KIN.points(q)
        chord = (p.B - p.A) / np.linalg.norm(p.B - p.A)
        up = np.array([0.0, 1.0, 0.0]) - chord[1] * chord  # in-plane normal of AB, y component > 0
        up /= np.linalg.norm(up)
        assert (p.C - p.A) @ up > 0.0, q
        assert (p.D - p.A) @ up > 0.0, q


def test_nothing_is_nan_on_a_dense_grid():
    for q in GRID:
        p = KIN.points(q)
        values = [*KIN.angles(q), *KIN.forward(q)]
        values += [v for name in ("A", "A1", "B", "C", "D", "E", "F") for v in getattr(p, name)]
        assert all(math.isfinite(v) for v in values), q


# ------------------------------------------------------ angles, constraints
def loop_closure(q_hat, a=A_M, b=B_M):
    """The paper's loop-closure residuals (Gamma1, Gamma2, Gamma3) [m] of eq. 13-15, q_hat = (th1, th2, phi, p)."""
    th1, th2, phi, xa, ya, za = (float(v) for v in q_hat)
    dc, ds = math.cos(th1) - math.cos(th2), math.sin(th1) - math.sin(th2)
    return np.array([(b / a) * xa - b * math.cos(phi) * dc, -(b / a + 1.0) * ya - (a + b) * ds,
                     -(b / a + 1.0) * za + (a + b) * dc * math.sin(phi)])


@pytest.mark.parametrize("q", SAMPLE_Q)
def test_angles_satisfy_loop_closure_eq13_15(q):
    th1, th2, phi = KIN.angles(q)
    np.testing.assert_allclose(loop_closure((th1, th2, phi, *q)), 0.0, atol=1e-15)
    # The paper's eq. 11 for phi, and eq. 3-8 read from the angles give E.
    assert phi == pytest.approx(math.atan2(q[2], q[0]), abs=1e-15)
    dc, ds = math.cos(th1) - math.cos(th2), math.sin(th1) - math.sin(th2)
    E = [dc * B_M * math.cos(phi), ds * B_M, -dc * B_M * math.sin(phi)]  # eq. 6-8 (loop 2 with qx - xa)
    E[0] += q[0]
    np.testing.assert_allclose(E, KIN.forward(q), atol=1e-14)


def test_constraints_detect_an_inconsistent_configuration():
    th1, th2, phi = KIN.angles(SAMPLE_Q[0])
    residual = loop_closure((th1 + 1e-3, th2, phi, *SAMPLE_Q[0]))
    assert np.max(np.abs(residual)) > 1e-5


# ------------------------------------------------------------------ workspace
@pytest.mark.parametrize(
    "q, limit",
    [
        ((0.15, 0.12, 0.0), r"\|AB\| = 0\.192094 m exceeds the stretched-singularity limit 0\.190000 m"),
        ((0.0, 0.05, 0.05), r"xa = 0\.000000 m must be > 0"),
        ((-0.05, 0.05, 0.05), r"xa = -0\.050000 m must be > 0"),
        ((0.01, 0.05, 0.01), r"sqrt\(xa\^2 \+ za\^2\) = 0\.014142 m is below the plane-angle singularity margin"),
        ((float("nan"), 0.05, 0.05), r"must be finite"),
        ((0.1, float("inf"), 0.05), r"must be finite"),
    ],
)
def test_workspace_error_names_the_limit(q, limit):
    assert not KIN.in_workspace(q)
    for call in (KIN.forward, KIN.angles, KIN.points, KIN.check_workspace):
        with pytest.raises(WorkspaceError, match=limit):
            call(q)


@pytest.mark.parametrize("bad", [(0.1, 0.0), (0.1, 0.0, 0.0, 0.0), [[0.1, 0.0, 0.05]]])
def test_wrong_shape_is_a_value_error_naming_the_shape(bad):
    """A wrong shape is a programming error, not a workspace limit: a plain ValueError."""
    for call in (KIN.forward, KIN.points, KIN.check_workspace):
        with pytest.raises(ValueError, match=r"must be a 3-vector \[m\], got shape"):
            call(bad)


def test_workspace_boundaries_are_inclusive_as_documented():
    assert KIN.in_workspace((REACH_LIMIT, 0.0, 0.0))
    assert not KIN.in_workspace((REACH_LIMIT * (1 + 1e-9), 0.0, 0.0))
    assert KIN.in_workspace((RADIUS_LIMIT, 0.0, 0.0))
    assert not KIN.in_workspace((RADIUS_LIMIT * (1 - 1e-9), 0.0, 0.0))


# -------------------------------------------------------------- Table 2
P_START = (0.148673, 0.0030546, 2.966e-5)
P_END = (0.1386776, -0.00693072, 0.01004116)
TABLE2 = {P_START: [-164.91, -198.95, -0.0329], P_END: [-142.791, -178.051, -10.339]}


def _potential(q, mirror=False):
    """9.81 * sum m_i y_i of Table 1's point masses placed by ``points`` (optionally D mirrored across AB)."""
    p = KIN.points(q)
    D = p.D
    if mirror:
        chord = (p.B - p.A) / np.linalg.norm(p.B - p.A)
        D = 2 * (p.A + ((D - p.A) @ chord) * chord) - D
    m = TABLE1_MASSES
    return G * (m.A_kg * p.A[1] + m.A1_kg * p.A1[1] + m.B_kg * p.B[1] + m.D_kg * D[1] + m.E_kg * p.E[1])


def _gravity(q, mirror=False, h=1e-6):
    q = np.asarray(q, float)
    return np.array(
        [(_potential(q + h * e, mirror) - _potential(q - h * e, mirror)) / (2 * h) for e in np.eye(3)]
    )


@pytest.mark.parametrize("q", [P_START, P_END])
def test_table2_forces_fit_the_chosen_mode(q):
    """Static slider forces (gradient of the point masses' potential) at the two Table 2 points.

    A consistency check: P_START and P_END were solved from the nominal plant's
    gravity so that it equals Table 2's nominal column; here the same forces come
    from ``points`` alone, and the other assembly mode (elbow below AB) is far off.
    """
    np.testing.assert_allclose(_gravity(q), TABLE2[q], atol=5e-3)
    assert np.max(np.abs(_gravity(q, mirror=True) - TABLE2[q])) > 50.0


def test_first_violation_agrees_with_the_pointwise_check():
    """The vectorised screen finds the same first point, with the same reason, as workspace_violation."""
    kin = PantographKinematics(Geometry())
    rng = np.random.default_rng(7)
    points = rng.uniform([-0.02, -0.2, -0.2], [0.2, 0.2, 0.2], size=(4000, 3))
    g = kin.geometry
    limit = g.max_reach_ratio * 2.0 * g.a_m
    on_limits = np.array([[limit, 0.0, 0.0], [g.min_plane_radius_m, 0.0, 0.0], [0.0, 0.1, 0.05], [np.nan, 0.0, 0.1]])
    for batch in (points, on_limits, points[[kin.in_workspace(p) for p in points]]):
        reasons = [kin.workspace_violation(p) for p in batch]
        expected = next(((k, r) for k, r in enumerate(reasons) if r is not None), None)
        assert kin.first_violation(batch) == expected
    assert kin.first_violation(points[[kin.in_workspace(p) for p in points]]) is None
