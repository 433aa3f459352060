"""Tests of the in-process closed loop (pantograph_control.core.closed_loop).

Runs use the exact nominal model as the plant, one RK4 step per 1 ms period
(test_substeps_do_not_change_the_result shows that more steps change nothing
that matters) and short trajectories, to stay cheap.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.settings import TABLE1_MASSES, Geometry, LumpedMasses
from pantograph_control.core.controllers import (
    ControllerSettings,
    FFOPIDController,
    IPIDController,
    make_controller,
)
from pantograph_control.core.dynamics import NominalModel
from pantograph_control.core.kinematics import PantographKinematics, WorkspaceError
from pantograph_control.core.closed_loop import (
    NominalSimulatedPlant,
    compute_metrics,
    run_closed_loop,
)
from pantograph_control.core.trajectories import Setpoint, TrajectorySettings, make_trajectory
from pantograph_control.tools.simulate import main

RATE = 1000.0
LIMIT = 1500.0


@pytest.fixture(scope="module")
def kin():
    return PantographKinematics(Geometry())


def _plant(substeps=1, noise=0.0, seed=None, masses=TABLE1_MASSES, payload=0.0):
    return NominalSimulatedPlant(NominalModel(masses, payload=payload), RATE, substeps, noise, seed)


def _traj(name, kin, **overrides):
    settings = TrajectorySettings.from_mapping({name: overrides} if overrides else {})
    return make_trajectory(name, settings, kin)


# ------------------------------------------------------------------ plant
# The Plant protocol's behaviour, on this plant and the PyBullet one: test_plant_protocol.py.
def test_step_matches_constant_acceleration_closed_form():
    """Without the apex mass the plant is M = diag(m0), constant gravity: q = q0 + qd0 T + (f - g) T^2 / (2 m0)."""
    masses = LumpedMasses(A_kg=2.0, A1_kg=1.0, B_kg=1.5, D_kg=0.0, E_kg=3.0)
    sim = _plant(masses=masses)
    model = sim.model
    q0, qd0 = np.array([0.15, 0.003, 0.01]), np.array([0.1, -0.05, 0.02])
    f = np.array([10.0, -50.0, 3.0])
    sim.reset(q0, qd0)
    sim.step(f)
    m0 = np.diag(model.mass_matrix(q0))
    a = (f - model.gravity(q0)) / m0
    T = 1.0 / RATE
    np.testing.assert_allclose(sim.true_state()[0], q0 + qd0 * T + 0.5 * a * T * T, rtol=0, atol=1e-16)
    np.testing.assert_allclose(sim.true_state()[1], qd0 + a * T, rtol=0, atol=1e-14)
    # Closed form of the masses: m0 = (mB + mE 5.75^2, mA + mA1 + mE 4.75^2, mA + mE 4.75^2).
    np.testing.assert_allclose(m0, [1.5 + 3 * 5.75**2, 3.0 + 3 * 4.75**2, 2.0 + 3 * 4.75**2])


def test_gravity_force_holds_the_plant_at_rest():
    sim = _plant()
    q0 = np.array([0.1487, 0.0031, 0.0])
    sim.reset(q0)
    for _ in range(20):
        sim.step(sim.model.gravity(q0))
    np.testing.assert_allclose(sim.true_state()[0], q0, atol=1e-12)


def test_free_motion_conserves_energy():
    """f = 0: kinetic + potential energy is constant (an independent check of the RK4 integration)."""
    sim = _plant(substeps=4)
    q0, qd0 = np.array([0.14, 0.0, 0.02]), np.array([0.2, 0.1, -0.3])
    sim.reset(q0, qd0)
    energy = lambda: sim.model.kinetic_energy(sim.true_state()[0], sim.true_state()[1]) + sim.model.potential_energy(
        sim.true_state()[0]
    )
    e0 = energy()
    for _ in range(30):
        sim.step(np.zeros(3))
    assert abs(energy() - e0) < 1e-9 * (1.0 + abs(e0))
    assert np.linalg.norm(sim.true_state()[0] - q0) > 1e-3  # it did move


def test_noise_is_gaussian_with_the_given_std_and_seeded():
    std = math.sqrt(1e-9)  # the paper's variance
    sim = _plant(noise=std, seed=7)
    sim.reset([0.15, 0.0, 0.0])
    samples = np.array([sim.measure()[0] for _ in range(4000)]) - sim.true_state()[0]
    assert samples.std() == pytest.approx(std, rel=0.05)
    assert abs(samples.mean()) < 4 * std / math.sqrt(samples.size)
    sim.reset([0.15, 0.0, 0.0])
    np.testing.assert_array_equal(sim.measure()[0] - sim.true_state()[0], samples[0])


# ------------------------------------------------------------- closed loop
def test_ffopid_tracks_20_rad_s_far_better_than_ipid_with_the_same_gains(kin):
    gains = ControllerSettings().ipid
    traj = _traj("sine_20", kin)
    ipid = run_closed_loop(IPIDController(gains, RATE, LIMIT), traj, _plant(), RATE)
    ffopid = run_closed_loop(FFOPIDController(gains, NominalModel(TABLE1_MASSES), RATE, LIMIT), traj, _plant(), RATE)
    assert ipid.failure is None and ffopid.failure is None
    # Measured: IPID 3.25 mm, FFOPID 0.048 mm (ratio 67); assert a conservative factor.
    assert ffopid.metrics.max_error_m * 10.0 < ipid.metrics.max_error_m
    assert ffopid.metrics.max_error_m < 2e-4
    assert ipid.metrics.saturation_fraction == 0.0


@pytest.mark.parametrize("name", ["ipid", "ffopid", "nric"])
def test_every_controller_converges_on_a_quintic(kin, name):
    controller = make_controller(name, ControllerSettings(), NominalModel(TABLE1_MASSES), RATE, LIMIT)
    result = run_closed_loop(controller, _traj("quintic", kin), _plant(), RATE, duration_s=2.0)
    err = np.linalg.norm(result.error_ee_m, axis=1)
    assert result.failure is None
    assert result.metrics.max_error_m < 3e-3  # during the 0.5 s move (IPID measured 2.06 mm with the tuned gains)
    assert err[result.t >= 1.5].max() < 1e-6  # after 1 s at rest on the goal (error poles at w = 21 rad/s)
    np.testing.assert_allclose(result.E[-1], TrajectorySettings().quintic.goal_m, atol=1e-6)


def test_run_starts_at_rest_on_the_first_desired_point(kin):
    traj = _traj("pick_and_place", kin)
    controller = make_controller("ffopid", ControllerSettings(), NominalModel(TABLE1_MASSES), RATE, LIMIT)
    result = run_closed_loop(controller, traj, _plant(), RATE, duration_s=0.05)
    np.testing.assert_array_equal(result.q[0], traj.start.q_m)
    np.testing.assert_array_equal(result.qd[0], np.zeros(3))
    assert result.t[0] == 0.0 and result.t[-1] == pytest.approx(0.05)
    assert len(result.t) == 51


def test_settle_preroll_is_recorded_but_not_measured(kin):
    controller = IPIDController(ControllerSettings().ipid, RATE, LIMIT)
    result = run_closed_loop(controller, _traj("quintic", kin), _plant(), RATE, duration_s=0.2, settle_s=0.3)
    assert result.t[0] == pytest.approx(-0.3) and len(result.t) == 501
    after = result.t >= 0.0
    np.testing.assert_allclose(result.metrics.max_error_m, np.linalg.norm(result.error_ee_m[after], axis=1).max())
    # The IPID sags under gravity at the cold start: the worst error is in the pre-roll.
    assert np.linalg.norm(result.error_ee_m[~after], axis=1).max() > result.metrics.max_error_m


def test_loop_refuses_a_start_outside_the_workspace(kin):
    class FarAway:
        name = "far_away"
        kinematics = kin
        end_time_s = 0.1

        def sample_many(self, t):
            n = np.size(t)
            return np.tile([0.2, 0.0, 0.0], (n, 1)), np.zeros((n, 3)), np.zeros((n, 3))

    controller = IPIDController(ControllerSettings().ipid, RATE, LIMIT)
    with pytest.raises(WorkspaceError, match="start of trajectory 'far_away'.*stretched-singularity"):
        run_closed_loop(controller, FarAway(), _plant(), RATE)


def test_runaway_plant_is_reported_not_raised(kin):
    class Shove:
        name = "shove"
        force_limit_N = np.full(3, 1e5)

        def reset(self, q, qd=None):
            pass

        def update(self, t, q, qd, desired):
            return np.array([1e5, 0.0, 0.0])

    result = run_closed_loop(Shove(), _traj("quintic", kin), _plant(), RATE, duration_s=0.5)
    assert result.failure is not None and "outside the workspace" in result.failure
    assert len(result.t) < 501 and np.all(np.isfinite(result.q))


def test_controller_sees_only_the_measured_state(kin):
    seen = []

    class Spy:
        name = "spy"
        force_limit_N = np.full(3, LIMIT)

        def __init__(self):
            self.inner = FFOPIDController(ControllerSettings().ffopid, NominalModel(TABLE1_MASSES), RATE, LIMIT)

        def reset(self, q, qd=None):
            self.inner.reset(q, qd)

        def update(self, t, q, qd, desired):
            assert isinstance(desired, Setpoint)
            seen.append(np.array(q))
            return self.inner.update(t, q, qd, desired)

    result = run_closed_loop(Spy(), _traj("quintic", kin), _plant(noise=1e-4, seed=1), RATE, duration_s=0.1)
    np.testing.assert_array_equal(np.array(seen), result.q_meas)
    assert np.abs(result.q_meas - result.q).max() > 1e-5  # noisy, not the truth


def test_results_are_deterministic_for_the_same_seed(kin):
    def run(seed):
        controller = make_controller("ffopid", ControllerSettings(), NominalModel(TABLE1_MASSES), RATE, LIMIT)
        return run_closed_loop(controller, _traj("sine_20", kin), _plant(noise=3.16e-5, seed=seed), RATE, duration_s=0.3)

    a, b, c = run(5), run(5), run(6)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.f, b.f)
    assert a.metrics.max_error_m == b.metrics.max_error_m
    assert not np.array_equal(a.f, c.f)


def test_substeps_do_not_change_the_result(kin):
    def run(substeps):
        controller = make_controller("ipid", ControllerSettings(), None, RATE, LIMIT)
        return run_closed_loop(controller, _traj("sine_20", kin), _plant(substeps=substeps), RATE, duration_s=0.3)

    np.testing.assert_allclose(run(1).q, run(4).q, rtol=0, atol=1e-10)


def test_rate_mismatch_is_refused(kin):
    controller = IPIDController(ControllerSettings().ipid, 500.0, LIMIT)
    with pytest.raises(ConfigError, match="differs from the plant's control rate"):
        run_closed_loop(controller, _traj("quintic", kin), _plant(), 500.0)


def test_estimator_is_used_when_given(kin):
    """The controller sees the estimator's state: an estimator that reports x 1 mm too far
    makes the loop settle 1 mm short on x (ignored, the loop would settle on the trajectory)."""
    from pantograph_control.core.estimation import FiniteDifference

    offset = np.array([1e-3, 0.0, 0.0])

    class Biased(FiniteDifference):
        def update(self, q_measured, **kwargs):
            q, qd = super().update(q_measured, **kwargs)
            return q + offset, qd

    controller = make_controller("ffopid", ControllerSettings(), NominalModel(TABLE1_MASSES), RATE, LIMIT)
    result = run_closed_loop(controller, _traj("quintic", kin), _plant(), RATE, duration_s=1.0, estimator=Biased(RATE))
    assert result.failure is None
    np.testing.assert_allclose(result.q_meas - result.q, np.tile(offset, (len(result.t), 1)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(result.q[-1], result.q_des[-1] - offset, rtol=0, atol=1e-9)


# ---------------------------------------------------------------- metrics
def test_metric_definitions_on_known_series():
    T = 0.01
    t = np.arange(-0.05, 1.0 + 1e-9, T)  # 5 pre-roll samples, then 101 samples on [0, 1]
    n = t.size
    E_des = np.zeros((n, 3))
    E = np.zeros((n, 3))
    E[:, 0] = np.where(t < 0.0, 1.0, np.where(t < 0.1, 3e-3, 1e-3))  # error -3 mm then -1 mm
    E[:, 1] = np.where((t >= 0.5) & (t < 0.51), 4e-3, 0.0)  # one 4 mm spike in y (with x at 1 mm)
    f = np.zeros((n, 3))
    f[:, 0] = 200.0 * t  # slope 200 N/s
    f[:, 2] = np.where(t >= 0.9, 100.0, -50.0)  # one step of 150 N
    m = compute_metrics(t, E, E_des, f, T, force_limit_N=(1e3, 1e3, 100.0), start_window_s=0.1)
    kept = t >= 0.0
    assert kept.sum() == 101
    spike = math.hypot(1e-3, 4e-3)
    assert m.max_error_m == pytest.approx(spike)
    np.testing.assert_allclose(m.max_error_axis_m, [3e-3, 4e-3, 0.0])
    expected_rms = math.sqrt((10 * 9e-6 + 90 * 1e-6 + spike**2) / 101)
    assert m.rms_error_m == pytest.approx(expected_rms)
    assert m.start_max_error_m == pytest.approx(3e-3) and m.start_rms_error_m == pytest.approx(3e-3)
    assert m.steady_max_error_m == pytest.approx(spike)
    assert m.steady_rms_error_m == pytest.approx(math.sqrt((90 * 1e-6 + spike**2) / 91))
    np.testing.assert_allclose(m.peak_force_N, [200.0, 0.0, 100.0])
    np.testing.assert_allclose(m.rms_force_rate_N_s, [200.0, 0.0, math.sqrt((150.0 / T) ** 2 / 100)])
    assert m.saturation_fraction == pytest.approx(11 / 101)  # f_z = 100 N = its limit on t >= 0.9
    assert "max |e_E|" in m.summary()


def test_cli_prints_the_metrics(capsys):
    code = main(["--controller", "ffopid", "--trajectory", "quintic", "--duration", "0.1", "--substeps", "1"])
    out = capsys.readouterr().out
    assert code == 0
    assert "ffopid on quintic" in out and "max |e_E|" in out and "peak |f|" in out


def test_cli_reports_bad_names(capsys):
    assert main(["--controller", "pid", "--duration", "0.1"]) == 2
    assert main(["--payload", "9", "--duration", "0.1"]) == 2  # above MAX_PAYLOAD_KG
    assert main(["--model-payload", "-1", "--duration", "0.1"]) == 2
    assert "unknown controller 'pid'" in capsys.readouterr().err


def test_loop_drives_the_pybullet_plant_too(kin):
    """The real plant (true_state() instead of true_position()) fits the same loop."""
    pytest.importorskip("pybullet")
    from pantograph_sim.plant import Plant

    controller = make_controller("ffopid", ControllerSettings(), NominalModel(TABLE1_MASSES), RATE, LIMIT)
    with Plant() as plant:
        result = run_closed_loop(controller, _traj("quintic", kin), plant, RATE, duration_s=0.05)
    assert result.failure is None and len(result.t) == 51
    np.testing.assert_allclose(result.q[0], _traj("quintic", kin).start.q_m, atol=1e-9)
    assert result.metrics.max_error_m < 1e-3


def test_substeps_are_a_whole_count_which_a_float_may_hold():
    assert _plant(substeps=2.0).substeps == 2 and isinstance(_plant(substeps=2.0).substeps, int)
    for bad in (2.5, 0, True, float("nan")):
        with pytest.raises(ConfigError, match=r"substeps must be an integer >= 1, got"):
            _plant(substeps=bad)
