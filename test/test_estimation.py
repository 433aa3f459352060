"""Velocity estimation from noisy slider positions (pantograph_control/estimation.py)."""

import numpy as np
import pytest

from pantograph_control.config import ConfigError, read_parameter_file
from pantograph_control.estimation import (
    EstimatorSettings,
    FiniteDifference,
    KalmanVelocityEstimator,
    MeasuredVelocity,
    kalata_gains,
    make_estimator,
    steady_state_gain,
)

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
    with pytest.raises(ConfigError, match=r"estimator\.type must be one of \['measured', 'difference', 'kalman'\]"):
        EstimatorSettings(type="lowpass")
    with pytest.raises(ConfigError, match=r"estimator\.position_noise_variance_m2 must be > 0, got -1\.0"):
        EstimatorSettings(position_noise_variance_m2=-1.0)
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['noise'\] in section 'estimator'"):
        EstimatorSettings.from_mapping({"noise": 1.0})
    with pytest.raises(ConfigError, match=r"use_acceleration_hint must be true or false"):
        EstimatorSettings(use_acceleration_hint="yes")
