"""Velocity estimation from noisy slider positions (pantograph_control/core/estimation.py)."""

import numpy as np
import pytest

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.parameter_file import read_parameter_file
from pantograph_control.core.estimation import (
    EstimatorSettings,
    FiniteDifference,
    DisturbanceObserver,
    KalmanVelocityEstimator,
    MeasuredVelocity,
    make_estimator,
)
from pantograph_control.core.kalman_gains import disturbance_gain, disturbance_transition, steady_state_gain

RATE = 1000.0
T = 1.0 / RATE
SIGMA = np.sqrt(1e-9)  # the paper's noise case [m]
AMP = np.array([0.01, 0.008, 0.012])  # slider amplitudes [m]
W = 20.0  # rad/s


def sinusoid(n):
    t = np.arange(n) * T
    s, c = np.sin(W * t)[:, None], np.cos(W * t)[:, None]
    return AMP * s, AMP * W * c, -AMP * W * W * s


def run(estimator, z, hints=None):
    out = []
    for k in range(len(z)):
        hint = None if hints is None or k == 0 else hints[k - 1]  # acceleration over the last period
        out.append(estimator.update(z[k], hint)[1])
    return np.array(out)


def kalata_gains(period_s, acceleration_noise_variance, position_noise_variance):
    """Kalata's closed-form steady-state ``(alpha, beta)`` of the white-noise-acceleration filter."""
    lam = np.sqrt(acceleration_noise_variance) * period_s**2 / np.sqrt(position_noise_variance)
    rho = (4.0 + lam - np.sqrt(8.0 * lam + lam * lam)) / 4.0
    alpha = 1.0 - rho * rho
    return alpha, 2.0 * (2.0 - alpha) - 4.0 * np.sqrt(1.0 - alpha)


@pytest.mark.parametrize("s_a2", [0.3, 10.0, 1e3])
def test_riccati_gain_equals_kalatas_closed_form(s_a2):
    L, P = steady_state_gain(T, s_a2, 1e-9)
    alpha, beta = kalata_gains(T, s_a2, 1e-9)
    assert L[0] == pytest.approx(alpha, rel=1e-9)
    assert L[1] * T == pytest.approx(beta, rel=1e-9)
    assert np.all(np.linalg.eigvalsh(P) > 0)


def test_frequency_response_matches_the_closed_form():
    """Noise-free sinusoid: steady state equals Im(H(e^{jwT}) A e^{jwkT}), H = (I - A_c z^-1)^-1 L."""
    est = KalmanVelocityEstimator(RATE, 1e-9, 10.0, use_acceleration_hint=False)
    n = 1500
    q, _, _ = sinusoid(n)
    qd_hat = run(est, q)
    F = np.array([[1.0, T], [0.0, 1.0]])
    Ac = (np.eye(2) - np.outer(est.gain, [1.0, 0.0])) @ F
    zinv = np.exp(-1j * W * T)
    H = np.linalg.solve(np.eye(2) - Ac * zinv, est.gain)
    k = np.arange(n)
    expected = np.imag(H[1] * np.exp(1j * W * T * k))[:, None] * AMP
    np.testing.assert_allclose(qd_hat[1000:], expected[1000:], atol=1e-9)


def test_rms_velocity_error_far_below_naive_differencing():
    n = 3000
    rng = np.random.default_rng(1)
    q, qd, qdd = sinusoid(n)
    z = q + rng.normal(0.0, SIGMA, q.shape)
    naive = run(FiniteDifference(RATE), z)
    rms = lambda x: float(np.sqrt(np.mean(x[500:] ** 2)))  # noqa: E731  after the transients
    rms_naive = rms(naive - qd)
    assert rms_naive == pytest.approx(np.sqrt(2.0) * SIGMA / T, rel=0.05)  # 0.045 m/s
    settings = EstimatorSettings(type="kalman")  # the YAML defaults, with the acceleration hint
    est = make_estimator(settings, RATE)
    est.reset(q[0], qd[0])
    err = run(est, z, qdd) - qd
    assert rms(err) < rms_naive / 10.0
    assert abs(np.mean(err[500:])) < 2e-4  # no bias
    assert np.max(np.abs(err[500:])) < 0.015  # bounded
    # Without the hint a faster filter is needed; it still beats differencing.
    fast = KalmanVelocityEstimator(RATE, 1e-9, 100.0, use_acceleration_hint=False)
    fast.reset(q[0], qd[0])
    err = run(fast, z) - qd
    assert rms(err) < rms_naive / 3.0
    assert abs(np.mean(err[500:])) < 1e-3


def test_lag_without_hint_is_the_closed_form_and_vanishes_with_it():
    n = 1500
    q, qd, qdd = sinusoid(n)
    slow = KalmanVelocityEstimator(RATE, 1e-9, 10.0, use_acceleration_hint=False)
    hinted = KalmanVelocityEstimator(RATE, 1e-9, 10.0, use_acceleration_hint=True)
    for est in (slow, hinted):
        est.reset(q[0], qd[0])
    lag_err = np.max(np.abs(run(slow, q)[1000:] - qd[1000:]), axis=0)
    hint_err = np.max(np.abs(run(hinted, q, qdd)[1000:] - qd[1000:]))
    # Error amplitude |H_qd(e^{jwT}) - jw| A from the filter's transfer function.
    F = np.array([[1.0, T], [0.0, 1.0]])
    Ac = (np.eye(2) - np.outer(slow.gain, [1.0, 0.0])) @ F
    H = np.linalg.solve(np.eye(2) - Ac * np.exp(-1j * W * T), slow.gain)
    np.testing.assert_allclose(lag_err, abs(H[1] - 1j * W) * AMP, rtol=2e-3)
    # Velocity amplitude is A w = 0.24 m/s on z: the lag costs 8 % of it at s_a^2 = 10.
    assert np.all(lag_err < 0.1 * AMP * W)
    # With the acceleration at the start of each period, only its variation within the
    # period is left (T^2/2 jerk per step): about 1 % of the lag.
    assert hint_err < 0.02 * np.max(lag_err)


@pytest.mark.parametrize("use_hint", [False, True])
def test_constant_velocity_is_tracked_without_steady_error(use_hint):
    est = KalmanVelocityEstimator(RATE, 1e-9, 10.0, use_acceleration_hint=use_hint)
    v = np.array([0.1, -0.05, 0.2])
    q0 = np.array([0.15, 0.0, 0.01])
    est.reset(q0)  # velocity starts at 0: the filter must converge onto v
    for k in range(2000):
        q_hat, qd_hat = est.update(q0 + v * k * T, np.zeros(3))
    np.testing.assert_allclose(qd_hat, v, atol=1e-9)
    np.testing.assert_allclose(q_hat, q0 + v * 1999 * T, atol=1e-12)


def test_constant_acceleration_with_hint_has_no_error():
    est = KalmanVelocityEstimator(RATE, 1e-9, 10.0, use_acceleration_hint=True)
    a = np.array([2.0, -1.0, 0.5])
    est.reset(np.zeros(3), np.zeros(3))
    for k in range(1, 200):
        _, qd_hat = est.update(0.5 * a * (k * T) ** 2, a)
    np.testing.assert_allclose(qd_hat, a * 199 * T, atol=1e-12)


def test_reset_restarts_from_the_given_state():
    est = KalmanVelocityEstimator(RATE)
    for k in range(50):
        est.update(np.full(3, 0.3) + 0.01 * k, None)  # some unrelated history
    q0, v0 = np.array([0.15, 0.01, -0.02]), np.array([0.05, 0.0, -0.1])
    est.reset(q0, v0)
    q_hat, qd_hat = est.update(q0 + v0 * T)  # a consistent measurement: no innovation
    np.testing.assert_allclose(q_hat, q0 + v0 * T, atol=1e-15)
    np.testing.assert_allclose(qd_hat, v0, atol=1e-12)
    diff = FiniteDifference(RATE)
    diff.reset(q0, v0)
    np.testing.assert_allclose(diff.update(q0)[1], v0)  # first sample after reset: the given velocity
    np.testing.assert_allclose(diff.update(q0 + 1e-4)[1], np.full(3, 0.1))


def test_measured_passes_through_and_needs_the_velocity():
    est = make_estimator(EstimatorSettings(type="measured"), RATE)
    assert isinstance(est, MeasuredVelocity)
    q, qd = est.update([0.1, 0.0, 0.0], None, qd_measured=[0.2, 0.0, 0.0])
    np.testing.assert_array_equal(qd, [0.2, 0.0, 0.0])
    with pytest.raises(ValueError, match="needs qd_measured"):
        est.update([0.1, 0.0, 0.0])


def test_settings_validation_and_yaml():
    assert EstimatorSettings.from_mapping(read_parameter_file("config/pantograph.yaml")["estimator"]) == EstimatorSettings()
    with pytest.raises(ConfigError, match=r"estimator\.type must be one of \['measured', 'difference', 'kalman', 'kalman_disturbance'\]"):
        EstimatorSettings(type="lowpass")
    with pytest.raises(ConfigError, match=r"estimator\.position_noise_variance_m2 must be > 0, got -1\.0"):
        EstimatorSettings(position_noise_variance_m2=-1.0)
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['noise'\] in section 'estimator'"):
        EstimatorSettings.from_mapping({"noise": 1.0})
    with pytest.raises(ConfigError, match=r"use_acceleration_hint must be true or false"):
        EstimatorSettings(use_acceleration_hint="yes")
    with pytest.raises(ConfigError, match=r"estimator\.disturbance_rate_noise_variance_m2_s6 must be > 0, got 0\.0"):
        EstimatorSettings(disturbance_rate_noise_variance_m2_s6=0.0)


# ---------------------------------------------------- the disturbance observer
def _steady_error(gain, n_states, a):
    """Closed-form steady estimation error ``e = x - x_hat`` for an unexplained constant acceleration ``a``.

    ``e+ = (I - L H)(F e + G a)`` with ``H = [1, 0, ...]``, so ``e = (I - (I - L H) F)^-1 (I - L H) G a``.
    """
    F = disturbance_transition(T)[:n_states, :n_states]
    G = np.array([0.5 * T * T, T, 0.0, 0.0])[:n_states]
    ImLH = np.eye(n_states) - np.outer(gain, np.eye(n_states)[0])
    return np.linalg.solve(np.eye(n_states) - ImLH @ F, ImLH @ G) * a


def test_disturbance_gain_is_a_stable_fixed_point_of_the_riccati_recursion():
    L, P = disturbance_gain(T, 10.0, 300.0, 1e-9)
    F = disturbance_transition(T)
    np.testing.assert_allclose(F @ F, disturbance_transition(2 * T), rtol=1e-15)  # exact in T
    G = np.array([[0.5 * T * T], [T], [0.0], [0.0]])
    Pm = F @ P @ F.T + 10.0 * (G @ G.T) + np.diag([0.0, 0.0, 0.0, 300.0])
    np.testing.assert_allclose(L, Pm[:, 0] / (Pm[0, 0] + 1e-9), rtol=1e-10)
    np.testing.assert_allclose(P, Pm - np.outer(L, Pm[0]), rtol=1e-8, atol=1e-30)
    A = (np.eye(4) - np.outer(L, np.eye(4)[0])) @ F
    assert np.max(np.abs(np.linalg.eigvals(A))) < 1.0
    assert np.all(L > 0)


@pytest.mark.parametrize("jerk", [0.0, 5.0])
def test_a_model_error_biases_the_plain_filter_but_not_the_disturbance_observer(jerk):
    """The prediction misses a constant acceleration (an unknown payload's weight), or a ramp (a too
    heavy model on an accelerating move): the plain filter keeps the closed-form velocity bias, the
    disturbance states absorb the error exactly."""
    a0 = np.array([1.5, -2.0, 0.5])  # [m/s^2], true acceleration at t = 0; the hint says 0
    j = jerk * np.array([1.0, 1.0, -1.0])  # [m/s^3]
    plain = KalmanVelocityEstimator(RATE, 1e-9, 10.0)
    observer = DisturbanceObserver(RATE, 1e-9, 10.0, disturbance_rate_noise_variance_m2_s6=300.0)
    n = 3000
    t = np.arange(n)[:, None] * T
    q, qd, qdd = 0.5 * a0 * t**2 + j * t**3 / 6.0, a0 * t + 0.5 * j * t**2, a0 + j * t
    for est in (plain, observer):
        est.reset(q[0], np.zeros(3))
        for k in range(1, n):
            q_hat, qd_hat = est.update(q[k], acceleration_hint=np.zeros(3))
        bias = qd[-1] - qd_hat
        if est is plain and jerk:
            assert np.all(np.abs(bias) > np.abs(_steady_error(est.gain, 2, 1.0)[1] * a0))  # grows with the ramp
        elif est is plain:
            np.testing.assert_allclose(bias, _steady_error(est.gain, 2, 1.0)[1] * a0, rtol=1e-6)
            assert np.all(np.abs(bias) > 1e-3)  # > 1 mm/s: the loop's Kd makes it > 10 N
        else:
            np.testing.assert_allclose(bias, 0.0, atol=1e-9)
    np.testing.assert_allclose(observer.disturbance_m_s2, qdd[-1], rtol=1e-9)


def test_disturbance_observer_is_built_from_the_settings_and_restarts_clean():
    from pantograph_control.core.dynamics import NominalModel

    model = NominalModel.from_settings(_loop_settings())
    est = make_estimator(EstimatorSettings(type="kalman_disturbance", disturbance_rate_noise_variance_m2_s6=200.0),
                         RATE, model=model)
    assert isinstance(est, DisturbanceObserver) and est.model is model
    np.testing.assert_allclose(est.gain, disturbance_gain(T, EstimatorSettings().acceleration_noise_variance_m2_s4, 200.0, 1e-9)[0])
    q0 = np.array([0.1487, 0.0031, 0.0])
    f = model.gravity(q0)
    est.reset(q0)
    sink = np.array([0.0, -0.2, 0.0])  # [m/s^2]: the plant sinks under the model's holding force
    n = 400
    for k in range(1, n):
        est.update(q0 + 0.5 * sink * (k * T) ** 2, applied_force_N=f)
    a_model = model.forward_dynamics(q0 + 0.5 * sink * (n * T) ** 2, sink * n * T, f)
    # within 10 %: d lags the model error, which changes along the path
    np.testing.assert_allclose(est.disturbance_m_s2, sink - a_model, rtol=0.1, atol=2e-3)
    est.reset(q0)
    np.testing.assert_array_equal(est.disturbance_m_s2, np.zeros(3))
    q_hat, qd_hat = est.update(q0, applied_force_N=f)  # at rest with the holding force: no innovation
    np.testing.assert_allclose(q_hat, q0, atol=1e-15)
    np.testing.assert_allclose(qd_hat, np.zeros(3), atol=1e-12)


# ------------------------------------------------- the estimator inside the loop
def _loop_settings():
    from pantograph_control.core.settings import load_settings

    return load_settings()


def test_default_gains_with_the_default_kalman_filter_are_stable_in_closed_loop():
    """Discrete linearised loop (coupled M(q), ZOH at 1 kHz, Kalman with the qdd_D hint, IPID law).

    The old per-axis tuning (Kd_i = 200 M_ii at home) put the fastest coupled mode of M^-1 Kd at
    371 rad/s, and the filter's lag made it unstable (spectral radius 1.0116: growth at 11.4 1/s,
    oscillation at 303 rad/s, as in the simulated repro). The loop now feeds the filter the force it
    applied (control_step.TrackingStep, a model-based observer), and the tuned defaults are stable
    with margin in that loop.
    """
    from pantograph_control.core.controllers import choi_gains
    from pantograph_control.core.dynamics import NominalModel
    from pantograph_control.tools.tuning import coupled_loop, spectral_radius

    s = _loop_settings()
    est = make_estimator(replace_type(s.estimator, "kalman"), s.rates.control_hz)
    model = NominalModel.from_settings(s)
    home, goal = [0.1487, 0.0031, 0.0], [0.95 / 5.75, 0.11 / 4.75, -0.1 / 4.75]
    old = choi_gains((190.6, 125.1, 87.4), 150.0, 25.0, 0.05)
    for q in (home, goal):
        M = model.mass_matrix(q)
        for name in ("ipid", "ffopid", "nric"):
            g = s.controller.gains(name)
            rho = spectral_radius(coupled_loop(M, g.Kd, g.Kp, g.Ki, T, est.gain, "model")[0])
            assert rho < 0.99
            for payload in (0.0, 4.0):  # a payload only slows the loop
                model.payload = payload
                Mp = model.mass_matrix(q)
                assert spectral_radius(coupled_loop(Mp, g.Kd, g.Kp, g.Ki, T, est.gain, "model")[0]) < 1.0
            model.payload = 0.0
        A_old = coupled_loop(M, old.Kd, old.Kp, old.Ki, T, est.gain, "desired")[0]
        assert spectral_radius(A_old) > 1.01  # the bug, reproduced by the linear analysis
        # The model-based observer (prediction with the applied force) also fixes it.
        assert spectral_radius(coupled_loop(M, old.Kd, old.Kp, old.Ki, T, est.gain, "model")[0]) < 0.99


def replace_type(settings, type_):
    from dataclasses import replace

    return replace(settings, type=type_)


@pytest.mark.parametrize("controller", ["ffopid", "ipid"])
def test_kalman_in_the_loop_quintic_then_hold_with_noise_stays_unsaturated(controller):
    """Quintic move (0.5 s) then 2.5 s hold, paper's noise, velocity from the default Kalman filter."""
    from pantograph_control.core.controllers import make_controller
    from pantograph_control.core.dynamics import NominalModel
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.closed_loop import NominalSimulatedPlant, run_closed_loop
    from pantograph_control.core.trajectories import make_trajectory

    s = _loop_settings()
    rate = s.rates.control_hz
    kin = PantographKinematics(s.geometry)
    model = NominalModel.from_settings(s)
    ctrl = make_controller(controller, s.controller, model, rate, s.actuators.force_limit_N)
    est = make_estimator(replace_type(s.estimator, "kalman"), rate, model=model)  # as the loop builds it
    traj = make_trajectory("quintic", s.trajectories, kin)
    plant = NominalSimulatedPlant(NominalModel.from_settings(s), rate, 1, SIGMA, seed=3)
    r = run_closed_loop(ctrl, traj, plant, rate, 3.0, est, kin)
    assert r.failure is None
    m = r.metrics
    assert m.saturation_fraction == 0.0
    assert np.all(m.peak_force_N < 0.5 * np.asarray(s.actuators.force_limit_N))
    err = np.linalg.norm(r.error_ee_m, axis=1)
    hold = r.t >= 1.5
    # Bounded, and no growth during the hold: the last second is no worse than the second before.
    assert m.max_error_m < (1e-3 if controller == "ffopid" else 4e-3)  # measured 0.62 / 2.7 mm
    assert np.max(err[r.t >= 2.0]) < 1.5 * np.max(err[hold & (r.t < 2.0)]) + 1e-5
    assert np.max(err[hold]) < 0.4e-3  # noise level on the hold (|E| ~ 5 x slider noise); was 2 mm


def test_model_based_prediction_uses_the_applied_force():
    """With a model and the applied force, the prediction is the model's acceleration."""
    from pantograph_control.core.dynamics import NominalModel

    s = _loop_settings()
    model = NominalModel.from_settings(s)
    est = make_estimator(EstimatorSettings(type="kalman"), RATE, model=model)
    q0, v0 = np.array([0.1487, 0.0031, 0.0]), np.array([0.02, -0.01, 0.03])
    f = np.array([300.0, -150.0, 50.0])
    est.reset(q0, v0)
    a = model.forward_dynamics(q0, v0, f)
    q_pred = q0 + T * v0 + 0.5 * T * T * a
    q_hat, qd_hat = est.update(q_pred, acceleration_hint=np.full(3, 99.0), applied_force_N=f)
    np.testing.assert_allclose(q_hat, q_pred, atol=1e-15)  # no innovation: the hint was ignored
    np.testing.assert_allclose(qd_hat, v0 + T * a, rtol=1e-12)
    # Without the force it falls back to the hint, without the model it ignores the force.
    est.reset(q0, v0)
    _, qd_hint = est.update(q_pred, acceleration_hint=np.zeros(3))
    assert not np.allclose(qd_hint, v0 + T * a)
    plain = make_estimator(EstimatorSettings(type="kalman"), RATE)
    plain.reset(q0, v0)
    np.testing.assert_allclose(plain.update(q0 + T * v0, applied_force_N=f)[1], v0, atol=1e-12)
    with pytest.raises(ConfigError, match="forward_dynamics"):
        KalmanVelocityEstimator(RATE, model=object())


def test_model_based_observer_keeps_the_old_fast_gains_stable():
    """The old defaults (fastest mode 371 rad/s), FFOPID, exact nominal plant, 2 s hold after a quintic:
    with the model-based prediction the loop stays unsaturated (with the qdd_D hint it saturated)."""
    from pantograph_control.core.controllers import ControllerSettings, choi_gains, make_controller
    from pantograph_control.core.dynamics import NominalModel
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.closed_loop import NominalSimulatedPlant
    from pantograph_control.core.trajectories import make_trajectory

    s = _loop_settings()
    old = choi_gains((190.6, 125.1, 87.4), 150.0, 25.0, 0.05, key="controller.ffopid")
    cs = ControllerSettings(ffopid=old)
    model = NominalModel.from_settings(s)
    kin = PantographKinematics(s.geometry)
    traj = make_trajectory("quintic", s.trajectories, kin)
    ctrl = make_controller("ffopid", cs, model, RATE, s.actuators.force_limit_N)
    est = make_estimator(EstimatorSettings(type="kalman"), RATE, model=model)
    plant = NominalSimulatedPlant(NominalModel.from_settings(s), RATE, 1, SIGMA, seed=1)
    d = traj.sample(0.0)
    plant.reset(d.q_m)
    q, qd = plant.measure()
    est.reset(q, qd)
    ctrl.reset(q, qd)
    f_prev, peak, err = None, 0.0, []
    for k in range(2000):
        t = k * T
        q, qd = plant.measure()
        q_c, qd_c = est.update(q, applied_force_N=f_prev)
        d = traj.sample(t)
        f = ctrl.update(t, q_c, qd_c, d)
        peak = max(peak, float(np.max(np.abs(f))))
        err.append(np.max(np.abs(plant.true_state()[0] - d.q_m)))
        plant.step(f)
        f_prev = f
    assert peak < 0.6 * 1500.0
    assert max(err[1000:]) < 5 * SIGMA  # noise level, no oscillation


def test_in_the_loop_the_disturbance_observer_removes_the_unknown_payloads_bias():
    """FFOPID on the nominal plant carrying 4 kg that its model (and the observer's) does not know, paper's
    noise: with the disturbance states the error is close to that of the true velocity, not twice it (the
    shipped observer is slow enough for the noise bound of the tuning, so 1.21x over this first second)."""
    from pantograph_control.core.controllers import make_controller
    from pantograph_control.core.dynamics import NominalModel
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.closed_loop import NominalSimulatedPlant, run_closed_loop
    from pantograph_control.core.trajectories import make_trajectory

    s = _loop_settings()
    kin = PantographKinematics(s.geometry)
    traj = make_trajectory("sine_20", s.trajectories, kin)
    error = {}
    for type_ in ("measured", "kalman", "kalman_disturbance"):
        model = NominalModel.from_settings(s)
        ctrl = make_controller("ffopid", s.controller, model, RATE, s.actuators.force_limit_N)
        est = make_estimator(EstimatorSettings(type=type_), RATE, model=model)
        plant = NominalSimulatedPlant(NominalModel(s.nominal_masses, payload=4.0), RATE, 1, SIGMA, seed=2)
        r = run_closed_loop(ctrl, traj, plant, RATE, 1.0, est, kin)
        assert r.failure is None and r.metrics.saturation_fraction == 0.0
        error[type_] = r.metrics.max_error_m
    assert error["kalman"] > 1.5 * error["measured"]  # the biased observer
    assert error["kalman_disturbance"] < 1.25 * error["measured"]
    assert error["kalman_disturbance"] < 0.5 * error["kalman"]


def _cold_start_observer(std):
    return DisturbanceObserver(RATE, 1e-9, 2.0, disturbance_rate_noise_variance_m2_s6=30.0,
                               cold_start_disturbance_std_m_s2=std)


def test_cold_start_gain_follows_the_riccati_recursion_from_one_raw_sample_to_the_steady_state_gain():
    """After a reset the gain is the time-varying Kalman gain from the cold start's covariance (position
    one raw sample, disturbance less known than in steady state), then exactly the steady-state gain."""
    est = _cold_start_observer(1.5)
    steady = est.steady_gain.copy()
    np.testing.assert_array_equal(est.gain, steady)  # before the first sample: what the tuning analyses
    F = disturbance_transition(T)
    G = np.array([[0.5 * T * T], [T], [0.0], [0.0]])
    Q = 2.0 * (G @ G.T) + np.diag([0.0, 0.0, 0.0, 30.0])
    P = est.covariance.copy()
    P[0, :] = P[:, 0] = 0.0
    P[0, 0], P[2, 2] = 1e-9, P[2, 2] + 1.5**2
    first = None
    for k in range(1000):
        Pm = F @ P @ F.T + Q
        L = Pm[:, 0] / (Pm[0, 0] + 1e-9)
        P = Pm - np.outer(L, Pm[0, :])
        est.update(np.zeros(3), acceleration_hint=np.zeros(3))
        first = est.gain.copy() if first is None else first
        if np.array_equal(est.gain, steady):
            break
        np.testing.assert_allclose(est.gain, L, rtol=1e-12)
    assert 10 < k < 500, k  # a transient of tens of samples, not a second filter
    assert first[0] > steady[0]  # the first sample is one raw measurement: the next ones weigh more
    assert first[1] < steady[1] and first[2] < steady[2]  # the velocity (known at the reset) and d rise later
    for _ in range(5):
        est.update(np.zeros(3), acceleration_hint=np.zeros(3))
        np.testing.assert_array_equal(est.gain, steady)
    est.reset(np.zeros(3))
    est.update(np.zeros(3), acceleration_hint=np.zeros(3))
    np.testing.assert_array_equal(est.gain, first)  # every reset is a cold start


def test_without_a_cold_start_prior_the_observer_keeps_its_steady_state_gain():
    est = _cold_start_observer(None)
    est.reset(np.zeros(3))
    for _ in range(20):
        est.update(SIGMA * np.ones(3), acceleration_hint=np.zeros(3))
        np.testing.assert_array_equal(est.gain, est.steady_gain)


def test_cold_start_finds_an_unknown_initial_disturbance_sooner():
    """A weight the model does not know (a constant unexplained acceleration from t = 0), noisy positions:
    over 200 noise draws the cold start's disturbance estimate is closer to it during the first 60 ms."""
    rng = np.random.default_rng(7)
    a0 = np.array([0.5, -1.5, 0.8])  # [m/s^2]
    n = 60
    t = np.arange(n)[:, None] * T
    q = 0.5 * a0 * t**2
    error = {}
    for std in (None, 1.5):
        e = []
        for _ in range(200):
            z = q + SIGMA * rng.standard_normal((n, 3))
            est = _cold_start_observer(std)
            est.reset(z[0])
            for k in range(n):
                est.update(z[k], acceleration_hint=np.zeros(3))
                e.append(est.disturbance_m_s2 - a0)
        error[std] = float(np.sqrt(np.mean(np.square(e))))
    assert error[1.5] < 0.95 * error[None], error


def test_make_estimator_passes_the_cold_start_prior():
    est = make_estimator(EstimatorSettings(type="kalman_disturbance", cold_start_disturbance_std_m_s2=0.0), RATE)
    assert est._cold_start_P is not None and est._cold_start_P[0, 0] == EstimatorSettings().position_noise_variance_m2
    with pytest.raises(ConfigError, match="cold_start_disturbance_std_m_s2"):
        EstimatorSettings(cold_start_disturbance_std_m_s2=-1.0)


@pytest.mark.parametrize("estimator", [FiniteDifference, KalmanVelocityEstimator, DisturbanceObserver])
@pytest.mark.parametrize("rate_hz, message", [(0, "rate_hz must be > 0, got 0.0"),
                                              (-1000.0, "rate_hz must be > 0, got -1000.0"),
                                              (float("nan"), "rate_hz must be finite")])
def test_a_bad_rate_is_refused_with_a_config_error(estimator, rate_hz, message):
    with pytest.raises(ConfigError, match=message):
        estimator(rate_hz)


def test_make_estimator_refuses_an_unknown_type():
    settings = EstimatorSettings()
    object.__setattr__(settings, "type", "kalman_disturbnce")  # past the schema, as a hand-built settings object
    with pytest.raises(ConfigError, match=r"estimator.type must be one of \['measured', .*got 'kalman_disturbnce'"):
        make_estimator(settings, RATE)
