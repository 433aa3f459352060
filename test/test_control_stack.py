"""The composition root and the loop's stack swap: one model everywhere, rebuilt off the tick (no ROS)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from pantograph_control.core.composition import build_control_stack
from pantograph_control.core.control_loop import ControlLoop, build_controller_config
from pantograph_control.core.settings import Settings
from pantograph_control.core.settings import load_settings
from pantograph_control.core.setpoints import SetpointWindow
from pantograph_control.nodes.parameters import load_defaults

PERIOD_NS = 1_000_000
Q0 = np.array([0.1487, 0.0031, 0.0])


def _document(controller: str, payload_kg: float = 0.0) -> dict:
    document = copy.deepcopy(load_defaults())
    document["controller"]["type"] = controller
    document["estimator"]["type"] = "kalman"  # the model-based observer: it holds a model too
    document["payload_kg"] = payload_kg
    return document


def _running_loop(controller: str, ticks: int = 50) -> ControlLoop:
    loop = ControlLoop(build_controller_config(Settings.from_document(_document(controller))), hold_when_uncovered=True)
    n = 1000
    loop.add_window(SetpointWindow(np.arange(n) * PERIOD_NS, np.tile(Q0, (n, 1)), np.zeros((n, 3)),
                                   np.zeros((n, 3))))
    for k in range(ticks):
        loop.step(k * PERIOD_NS, Q0, np.zeros(3))
    return loop


def _loop_models(loop: ControlLoop) -> list:
    """Every nominal model the running loop holds: its config's stack's, the running controller's and observer's."""
    return loop.config.stack.models() + [loop.tracking_step.controller.model, loop.tracking_step.estimator.model]


def test_stack_parts_share_one_model_with_the_settings_payload():
    settings = load_settings()
    stack = build_control_stack(settings, controller_type="nric", estimator_type="kalman", model_payload_kg=2.5)
    assert stack.controller.name == "nric" and stack.estimator.name == "kalman"
    models = stack.models()
    assert len(models) == 3 and all(model is stack.model for model in models)
    assert stack.model.payload == 2.5
    assert build_control_stack(settings, use_estimator=False).estimator is None
    assert build_control_stack(settings).model.payload == settings.payload_kg


def test_payload_estimator_updates_the_one_model_the_stack_shares():
    from pantograph_control.core.payload_estimation import CorrectedModel, PayloadEstimationSettings

    settings = load_settings()
    stack = build_control_stack(settings, controller_type="ffopid", estimator_type="kalman_disturbance",
                                payload_estimation=PayloadEstimationSettings(enabled=True))
    assert isinstance(stack.model, CorrectedModel) and stack.payload_estimator.model is stack.model
    models = stack.models()
    assert len(models) == 4 and all(model is stack.model for model in models)
    # The residual's noise includes the observer's velocity noise.
    assert stack.payload_estimator._velocity_increment_std == stack.estimator.velocity_increment_std_m_s > 0
    for off in (None, PayloadEstimationSettings(enabled=False)):
        plain = build_control_stack(settings, controller_type="ffopid", payload_estimation=off)
        assert plain.payload_estimator is None and not isinstance(plain.model, CorrectedModel)


@pytest.mark.parametrize("controller", ["ffopid", "nric"])
def test_payload_change_at_run_time_reaches_every_model_in_the_loop(controller):
    loop = _running_loop(controller)
    assert [model.payload for model in _loop_models(loop)] == [0.0] * 5
    before = loop.step(50 * PERIOD_NS, Q0, np.zeros(3)).force_N
    loop.reconfigure(build_controller_config(Settings.from_document(_document(controller, payload_kg=2.0))))
    after = loop.step(51 * PERIOD_NS, Q0, np.zeros(3)).force_N
    assert [model.payload for model in _loop_models(loop)] == [2.0] * 5
    # Bumpless: the new stack continues from the force applied last (the payload's weight then
    # enters through the feed-forward / internal model over the following ticks).
    assert np.abs(after - before).max() < 1.0, (before, after)


def test_swapped_observer_continues_from_the_last_estimate():
    loop = _running_loop("ffopid")
    old = loop.tracking_step.estimator
    loop.reconfigure(build_controller_config(Settings.from_document(_document("ffopid", payload_kg=1.0))))
    loop.step(50 * PERIOD_NS, Q0 + 1e-5, np.zeros(3))
    new = loop.tracking_step.estimator
    assert new is not old
    np.testing.assert_array_equal(new._q, old._q)
    np.testing.assert_array_equal(new._qd, old._qd)


def test_the_tick_that_swaps_the_stack_builds_nothing(monkeypatch):
    """A parameter change costs the tick only reference swaps: every builder is out of reach of the tick."""
    import pantograph_control.core.composition as composition
    import pantograph_control.core.controllers as controllers
    import pantograph_control.core.dynamics as dynamics
    import pantograph_control.core.estimation as estimation

    loop = _running_loop("nric")
    # The parameter callback's work.
    pending = build_controller_config(Settings.from_document(_document("nric", payload_kg=3.0)))

    def forbidden(*args, **kwargs):
        raise AssertionError("the control tick must not build a model, controller or estimator")

    monkeypatch.setattr(composition, "build_control_stack", forbidden)
    monkeypatch.setattr(controllers, "make_controller", forbidden)
    monkeypatch.setattr(estimation, "make_estimator", forbidden)
    monkeypatch.setattr(dynamics.NominalModel, "__init__", forbidden)
    loop.reconfigure(pending)
    assert loop.step(50 * PERIOD_NS, Q0, np.zeros(3)) is not None
    assert loop.config is pending and loop.tracking_step.controller is pending.stack.controller
    assert loop.tracking_step.estimator is pending.stack.estimator


def test_a_window_screened_outside_the_lock_merges_as_add_window_would():
    from pantograph_control.core.setpoints import ScreenedWindow, SetpointRefused

    direct, screened = _running_loop("ffopid", ticks=3), _running_loop("ffopid", ticks=3)
    n = 20
    window = SetpointWindow(3 * PERIOD_NS + np.arange(n) * PERIOD_NS, np.tile(Q0 + 2e-3, (n, 1)),
                            np.zeros((n, 3)), np.zeros((n, 3)))
    result = screened.screen(window)
    assert isinstance(result, ScreenedWindow) and result.refusal is None
    assert screened.setpoints.sample_floats(5 * PERIOD_NS)[0] == Q0.tolist()  # screening merged nothing
    direct.add_window(window)
    screened.add_window(result)
    for k in range(3, 10):
        a, b = direct.step(k * PERIOD_NS, Q0, np.zeros(3)), screened.step(k * PERIOD_NS, Q0, np.zeros(3))
        np.testing.assert_array_equal(a.force_N, b.force_N)
        np.testing.assert_array_equal(a.desired.q_m, b.desired.q_m)
    assert direct.rejoin.count == screened.rejoin.count == 1  # the 2 mm step is rejoined in both
    outside = SetpointWindow([0, PERIOD_NS], [[0.195, 0.0031, 0.0]] * 2, np.zeros((2, 3)), np.zeros((2, 3)))
    refused = screened.screen(outside)
    assert "stretched-singularity" in refused.refusal and screened.refused_windows == 0  # counted at the merge
    with pytest.raises(SetpointRefused, match="stretched-singularity"):
        screened.add_window(refused)
    assert screened.refused_windows == 1


def test_the_monitoring_figures_are_computed_when_read_and_equal_forward_kinematics():
    loop = _running_loop("nric", ticks=3)
    q = Q0 + np.array([1e-4, -2e-4, 3e-4])
    out = loop.step(3 * PERIOD_NS, q, np.zeros(3))
    assert "E_m" not in vars(out)  # not computed by the tick
    np.testing.assert_array_equal(out.E_m, loop.kinematics.forward(q))
    np.testing.assert_array_equal(out.E_desired_m, loop.kinematics.forward(out.desired.q_m))
    np.testing.assert_array_equal(out.error_m, out.E_desired_m - out.E_m)
    q[0] = 0.0  # the caller's array changes afterwards: the output keeps the tick's measurement
    assert out.E_m[0] != 0.0
