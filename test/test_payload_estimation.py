"""Online payload estimation (pantograph_control/core/payload_estimation.py) against closed-form answers."""

import numpy as np
import pytest

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.settings import MAX_PAYLOAD_KG, TABLE1_MASSES
from pantograph_control.core.dynamics import NominalModel
from pantograph_control.core.payload_estimation import (
    CorrectedModel,
    PayloadEstimationSettings,
    PayloadEstimator,
    payload_regressor,
)

RATE = 1000.0
T = 1.0 / RATE
HOME = np.array([0.1487, 0.0031, 0.0])
ON = PayloadEstimationSettings(enabled=True)


def hold_at_rest(estimator, true_payload_kg, n, q=HOME, truth=None):
    """``n`` samples at rest at ``q`` under the force that holds a plant carrying ``true_payload_kg``."""
    truth = NominalModel(TABLE1_MASSES, payload=true_payload_kg) if truth is None else truth
    force = truth.gravity(q)
    estimator.reset()
    estimator.update(q, np.zeros(3), None)
    for _ in range(n):
        estimator.update(q, np.zeros(3), force)
    return estimator


def test_the_regressor_is_the_force_per_kilogram_of_payload():
    rng = np.random.default_rng(0)
    model = NominalModel(TABLE1_MASSES)
    for _ in range(5):
        q = HOME + rng.uniform(-0.01, 0.01, 3)
        qd, qdd = rng.normal(0.0, 0.3, 3), rng.normal(0.0, 5.0, 3)
        model.payload = 1.0
        with_kg = model.inverse_dynamics(q, qd, qdd)
        model.payload = 0.0
        np.testing.assert_allclose(payload_regressor(model.kinematics.magnification, qdd),
                                   with_kg - model.inverse_dynamics(q, qd, qdd), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("payload", [0.0, 1.5, 4.0])
def test_at_rest_the_estimate_is_the_weight_and_the_model_carries_it(payload):
    model = NominalModel(TABLE1_MASSES)
    est = hold_at_rest(PayloadEstimator(model, RATE, ON), payload, 50)
    assert est.estimate_kg == pytest.approx(payload, abs=1e-6)
    assert model.payload == pytest.approx(payload, abs=1e-6)  # 4 kg in 1 ms at 4000 kg/s
    state = est.state()
    assert state.status == "converged" and state.std_kg < ON.convergence_std_kg
    np.testing.assert_array_equal(state.inertia_error_kg, np.zeros(3))  # not excited at rest
    assert not state.inertia_excited.any() and state.diagnostic_values()["inertia_excited_xyz"] == "000"


def test_on_the_move_the_estimate_converges_to_the_payload_of_the_simulated_plant():
    """FFOPID on the nominal plant carrying 3 kg (its model knows none): the estimate goes to 3 kg and,
    the nominal model being otherwise exact, the inertia errors stay near zero."""
    from pantograph_control.core.closed_loop import NominalSimulatedPlant, run_closed_loop
    from pantograph_control.core.controllers import make_controller
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.settings import load_settings
    from pantograph_control.core.trajectories import make_trajectory

    s = load_settings()
    kin = PantographKinematics(s.geometry)
    model = CorrectedModel(NominalModel.from_settings(s))
    ctrl = make_controller("ffopid", s.controller, model, RATE, s.actuators.force_limit_N)
    est = PayloadEstimator(model, RATE, ON)
    plant = NominalSimulatedPlant(NominalModel(s.nominal_masses, payload=3.0), RATE, 2)
    traj = make_trajectory("quintic", s.trajectories, kin)
    plain = run_closed_loop(make_controller("ffopid", s.controller, NominalModel.from_settings(s), RATE,
                                            s.actuators.force_limit_N), traj, plant, RATE, 0.6)
    r = run_closed_loop(ctrl, traj, plant, RATE, 0.6, payload_estimator=est)
    assert est.estimate_kg == pytest.approx(3.0, abs=0.01)
    np.testing.assert_allclose(r.payload_estimate_kg[-1], [est.estimate_kg, model.payload])
    np.testing.assert_allclose(est.state().inertia_error_kg, 0.0, atol=1.0)  # vs ~100 kg of M_N
    assert r.metrics.max_error_m < 0.1 * plain.metrics.max_error_m


def test_the_estimate_is_projected_onto_the_payload_range():
    too_heavy = hold_at_rest(PayloadEstimator(NominalModel(TABLE1_MASSES), RATE, ON), MAX_PAYLOAD_KG + 0.5, 100)
    assert too_heavy.estimate_kg == MAX_PAYLOAD_KG and too_heavy.state().reason == ""
    assert too_heavy.unprojected_estimate_kg == pytest.approx(MAX_PAYLOAD_KG + 0.5, abs=1e-3)
    # 0.5 kg lighter at E than the nominal model: a negative payload, projected onto 0.
    lighter = NominalModel({**{k: getattr(TABLE1_MASSES, f"{k}_kg") for k in ("A", "A1", "B", "D")},
                            "E": TABLE1_MASSES.E_kg - 0.5})
    est = hold_at_rest(PayloadEstimator(NominalModel(TABLE1_MASSES), RATE, ON), None, 100, truth=lighter)
    assert est.estimate_kg == 0.0
    assert est.unprojected_estimate_kg == pytest.approx(-0.5, abs=1e-3) and est.state().reason == ""


def test_a_diverging_estimate_falls_back_to_the_nominal_payload_with_the_reason():
    model = NominalModel(TABLE1_MASSES)
    s = PayloadEstimationSettings(enabled=True, max_rate_kg_s=100.0)
    est = hold_at_rest(PayloadEstimator(model, RATE, s), MAX_PAYLOAD_KG + 3.0, 150)  # 2 kg over the margin
    assert est.state().reason == ""  # 0.15 s outside the range: not yet
    force = NominalModel(TABLE1_MASSES, payload=MAX_PAYLOAD_KG + 3.0).gravity(HOME)
    applied = [est.applied_kg] + [est.update(HOME, np.zeros(3), force) for _ in range(60)]
    state = est.state()
    assert "diverged" in state.reason and "[0, 4] kg" in state.reason
    assert state.status == "fallback"
    values = state.diagnostic_values()
    assert values["payload_estimation_status"] == "fallback" and "diverged" in values["payload_estimation_reason"]
    assert values["payload_estimate_kg"] == "0.0000"
    assert est.estimate_kg == 0.0
    # The model goes back to the nominal 0 kg at the rate limit (0.1 kg per sample), not in one step.
    applied += [est.update(HOME, np.zeros(3), None) for _ in range(50)]
    assert applied[0] == MAX_PAYLOAD_KG and np.all(np.abs(np.diff(applied)) <= 0.1 + 1e-12)
    assert applied[-1] == 0.0 and model.payload == 0.0
    est.reset()
    assert est.state().reason == "" and est.state().status == "estimating"


def test_a_non_finite_estimate_falls_back():
    model = NominalModel(TABLE1_MASSES)
    est = PayloadEstimator(model, RATE, ON)
    est.update(HOME, np.zeros(3), None)
    est.update(HOME, np.zeros(3), np.full(3, 1e308))  # finite input, overflowing residual products
    est.update(HOME, np.zeros(3), np.full(3, -1e308))
    assert "non-finite" in est.state().reason
    assert model.payload == 0.0


def test_a_pose_outside_the_workspace_falls_back_instead_of_raising():
    est = PayloadEstimator(NominalModel(TABLE1_MASSES), RATE, ON)
    est.update([0.0, 0.0, 0.0], np.zeros(3), None)  # on the vertical axis: phi undefined
    est.update([0.0, 0.0, 0.0], np.zeros(3), np.zeros(3))
    assert "the nominal model failed" in est.state().reason


def test_the_model_payload_moves_at_most_at_the_rate_limit():
    model = NominalModel(TABLE1_MASSES)
    s = PayloadEstimationSettings(enabled=True, max_rate_kg_s=200.0)
    est = PayloadEstimator(model, RATE, s)
    hold_at_rest(est, 4.0, 0)
    force = NominalModel(TABLE1_MASSES, payload=4.0).gravity(HOME)
    applied = [est.update(HOME, np.zeros(3), force) for _ in range(40)]
    assert np.max(np.diff([0.0] + applied)) <= 0.2 + 1e-12
    assert applied[19] == pytest.approx(4.0, abs=1e-3)  # 20 samples of 0.2 kg


def test_switched_off_it_leaves_the_nominal_payload():
    model = NominalModel(TABLE1_MASSES, payload=1.0)
    est = hold_at_rest(PayloadEstimator(model, RATE, PayloadEstimationSettings()), 4.0, 50)
    assert model.payload == 1.0 and est.state().status == "off"


def test_velocity_noise_widens_the_residual_and_slows_the_estimate():
    quiet = hold_at_rest(PayloadEstimator(NominalModel(TABLE1_MASSES), RATE, ON), 2.0, 3)
    noisy = hold_at_rest(PayloadEstimator(NominalModel(TABLE1_MASSES), RATE, ON, 0.005), 2.0, 3)
    assert noisy.state().std_kg > 2.0 * quiet.state().std_kg


def test_the_corrected_model_is_consistent_and_forwards_the_payload():
    base = NominalModel(TABLE1_MASSES)
    model = CorrectedModel(base)
    model.inertia_error_kg = np.array([-20.0, -10.0, -5.0])
    model.payload = 2.0
    assert base.payload == 2.0 and model.kinematics is base.kinematics
    q, qd, qdd = HOME + 0.005, np.array([0.1, -0.2, 0.05]), np.array([3.0, -2.0, 1.0])
    f = model.inverse_dynamics(q, qd, qdd)
    np.testing.assert_allclose(f, base.inverse_dynamics(q, qd, qdd) + model.inertia_error_kg * qdd)
    np.testing.assert_allclose(model.forward_dynamics(q, qd, f), qdd, rtol=1e-10)
    np.testing.assert_allclose(model.mass_matrix(q) @ qdd + base.bias(q, qd), f, rtol=1e-10)


def test_settings_validation_names_the_key():
    assert PayloadEstimationSettings.from_mapping({}) == PayloadEstimationSettings()
    with pytest.raises(ConfigError, match=r"controller\.payload_estimation\.enabled must be true or false"):
        PayloadEstimationSettings(enabled="yes")
    with pytest.raises(ConfigError, match=r"controller\.payload_estimation\.residual_std_N must be > 0"):
        PayloadEstimationSettings(residual_std_N=0.0)
    with pytest.raises(ConfigError, match=r"controller\.payload_estimation\.max_inertia_fraction must be < 1"):
        PayloadEstimationSettings(max_inertia_fraction=1.5)
    with pytest.raises(ConfigError, match=r"unknown key"):
        PayloadEstimationSettings.from_mapping({"gain": 1.0})
    with pytest.raises(ConfigError, match="NominalModel-like"):
        PayloadEstimator(object(), RATE)


def test_the_control_tick_updates_the_model_before_the_controller_with_the_force_applied_last():
    from pantograph_control.core.control_step import TrackingStep
    from pantograph_control.core.trajectories import Setpoint

    model = NominalModel(TABLE1_MASSES)
    seen = []

    class Controller:
        def reset(self, q, qd=None):
            pass

        def update(self, t, q, qd, desired):
            seen.append(("controller", model.payload))
            return model.gravity(q) + 1.0

    est = PayloadEstimator(model, RATE, ON)
    original = est.update
    est.update = lambda q, qd, f: (seen.append(("estimator", None if f is None else f.copy())), original(q, qd, f))[1]
    tick = TrackingStep(Controller(), payload_estimator=est)
    model.payload = 2.0
    tick.reset(HOME, np.zeros(3))
    assert model.payload == 0.0  # reset puts the model back on the nominal payload
    desired = Setpoint(HOME, np.zeros(3), np.zeros(3))
    f0 = tick.step(0.0, HOME, np.zeros(3), desired).force_N
    tick.step(T, HOME, np.zeros(3), desired)
    assert [s[0] for s in seen] == ["estimator", "controller"] * 2
    assert seen[0][1] is None  # no force before the first tick
    np.testing.assert_array_equal(seen[2][1], f0)  # then the force applied over the last period


def _control_loop_at_rest(payload_kg: float, enabled: bool):
    """A ControlLoop (the controller node's loop) holding HOME on the nominal plant carrying ``payload_kg``."""
    from pantograph_control.core.closed_loop import NominalSimulatedPlant
    from pantograph_control.core.control_loop import ControlLoop, build_controller_config
    from pantograph_control.core.settings import Settings
    from pantograph_control.core.setpoints import SetpointWindow

    document = {"controller": {"type": "ffopid", "payload_estimation": {"enabled": enabled}},
                "estimator": {"type": "kalman"}}
    loop = ControlLoop(build_controller_config(Settings.from_document(document)), hold_when_uncovered=False)
    n = 400
    loop.add_window(SetpointWindow(np.arange(n, dtype=np.int64) * 1_000_000, np.tile(HOME, (n, 1)),
                                   np.zeros((n, 3)), np.zeros((n, 3))))
    plant = NominalSimulatedPlant(NominalModel(TABLE1_MASSES, payload=payload_kg), RATE)
    plant.reset(HOME)
    return loop, plant, document


def _ticks(loop, plant, ks):
    for k in ks:
        out = loop.step(k * 1_000_000, *plant.measure())
        plant.step(out.force_N)


def test_the_controller_loop_estimates_reports_and_keeps_the_estimate_across_a_gain_change():
    from pantograph_control.core.control_loop import build_controller_config
    from pantograph_control.core.settings import Settings

    loop, plant, document = _control_loop_at_rest(2.0, enabled=True)
    # The observer's velocity (position noise 1e-9 m^2 assumed) weighs the residual down: ~0.2 s to converge.
    _ticks(loop, plant, range(300))
    state = loop.payload_estimate()
    assert state.estimate_kg == pytest.approx(2.0, abs=0.05) and loop.config.stack.model.payload == state.applied_kg
    assert loop.payload_report() == state.diagnostic_values() and state.status in ("estimating", "converged")
    # A gain change rebuilds the stack (new model, new estimator): the learnt payload carries over.
    document["controller"]["ffopid"] = {"Kp": [80.0] * 3}
    loop.reconfigure(build_controller_config(Settings.from_document(document)))
    _ticks(loop, plant, [300])
    assert loop.switches == 1 and loop.tracking_step.payload_estimator is loop.config.stack.payload_estimator
    assert loop.payload_estimate().estimate_kg == pytest.approx(2.0, abs=0.05)
    assert loop.config.stack.model.payload == pytest.approx(2.0, abs=0.05)  # the new controller's model carries it
    # The model-based observer was swapped with the stack: it predicts with that same model.
    assert loop.tracking_step.estimator is loop.config.stack.estimator and loop.tracking_step.estimator.model is loop.config.stack.model
    # Switched off: no estimate, status 'off', and the model keeps the nominal payload.
    off, plant_off, _ = _control_loop_at_rest(2.0, enabled=False)
    _ticks(off, plant_off, range(20))
    assert off.payload_estimate() is None and off.payload_report() == {"payload_estimation_status": "off"}
    assert off.config.stack.model.payload == 0.0


@pytest.mark.parametrize("rate_hz", [0, -1000.0, float("nan")])
def test_a_bad_rate_is_refused_with_a_config_error(rate_hz):
    with pytest.raises(ConfigError, match="rate_hz must be"):
        PayloadEstimator(NominalModel(TABLE1_MASSES), rate_hz, ON)
