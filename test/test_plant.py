"""The PyBullet real plant against closed-form and independent answers.

Reference answers used here (none taken from PyBullet itself):

* kinematics: ``E = (5.75 xa, -4.75 ya, -4.75 za)`` and every named point from
  :class:`PantographKinematics`;
* statics: the lumped model's gravity (``lump_masses`` keeps every bar's first
  moment, so the full mechanism's holding force must equal it), and the payload
  term derived by virtual work: ``U = m g E_y = -(b/a) m g ya`` gives
  ``d f / d m = (0, -(b/a) g, 0)``;
* dynamics: ``bench/check_plant_dynamics.py``'s rigid-body model (finite-difference
  Jacobians of every body, boxes' inertias), no PyBullet.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pybullet
import pytest

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.settings import Geometry, Rates
from pantograph_control.core.kinematics import PantographKinematics, WorkspaceError
from pantograph_control.core.mechanism import MechanismSettings, PlantSettings, lump_masses
from pantograph_sim.bullet import joint_positions
from pantograph_sim.plant import Plant, PlantDivergedError

ROOT = Path(__file__).resolve().parent.parent
G = 9.81
HOME = np.array([0.1487, 0.0031, 0.0])


def _load_check():
    spec = importlib.util.spec_from_file_location("check_plant_dynamics", ROOT / "bench" / "check_plant_dynamics.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def lumped_gravity(q, payload_kg=0.0):
    """Holding force [N] of the five-point lumped model, written out independently."""
    from pantograph_control.core.dynamics import NominalModel

    return NominalModel(lump_masses(MechanismSettings(), Geometry()), payload=payload_kg).gravity(q)


@pytest.fixture(scope="module")
def plant():
    with Plant(rates=Rates(1000.0, 2000.0)) as p:
        yield p


def _random_workspace_points(n, seed=1):
    kin = PantographKinematics(Geometry())
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = rng.uniform([0.0, -0.19, -0.19], [0.19, 0.19, 0.19])
        if kin.in_workspace(q):
            out.append(q)
    return out


def _hold(plant, q_target, f_ff, periods, kp=3.0e5, kd=6.0e3):
    for _ in range(periods):
        q, qd = plant.true_state()
        plant.step(f_ff + kp * (q_target - q) - kd * qd)


# ---------------------------------------------------------------- kinematics
def test_reset_is_consistent_over_the_workspace(plant):
    kin = plant.kinematics
    for q in _random_workspace_points(25):
        plant.reset(q)
        assert plant.closure_error_m() < 1e-6
        expected = kin.points(q)
        simulated = plant.mechanism_points()
        for name in ("A", "B", "C", "D", "F", "E"):
            np.testing.assert_allclose(simulated[name], getattr(expected, name), atol=1e-6, err_msg=name)
        np.testing.assert_allclose(plant.end_effector(), kin.magnification * q, atol=1e-6)
        assert plant.end_effector_tilt_rad() < 1e-6
        np.testing.assert_allclose(plant.true_state()[0], q, atol=1e-7)


def test_reset_with_velocity_sets_passive_joint_rates(plant):
    q, qd = np.array([0.12, -0.03, 0.04]), np.array([0.05, -0.02, 0.03])
    plant.reset(q, qd)
    np.testing.assert_allclose(plant.true_state()[1], qd, atol=1e-6)
    dt = 1e-6
    expected = joint_positions(plant.kinematics, q + dt * qd)
    start = joint_positions(plant.kinematics, q)
    for name, (_pos, rate) in plant.joint_state().items():
        assert rate == pytest.approx((expected[name] - start[name]) / dt, abs=1e-3), name


def test_open_loop_kinematics_in_simulation(plant):
    """Sliders driven by a PD through a 3D motion: E, closure and orientation follow the mechanism."""
    # Slider speeds up to 0.4 m/s (E up to 1.9 m/s), about the paper's fastest (20 rad/s) case.
    q0 = np.array([0.13, 0.0, 0.02])
    amplitude = np.array([0.01, 0.015, 0.02])
    plant.reset(q0)
    kin = plant.kinematics
    worst_e = worst_closure = worst_tilt = 0.0
    travelled = np.zeros(3)
    for k in range(300):
        t = k * 1e-3
        q_des = q0 + amplitude * np.sin(2 * math.pi * np.array([3.0, 2.5, 3.2]) * t)
        q, qd = plant.true_state()
        plant.step(lumped_gravity(q) + 3.0e5 * (q_des - q) - 6.0e3 * qd)
        q = plant.true_state()[0]
        travelled = np.maximum(travelled, np.abs(q - q0))
        worst_e = max(worst_e, float(np.abs(plant.end_effector() - kin.magnification * q).max()))
        worst_closure = max(worst_closure, plant.closure_error_m())
        worst_tilt = max(worst_tilt, plant.end_effector_tilt_rad())
    assert np.all(travelled > 0.5 * amplitude)  # it really moved, on every axis
    assert worst_e < 1e-5  # 0.01 mm
    assert worst_closure < 1e-5
    assert worst_tilt < 1e-5  # rad: the platform only translates
    points = plant.mechanism_points()
    expected = kin.points(plant.true_state()[0])
    for name in ("C", "D", "F"):
        np.testing.assert_allclose(points[name], getattr(expected, name), atol=1e-5, err_msg=name)


# -------------------------------------------------------------------- statics
def _residual_force(plant, model_module, q, payload, f, steps=20):
    """Force [N] left unbalanced when f is applied at rest at q: M qdd, mean qdd over ``steps`` ms from rest.

    Only for small residuals: from rest, the first physics step gives a full rather than a
    half kick, which overstates large accelerations by dt / (2 T).
    """
    model = model_module.IndependentModel(plant.geometry, plant.mechanism, payload)
    M, _g = model.mass_matrix_and_gravity(q)
    plant.reset(q)
    for _ in range(steps):
        plant.step(f)
    qdd = plant.true_state()[1] / (steps * plant.control_period_s)
    return M @ qdd


@pytest.mark.parametrize("q", [HOME, np.array([0.1, -0.06, 0.07]), np.array([0.07, 0.08, -0.05])])
def test_static_holding_force_equals_the_lumped_model(plant, q):
    check = _load_check()
    for payload in (0.0, 4.0):
        plant.set_payload(payload)
        residual = _residual_force(plant, check, q, payload, lumped_gravity(q, payload))
        assert np.abs(residual).max() < 0.05, (payload, residual)
    plant.set_payload(0.0)


def test_payload_changes_the_holding_force_by_b_over_a_m_g(plant):
    """Virtual work: U_payload = m g E_y = -(b/a) m g ya, so f_y changes by -(b/a) m g = -186.39 N for 4 kg."""
    check = _load_check()
    q = HOME
    f0 = lumped_gravity(q, 0.0)
    delta = np.array([0.0, -(0.475 / 0.1) * 4.0 * G, 0.0])
    assert delta[1] == pytest.approx(-186.39)
    M, _g = check.IndependentModel(plant.geometry, plant.mechanism, 4.0).mass_matrix_and_gravity(q)
    plant.set_payload(4.0)
    try:
        # f0 + delta holds the 4 kg plant still ...
        assert np.abs(M @ check.drift_under_gravity(plant, q, f0 + delta)).max() < 0.05
        # ... and from that rest, switching back to the 0 kg force f0 leaves exactly -delta unbalanced.
        unbalanced = M @ check.pybullet_acceleration(plant, q, f0, f0 + delta)
        np.testing.assert_allclose(unbalanced, -delta, atol=0.05)
    finally:
        plant.set_payload(0.0)
    with pytest.raises(ValueError, match="payload_kg"):
        plant.set_payload(4.5)


# ------------------------------------------------------------------- dynamics
def test_dynamics_agree_with_an_independent_rigid_body_model():
    check = _load_check()
    rows = check.compare(check.CONFIGURATIONS[:2], payloads=(0.0, 4.0))
    for row in rows:
        assert row["relative_error"] < 1e-3, row
        assert np.linalg.norm(row["qdd_under_g_m_s2"]) < 1e-4, row


def test_free_motion_conserves_energy():
    """Under a constant force f the energy T + U - f.q is a constant of the motion.

    T and U come from the independent model; PyBullet's default damping (0.04)
    or a leaky closure would lose energy here.
    """
    check = _load_check()
    with Plant(rates=Rates(1000.0, 2000.0), payload_kg=4.0) as p:
        model = check.IndependentModel(p.geometry, p.mechanism, 4.0)
        f = lumped_gravity(HOME, 4.0)
        p.reset(HOME, qd=[0.08, -0.1, 0.12])

        def energy():
            q, qd = p.true_state()
            return model.kinetic_energy(q, qd) + model.potential_energy(q) - float(f @ q)

        start = energy()
        kinetic = model.kinetic_energy(*p.true_state())
        worst = 0.0
        for _ in range(200):
            p.step(f)
            worst = max(worst, abs(energy() - start))
        moved = np.abs(p.true_state()[0] - HOME).max()
    assert moved > 0.005  # it swung through a real motion
    assert worst < 2e-3 * kinetic, (worst, kinetic)  # measured 9e-5; with PyBullet's damping 0.04: 3.4e-2


def _tracking_error(substeps, correction, periods=400):
    """Max slider error [m] of a gravity-compensated PD tracking a 20 rad/s sine (4 kg)."""
    settings = PlantSettings(staggered_correction=correction)
    with Plant(rates=Rates(1000.0, 1000.0 * substeps), plant=settings, payload_kg=4.0) as p:
        p.reset(HOME)
        amplitude = np.array([0.006, 0.008, 0.012])
        worst = np.zeros(3)
        for k in range(periods):
            t = k * 1e-3
            ramp = min(1.0, t / 0.1)
            q_des = HOME + ramp * amplitude * math.sin(20.0 * t)
            qd_des = ramp * amplitude * 20.0 * math.cos(20.0 * t)
            q, qd = p.measure()
            p.step(lumped_gravity(q, 4.0) + 3.0e5 * (q_des - q) + 6.0e3 * (qd_des - qd))
            worst = np.maximum(worst, np.abs(q_des - q))
    return worst


def test_staggered_correction_makes_results_independent_of_the_physics_rate():
    """PyBullet's leapfrog shifts a held force by half a physics step; the correction removes it."""
    corrected = [_tracking_error(n, True) for n in (1, 4)]
    raw = [_tracking_error(n, False) for n in (1, 4)]
    change_corrected = np.abs(corrected[0] - corrected[1]).max() / corrected[1].max()
    change_raw = np.abs(raw[0] - raw[1]).max() / raw[1].max()
    assert change_corrected < 0.01, change_corrected
    assert change_raw > 3 * change_corrected, (change_raw, change_corrected)
    # Both converge to the same answer: the correction is not a different model.
    assert np.abs(corrected[1] - raw[1]).max() / raw[1].max() < 0.05


# --------------------------------------------------------- determinism, noise
def _run(plant, forces):
    plant.reset(HOME)
    out = []
    for f in forces:
        plant.step(f)
        out.append(np.concatenate(plant.true_state()))
    return np.array(out)


def test_deterministic_and_independent_clients():
    rng = np.random.default_rng(3)
    forces = [lumped_gravity(HOME) + rng.normal(0.0, 30.0, 3) for _ in range(100)]
    with Plant() as one, Plant() as two:
        first = _run(one, forces)
        # Interleave: another client stepping must not disturb this one.
        two.reset(HOME)
        repeat = []
        one.reset(HOME)
        for f in forces:
            two.step(f + 50.0)
            one.step(f)
            repeat.append(np.concatenate(one.true_state()))
        assert np.array_equal(first, np.array(repeat))
        assert np.array_equal(first, _run(two, forces))


def test_measurement_noise_statistics():
    variance = 1e-9
    with Plant(plant=PlantSettings(noise_variance_m2=variance, noise_seed=7)) as noisy:
        true_q = noisy.true_state()[0]
        samples = np.array([noisy.measure()[0] - true_q for _ in range(3000)])
        assert samples.var() == pytest.approx(variance, rel=0.08)  # 9000 draws: std of the estimate 1.5 %
        assert abs(samples.mean()) < 5 * math.sqrt(variance / samples.size)
        assert np.abs(np.corrcoef(samples.T) - np.eye(3)).max() < 0.1
        noisy.reset(HOME)
        first = np.array([noisy.measure()[0] for _ in range(5)])
        noisy.reset(HOME)
        again = np.array([noisy.measure()[0] for _ in range(5)])
        assert np.array_equal(first, again)  # re-seeded at reset
    with Plant(plant=PlantSettings(noise_variance_m2=variance, noise_seed=8)) as other:
        assert not np.array_equal(first, np.array([other.measure()[0] for _ in range(5)]))
    with Plant() as clean:
        q, _ = clean.measure()
        assert np.array_equal(q, clean.true_state()[0])


# ----------------------------------------------------------------- divergence
def test_leaving_the_workspace_raises_and_latches(plant):
    plant.reset(HOME)
    with pytest.raises(PlantDivergedError, match="workspace") as info:
        for _ in range(500):
            plant.step([5000.0, 0.0, 0.0])  # drives |AB| to the stretched singularity
    assert isinstance(info.value, ValueError)
    with pytest.raises(PlantDivergedError, match="reset"):
        plant.step([0.0, 0.0, 0.0])
    plant.reset(HOME)
    plant.step(lumped_gravity(HOME))  # usable again


def test_open_closure_raises():
    with Plant(plant=PlantSettings(max_closure_error_m=1e-12)) as p:
        with pytest.raises(PlantDivergedError, match="loop-closure"):
            for _ in range(10):
                p.step([300.0, -300.0, 100.0])


def test_an_opening_closure_is_caught_within_the_check_interval(plant):
    """The loop gap is measured at the first period after a reset, then every CLOSURE_CHECK_PERIODS periods."""
    import dataclasses

    from pantograph_sim.plant import CLOSURE_CHECK_PERIODS

    plant.reset(HOME)
    plant.step(lumped_gravity(HOME))  # the first period: measured, closed
    normal = plant.settings
    plant.settings = dataclasses.replace(normal, max_closure_error_m=1e-15)  # now any gap counts as open
    try:
        periods = 0
        with pytest.raises(PlantDivergedError, match="loop-closure"):
            for periods in range(1, CLOSURE_CHECK_PERIODS + 1):
                plant.step(lumped_gravity(HOME))
        assert periods == CLOSURE_CHECK_PERIODS  # open from the first of them: caught N - 1 periods late at most
    finally:
        plant.settings = normal
    plant.reset(HOME)


def test_bad_inputs(plant):
    plant.reset(HOME)
    with pytest.raises(ValueError, match="finite"):
        plant.step([float("nan"), 0.0, 0.0])
    with pytest.raises(ValueError):
        plant.step([1.0, 2.0])
    with pytest.raises(WorkspaceError):
        plant.reset([0.2, 0.1, 0.0])
    with pytest.raises(WorkspaceError):
        plant.reset([-0.05, 0.0, 0.0])


# ---------------------------------------------------------------- configuration
def test_constructs_from_project_settings():
    from pantograph_control.core.settings import load_settings

    settings = load_settings(ROOT / "config" / "pantograph.yaml")
    with Plant(settings) as p:
        assert p.substeps == settings.rates.physics_substeps
        assert p.physics_dt_s == pytest.approx(1.0 / settings.rates.physics_hz)
        assert p.settings == settings.plant
        assert p.payload_kg == settings.payload_kg
        info = p._p.getPhysicsEngineParameters()
        assert info["fixedTimeStep"] == pytest.approx(p.physics_dt_s)
        assert info["numSolverIterations"] == settings.plant.solver_iterations
        assert p._p.getDynamicsInfo(p.body, p.link_index["link_ACD"])[0] == pytest.approx(
            settings.mechanism.link_ACD_kg
        )
        # Inertia from the file, not from shapes.
        local_inertia = p._p.getDynamicsInfo(p.body, p.link_index["link_ACD"])[2]
        length, (sy, _sz) = 0.575, settings.mechanism.bar_section_m
        assert local_inertia[2] == pytest.approx(settings.mechanism.link_ACD_kg * (length**2 + sy**2) / 12, rel=1e-6)
        # Constraint force limits raised above PyBullet's 500 N default.
        for cid in p.constraints.values():
            assert p._p.getConstraintInfo(cid)[10] >= 1e6
    with pytest.raises(pybullet.error):
        p._p.getNumJoints(p.body)  # closed


@pytest.mark.parametrize(
    "mapping, key",
    [
        ({"erp": 1.5}, "plant.erp"),
        ({"solver_iterations": 2.5}, "plant.solver_iterations"),
        ({"solver_iterations": 0}, "plant.solver_iterations"),
        ({"noise_variance_m2": -1e-9}, "plant.noise_variance_m2"),
        ({"max_closure_error_m": 0.0}, "plant.max_closure_error_m"),
        ({"physics_hz": 2000.0}, "physics_hz"),
    ],
)
def test_plant_config_errors(mapping, key):
    with pytest.raises(ConfigError, match=key):
        PlantSettings.from_mapping(mapping)


# ---------------------------------------------------------------- holding brake
def test_brake_holds_the_sliders_against_gravity_and_time_keeps_running(plant):
    plant.reset(HOME)
    plant.step(lumped_gravity(HOME))
    t0 = plant.time_s
    plant.engage_brake()
    assert plant.braked
    for _ in range(500):
        plant.step()  # no drive force: zero force alone would let y fall (checked below)
    q, qd = plant.true_state()
    assert plant.time_s == pytest.approx(t0 + 0.5)  # not restarted, unlike reset()
    np.testing.assert_allclose(q, HOME, rtol=0, atol=1e-6)
    np.testing.assert_allclose(qd, 0.0, rtol=0, atol=1e-6)
    assert np.array_equal(plant.last_force_N, np.zeros(3))
    # The brake carries the weight (the holding force on y is negative here, as gravity(q)),
    # within its bound.
    assert plant.brake_force_applied_N[1] < -50.0
    assert np.all(np.abs(plant.brake_force_applied_N) <= plant.settings.brake_force_N + 1e-6)
    with pytest.raises(ValueError, match="brake"):
        plant.step([10.0, 0.0, 0.0])  # no drive force while braked
    plant.release_brake()
    assert not plant.braked
    for _ in range(50):
        plant.step([0.0, 0.0, 0.0])
    # Released, zero force: the platform falls (E_y = -(b/a) ya, so the y slider rises).
    assert plant.true_state()[0][1] > HOME[1] + 1e-3


def test_brake_stops_a_moving_slider_with_a_bounded_force(plant):
    v0 = 0.5
    plant.reset(HOME, [0.0, v0, 0.0])
    plant.engage_brake(max_force_N=1000.0)
    start = plant.true_state()[0]
    for k in range(200):
        plant.step()
        q, qd = plant.true_state()
        if np.abs(qd).max() < 1e-5:
            break
    else:
        pytest.fail(f"not stopped after 200 periods: qd = {qd}")
    travel = abs(q[1] - start[1])
    # Bounded force: an effective mass of at least the y slider's own needs a stopping distance
    # of at least m v^2 / (2 (F + m g)) (gravity helps), and a stiff brake stops it within cm.
    m = plant.mechanism.slider_y_kg
    assert m * v0**2 / (2.0 * (1000.0 + m * G)) < travel < 0.03, travel
    assert k >= 2  # not an instantaneous clamp
    for _ in range(200):
        plant.step()
    np.testing.assert_allclose(plant.true_state()[0], q, rtol=0, atol=1e-6)  # then held
    plant.release_brake()


def test_brake_release_resumes_ordinary_stepping(plant):
    plant.reset(HOME)
    plant.engage_brake()
    for _ in range(10):
        plant.step()
    plant.release_brake()
    f = lumped_gravity(HOME)
    _hold(plant, HOME, f, 300)
    np.testing.assert_allclose(plant.true_state()[0], HOME, rtol=0, atol=1e-5)
    assert not np.array_equal(plant.last_force_N, np.zeros(3))
    with pytest.raises(ValueError):
        plant.engage_brake(max_force_N=-1.0)
    assert not plant.braked


def test_flush_tiny_zeroes_subnormal_magnitudes_only():
    from pantograph_sim.plant import flush_tiny

    values = [1e-311, -4.9e-324, -1e-305, 1e-299, 0.5, 0.0]
    assert flush_tiny(values) == [0.0, 0.0, 0.0, 1e-299, 0.5, 0.0]
    assert values[0] == 1e-311  # a copy


def test_reported_values_are_never_subnormal(plant):
    """At rest on z = 0 the simulation holds ~1e-311 m: the plant reports exactly 0 instead."""
    plant.reset([0.1487, 0.0031, 1e-311], [0.0, 0.0, 1e-311])
    q, qd = plant.true_state()
    assert q[2] == 0.0 and qd[2] == 0.0 and q[0] == 0.1487
    assert plant.end_effector()[2] == 0.0
    f_hold = lumped_gravity([0.1487, 0.0031, 0.0])
    for _ in range(5):
        plant.step(f_hold + np.array([0.0, 0.0, 1e-310]))
        reported = np.concatenate([*plant.measure(), plant.last_force_N, plant.end_effector()])
        assert np.all((reported == 0.0) | (np.abs(reported) >= 1e-300)), reported
    assert plant.last_force_N[2] == 0.0
