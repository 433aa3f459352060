"""The one tuning procedure for IPID, FFOPID and NRIC (pantograph_control/tools/tuning/)."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pantograph_control.core.controllers import ControllerSettings, choi_gains, closed_loop_poles
from pantograph_control.core.dynamics import NominalModel
from pantograph_control.core.estimation import DisturbanceObserver, make_estimator
from pantograph_control.core.kalman_gains import disturbance_transition, steady_state_gain
from pantograph_control.core.settings import load_settings
from pantograph_control.core.parameter_file import read_parameter_file
from pantograph_control.tools.tuning import (
    TuningOptions,
    controller_section_yaml,
    coupled_loop,
    gain_margin,
    noise_force_rms,
    spectral_radius,
    tune,
)
from pantograph_control.tools.tuning.loops import mode_loop_matrix
from pantograph_control.tools.tuning.procedure import effective_masses

SETTINGS = load_settings()
T = 1.0 / SETTINGS.rates.control_hz
SIGMA = math.sqrt(SETTINGS.estimator.position_noise_variance_m2)
L_KALMAN, _ = steady_state_gain(
    T, SETTINGS.estimator.acceleration_noise_variance_m2_s4, SETTINGS.estimator.position_noise_variance_m2
)
L_OBSERVER = make_estimator(replace(SETTINGS.estimator, type="kalman_disturbance"), SETTINGS.rates.control_hz).gain
LIMIT = np.asarray(SETTINGS.actuators.force_limit_N, dtype=float)


@pytest.fixture(scope="module")
def report():
    return tune(SETTINGS)


@pytest.fixture(scope="module")
def exact_report():
    return tune(SETTINGS, TuningOptions(round_pole_rad_s=0.0, round_mass_kg=0.0))


def worst_mass_matrix(rep):
    return NominalModel.from_settings(SETTINGS).mass_matrix(rep.worst_pose_m)


# ------------------------------------------------------------ linear loops
def test_noise_force_rms_of_a_first_order_system_is_the_closed_form():
    """x+ = a x + n, u = x: var(u) = sigma^2 / (1 - a^2)."""
    a = 0.9
    rms = noise_force_rms(np.array([[a]]), np.array([[1.0]]), np.array([[1.0]]), np.array([[0.0]]), 2.0)
    assert rms[0] == pytest.approx(2.0 / math.sqrt(1.0 - a * a), rel=1e-12)


def test_discrete_mode_loop_tends_to_the_continuous_poles():
    """With measured velocity, the non-zero eigenvalues are exp(s_i T) + O(T^2), s_i the roots of
    s^3 + mu (s^2 + Kp s + Ki) (ZOH + trapezoidal integral)."""
    p, w = 115.0, 19.1
    g = choi_gains((1.0, 1.0, 1.0), p, w, gamma=10.0)
    mu = p + 2.0 * w
    for period in (1e-3, 1e-4):
        z = np.linalg.eigvals(mode_loop_matrix(mu, g.Kp[0], g.Ki[0], period, None, "measured"))
        s = np.log(z[np.abs(z) > 1e-9].astype(complex)) / period
        np.testing.assert_allclose(np.poly(np.sort_complex(s)), np.poly([-p, -w, -w]), rtol=30 * mu * period)


def test_coupled_loop_splits_into_the_modes_of_M_inv_Kd(report):
    """Same Kp, Ki and estimator on every axis: eig(coupled) = union over the modes mu_j."""
    M = worst_mass_matrix(report)
    g = report.settings.ffopid
    A, _, _, _ = coupled_loop(M, g.Kd, g.Kp, g.Ki, T, L_KALMAN, "desired")
    mus = np.linalg.eigvals(np.linalg.solve(M, np.diag(g.Kd))).real
    modes = np.concatenate([np.linalg.eigvals(mode_loop_matrix(mu, g.Kp[0], g.Ki[0], T, L_KALMAN, "desired")) for mu in mus])
    np.testing.assert_allclose(np.sort(np.abs(np.linalg.eigvals(A))), np.sort(np.abs(modes)), atol=1e-9)


def test_model_based_observer_separates_controller_and_estimator():
    """hint='model' with an exact model: eig = eig(measured-velocity loop) U eig((I - L H) F)."""
    g = choi_gains((190.6, 125.1, 87.4), 150.0, 25.0, 0.05)  # the old, too fast defaults
    mu = 371.0  # their fastest coupled mode
    z_model = np.linalg.eigvals(mode_loop_matrix(mu, g.Kp[0], g.Ki[0], T, L_KALMAN, "model"))
    z_meas = np.linalg.eigvals(mode_loop_matrix(mu, g.Kp[0], g.Ki[0], T, None, "measured"))
    F = np.array([[1.0, T], [0.0, 1.0]])
    z_est = np.linalg.eigvals((np.eye(2) - np.outer(L_KALMAN, [1.0, 0.0])) @ F)
    expected = np.concatenate([z_meas[np.abs(z_meas) > 1e-9], z_est])
    np.testing.assert_allclose(np.sort(np.abs(z_model))[-5:], np.sort(np.abs(expected)), rtol=1e-7)
    assert spectral_radius(mode_loop_matrix(mu, g.Kp[0], g.Ki[0], T, L_KALMAN, "desired")) > 1.0  # the bug


class _LinearModel:
    """``qdd = M^-1 f``: the perturbation loop's plant as the observer's model."""

    def __init__(self, M):
        self.Minv = np.linalg.inv(M)

    def forward_dynamics(self, q, qd, f):
        return self.Minv @ np.asarray(f, dtype=float)


def test_disturbance_observer_loop_is_the_observer_stepped_in_a_linear_loop(report):
    """coupled_loop with the 4-entry gain = DisturbanceObserver + the discrete IPID law on M qdd = u, sample for sample."""
    M = worst_mass_matrix(report)
    g = report.settings.ffopid
    A, B, C, D = coupled_loop(M, g.Kd, g.Kp, g.Ki, T, L_OBSERVER, "model")
    assert A.shape == (21, 21)
    est = SETTINGS.estimator
    observer = DisturbanceObserver(SETTINGS.rates.control_hz, est.position_noise_variance_m2,
                                   est.acceleration_noise_variance_m2_s4, True, model=_LinearModel(M),
                                   disturbance_rate_noise_variance_m2_s6=est.disturbance_rate_noise_variance_m2_s6)
    observer.reset(np.zeros(3))
    rng = np.random.default_rng(3)
    q, v = np.array([2e-4, -1e-4, 3e-4]), np.zeros(3)
    x = np.concatenate([q, v, np.zeros(15)])
    qh_prev, integral, u = np.zeros(3), np.zeros(3), np.zeros(3)
    Minv = np.linalg.inv(M)
    for _ in range(300):
        n = SIGMA * rng.standard_normal(3)
        qh, vh = observer.update(q + n, applied_force_N=u)
        integral = integral + 0.5 * T * (qh + qh_prev)
        u = -g.Kd * (vh + g.Kp * qh + g.Ki * integral)
        u_linear = C @ x + D @ n
        np.testing.assert_allclose(u, u_linear, rtol=1e-9, atol=1e-9 * np.max(np.abs(u)))
        x = A @ x + B @ n
        acc = Minv @ u
        q, v, qh_prev = q + T * v + 0.5 * T * T * acc, v + T * acc, qh
        np.testing.assert_allclose(x[:6], np.concatenate([q, v]), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(x[15:18], observer.disturbance_m_s2, rtol=1e-8, atol=1e-12)


def test_model_based_disturbance_observer_separates_controller_and_estimator(report):
    """With an exact model the disturbance observer's loop is the measured-velocity loop plus eig((I - L H) F)."""
    g = report.settings.ffopid
    mu = report.sliding_pole_rad_s + 2.0 * report.error_pole_rad_s
    z_model = np.linalg.eigvals(mode_loop_matrix(mu, g.Kp[0], g.Ki[0], T, L_OBSERVER, "model"))
    z_meas = np.linalg.eigvals(mode_loop_matrix(mu, g.Kp[0], g.Ki[0], T, None, "measured"))
    F = disturbance_transition(T)
    z_est = np.linalg.eigvals((np.eye(4) - np.outer(L_OBSERVER, [1.0, 0.0, 0.0, 0.0])) @ F)
    expected = np.concatenate([z_meas[np.abs(z_meas) > 1e-9], z_est])
    np.testing.assert_allclose(np.sort(np.abs(z_model))[-len(expected):], np.sort(np.abs(expected)), rtol=1e-6)


def test_the_disturbance_observer_passes_more_noise_than_the_kalman_filter(report):
    """Same settings: the bias states raise the velocity gain, so bound (d) is lower with them (docs/tuning.md)."""
    kalman = tune(SETTINGS, TuningOptions(observer_type="kalman"))
    assert report.options.observer_type == "kalman_disturbance"
    assert report.bounds_rad_s["noise"] < kalman.bounds_rad_s["noise"]
    assert report.bounds_rad_s["sampling"] == pytest.approx(kalman.bounds_rad_s["sampling"], rel=1e-6)  # separation


def test_the_shipped_observer_keeps_the_loop_stable_with_the_payload_unknown(report):
    """The report's mismatch check: 4 kg on the plant, none in the observer's model. A slower observer (s_a^2 = 1)
    allows a higher noise bound but fails it: why the shipped setting is s_a^2 = 2 (docs/tuning.md)."""
    assert report.payload_mismatch_radius < 1.0
    slower = replace(SETTINGS.estimator, acceleration_noise_variance_m2_s4=1.0)
    fast = tune(SETTINGS, estimator_settings=slower)
    assert fast.sliding_pole_rad_s > report.sliding_pole_rad_s and fast.payload_mismatch_radius > 1.0
    # The check is the spectral radius of coupled_loop with the loaded plant and the unloaded model.
    plant, loaded = NominalModel.from_settings(SETTINGS), NominalModel.from_settings(SETTINGS)
    loaded.payload = report.options.max_payload_kg
    q = report.worst_pose_m
    g = report.settings.ffopid
    A = coupled_loop(loaded.mass_matrix(q), g.Kd, g.Kp, g.Ki, T, L_OBSERVER, "model", M_model=plant.mass_matrix(q))[0]
    assert spectral_radius(A) <= report.payload_mismatch_radius + 1e-12


def test_noise_free_design_is_set_by_the_sampling_bound_and_shipped_as_the_overlay(report, tmp_path):
    """Exact positions: no noise force, bounds (c) and (d) do not limit p; config/noise_free.yaml is its output."""
    from pantograph_control.tools.tuning import main
    from pantograph_control.tools.tuning.overlays import NOISE_FREE_COMMAND, noise_free_overlay_yaml

    free = tune(SETTINGS, TuningOptions(position_noise=False))
    assert free.active == "sampling"
    assert free.bounds_rad_s["force"] == free.bounds_rad_s["noise"] == free.options.p_max_rad_s
    assert free.bounds_rad_s["sampling"] == pytest.approx(report.bounds_rad_s["sampling"], rel=1e-9)
    assert free.sliding_pole_rad_s > 2.0 * report.sliding_pole_rad_s
    assert np.all(np.asarray(free.noise_force_rms_N) == 0.0)
    text = noise_free_overlay_yaml(free)
    assert NOISE_FREE_COMMAND in text
    assert Path("config/noise_free.yaml").read_text(encoding="utf-8") == text
    path = tmp_path / "noise_free.yaml"
    assert main(["--write-noise-free-overlay", str(path)]) == 0
    assert path.read_text(encoding="utf-8") == text
    overlay = read_parameter_file(path)
    assert set(overlay) == {"controller"} and "type" not in overlay["controller"]
    assert ControllerSettings.from_mapping(overlay["controller"]) == free.settings
    with pytest.raises(ValueError, match="noise-free design"):
        noise_free_overlay_yaml(report)


def test_gain_margin_is_the_stability_boundary():
    g = choi_gains((1.0, 1.0, 1.0), 115.0, 19.1, gamma=10.0)
    mu = 115.0 + 2 * 19.1
    k = gain_margin(mu, g.Kp[0], g.Ki[0], T, L_KALMAN, "desired")
    assert 1.0 < k < 10.0
    assert spectral_radius(mode_loop_matrix(k * (1 - 1e-4) * mu, g.Kp[0], g.Ki[0], T, L_KALMAN, "desired")) < 1.0
    assert spectral_radius(mode_loop_matrix(k * (1 + 1e-4) * mu, g.Kp[0], g.Ki[0], T, L_KALMAN, "desired")) > 1.0


# --------------------------------------------------------------- procedure
def test_effective_masses_put_the_fastest_mode_at_the_design_speed():
    model = NominalModel.from_settings(SETTINGS)
    Ms = [model.mass_matrix(q) for q in ([0.1487, 0.0031, 0.0], [0.16, 0.016, -0.014], [0.138, 0.016, 0.018])]
    m_eff, lam, i = effective_masses(Ms)
    mu = [np.linalg.eigvals(np.linalg.solve(M, np.diag(m_eff))).real.max() for M in Ms]
    assert max(mu) == pytest.approx(1.0, rel=1e-12) and mu[i] == max(mu)
    np.testing.assert_allclose(m_eff * lam, np.max([np.diag(M) for M in Ms], axis=0), rtol=1e-12)


def test_fastest_mode_has_exactly_the_design_poles(exact_report):
    """Unrounded: at the worst pose one mode is (s + p)(s + w)^2; every other mode and pose is slower."""
    rep = exact_report
    p, w = rep.sliding_pole_rad_s, rep.error_pole_rad_s
    assert w == pytest.approx(p / 6.0, rel=1e-12)
    g = rep.settings.ffopid
    M = worst_mass_matrix(rep)
    mus = np.linalg.eigvals(np.linalg.solve(M, np.diag(g.Kd))).real
    assert mus.max() == pytest.approx(p + 2.0 * w, rel=1e-9)
    # The mode mu behaves as one axis of mass 1 and gain mu: Choi's closed form.
    np.testing.assert_allclose(np.poly(closed_loop_poles(1.0, mus.max(), g.Kp[0], g.Ki[0])), np.poly([-p, -w, -w]), rtol=1e-8)
    # Every pose along the trajectories is no faster (home pose and the quintic goal here).
    model = NominalModel.from_settings(SETTINGS)
    for q in ([0.1487, 0.0031, 0.0], [0.95 / 5.75, 0.11 / 4.75, -0.1 / 4.75]):
        assert np.linalg.eigvals(np.linalg.solve(model.mass_matrix(q), np.diag(g.Kd))).real.max() <= p + 2 * w + 1e-9


def test_each_bound_is_met_with_equality(report):
    rep, opt = report, report.options
    M = worst_mass_matrix(rep)
    ff = np.asarray(rep.feedforward_peak_N)

    def gains(p):
        return choi_gains(rep.effective_mass_kg, p, opt.error_to_sliding_ratio * p, opt.gamma)

    L = np.asarray(rep.estimator_gain)
    np.testing.assert_array_equal(L, L_OBSERVER)  # the disturbance observer of the noise case

    def sigma_f(p):
        g = gains(p)
        return noise_force_rms(*coupled_loop(M, g.Kd, g.Kp, g.Ki, T, L, opt.estimator_hint), SIGMA)

    def margin(p):
        g = gains(p)
        mu = np.linalg.eigvals(np.linalg.solve(M, np.diag(g.Kd))).real.max()
        return min(gain_margin(mu, g.Kp[0], g.Ki[0], T, L, opt.estimator_hint), gain_margin(mu, g.Kp[0], g.Ki[0], T, None, "measured"))

    b = rep.bounds_rad_s
    assert margin(b["sampling"]) == pytest.approx(opt.min_gain_margin, rel=1e-4)
    assert np.max(sigma_f(b["noise"]) / (opt.noise_force_fraction * LIMIT)) == pytest.approx(1.0, rel=1e-5)
    assert np.max((ff + opt.peak_factor * sigma_f(b["force"])) / LIMIT) == pytest.approx(1.0, rel=1e-5)
    assert rep.active == min(b, key=b.get)
    # The design is the active bound rounded down: every bound holds.
    p = rep.sliding_pole_rad_s
    assert b[rep.active] - opt.round_pole_rad_s < p <= b[rep.active]
    assert rep.gain_margin >= opt.min_gain_margin
    assert np.all(np.asarray(rep.noise_force_rms_N) <= opt.noise_force_fraction * LIMIT)
    assert np.all(ff + opt.peak_factor * np.asarray(rep.noise_force_rms_N) <= LIMIT)


def test_force_bound_uses_the_4kg_inverse_dynamics(report):
    """The force budget is the largest |ID_N| with the 4 kg payload along the trajectories."""
    ff = np.asarray(report.feedforward_peak_N)
    assert np.all(ff > 800.0) and np.all(ff < LIMIT)  # sine_20 at 4 kg needs ~0.9-1.06 kN


def test_same_rule_for_all_three_and_every_validation_passes(report):
    cs = report.settings
    for name in ("ipid", "ffopid", "nric"):
        g = cs.gains(name)
        assert g.K == cs.ffopid.K and g.Kp == cs.ffopid.Kp and g.Ki == cs.ffopid.Ki
        assert all(kp * kp > 2.0 * ki for kp, ki in zip(g.Kp, g.Ki))  # Choi
        assert all(k > 0.0 for k in g.K)
    w = report.error_pole_rad_s
    np.testing.assert_allclose(cs.nric.k1, (2.0 * w,) * 3)
    np.testing.assert_allclose(cs.nric.k2, (w * w,) * 3)
    cs.nric.check_rate(SETTINGS.rates.control_hz)
    assert ControllerSettings.from_mapping(cs.to_mapping()) == cs


def test_shipped_yaml_and_code_defaults_are_the_procedure_result(report, tmp_path):
    text = "/**:\n  ros__parameters:\n" + controller_section_yaml(report)
    path = tmp_path / "controller.yaml"
    path.write_text(text)
    generated = ControllerSettings.from_mapping(read_parameter_file(path)["controller"])
    shipped = ControllerSettings.from_mapping(read_parameter_file("config/pantograph.yaml")["controller"])
    assert generated == report.settings
    assert shipped == report.settings
    assert ControllerSettings() == report.settings  # gains.py defaults
    ref = choi_gains()
    assert ref.K == report.settings.ffopid.K and ref.Kp == report.settings.ffopid.Kp


def test_a_noisier_sensor_lowers_the_gains(report):
    noisy = replace(SETTINGS.estimator, position_noise_variance_m2=4.0 * SETTINGS.estimator.position_noise_variance_m2)
    base = report
    rep = tune(SETTINGS, estimator_settings=noisy)
    assert rep.bounds_rad_s["noise"] < base.bounds_rad_s["noise"]
    # With the model-based observer (the shipped loop) the filter does not move the sampling bound:
    # with an exact model, estimation and control separate. With the desired-acceleration hint it does.
    assert rep.bounds_rad_s["sampling"] == base.bounds_rad_s["sampling"]
    desired = TuningOptions(estimator_hint="desired")
    assert (tune(SETTINGS, desired, estimator_settings=noisy).bounds_rad_s["sampling"]
            != tune(SETTINGS, desired).bounds_rad_s["sampling"])


# ------------------------------------------------------------ loop delay (real time)
def test_delay_of_one_period_is_the_lockstep_loop(report):
    """d = 1 is the loop the shipped gains were tuned for: same matrices, same procedure result."""
    M = worst_mass_matrix(report)
    g = report.settings.ffopid
    for hint, gain in (("model", L_KALMAN), ("measured", None)):
        plain = coupled_loop(M, g.Kd, g.Kp, g.Ki, T, gain, hint)
        delayed = coupled_loop(M, g.Kd, g.Kp, g.Ki, T, gain, hint, delay_periods=1)
        for a, b in zip(plain, delayed):
            np.testing.assert_array_equal(a, b)
    assert tune(SETTINGS, TuningOptions(loop_delay_periods=1)).settings == report.settings


def test_delayed_loop_applies_the_force_d_minus_1_periods_later():
    """One axis, unit mass, measured velocity: an impulse of position error moves the plant only
    once the force computed from it reaches the plant, d - 1 periods after the sample."""
    g = choi_gains((1.0, 1.0, 1.0), 100.0, 16.0, gamma=10.0)
    for d in (1, 2, 4):
        A, _, _, _ = coupled_loop(np.eye(3), g.Kd, g.Kp, g.Ki, T, None, "measured", delay_periods=d)
        assert A.shape == (15 + 3 * (d - 1),) * 2
        x = np.zeros(A.shape[0])
        x[0] = 1e-3  # position error on x at sample 0
        velocities = []
        for _ in range(d + 1):
            x = A @ x
            velocities.append(x[3])
        # The first d - 1 periods coast at zero velocity; then the force acts.
        assert all(v == 0.0 for v in velocities[: d - 1]), (d, velocities)
        assert velocities[d - 1] < 0.0


def test_delay_lowers_the_sampling_bound_and_the_delay_gains_keep_their_margin(report):
    # d = 1 is the lockstep procedure (test_delay_of_one_period_is_the_lockstep_loop).
    reports = {1: report, **{d: tune(SETTINGS, TuningOptions(loop_delay_periods=d)) for d in (3, 8)}}
    sampling = [reports[d].bounds_rad_s["sampling"] for d in (1, 3, 8)]
    assert sampling[0] > sampling[1] > sampling[2]
    assert reports[8].active == "sampling"
    assert reports[8].gain_margin >= 2.0
    # The lockstep gains have no such margin with 8 periods of delay (they go unstable).
    rep1, rep8 = reports[1], reports[8]
    M = worst_mass_matrix(rep1)
    g1 = rep1.settings.ffopid
    mu = float(np.max(np.linalg.eigvals(np.linalg.solve(M, np.diag(g1.Kd))).real))
    assert gain_margin(mu, g1.Kp[0], g1.Ki[0], T, L_KALMAN, "model", delay_periods=8) < 1.0
    g8 = rep8.settings.ffopid
    A, _, _, _ = coupled_loop(M, g8.Kd, g8.Kp, g8.Ki, T, L_KALMAN, "model", delay_periods=8)
    assert spectral_radius(A) < 1.0


def test_shipped_realtime_overlay_is_designed_for_its_delay_with_the_plain_kalman_filter():
    """config/realtime.yaml: gains for d = realtime.design_delay_periods > 1, designed with ``--observer kalman``.

    The real-time nodes measure the velocity, and with the disturbance observer's states and 8 periods of delay the
    loop no longer separates. That the gains are the procedure's result for that command is
    test_realtime_gains.test_shipped_overlay_is_regenerated_by_the_command_in_its_header."""
    overlay = read_parameter_file("config/realtime.yaml")
    d = int(overlay["realtime"]["design_delay_periods"])
    assert d > 1 and overlay["realtime"]["trigger"] == "state"
    header = [line for line in Path("config/realtime.yaml").read_text(encoding="utf-8").splitlines()
              if "--write-overlay" in line]
    assert len(header) == 1 and f"--loop-delay-periods {d}" in header[0] and "--observer kalman" in header[0]


def test_overlay_parameters_flatten_to_ros_overrides():
    from pantograph_control.tools.tuning import overlay_parameters

    flat = overlay_parameters("config/realtime.yaml")
    assert flat["realtime.trigger"] == "state"
    assert flat["controller.ffopid.K"].startswith("[") and flat["controller.ffopid.K"].endswith("]")
    values = [float(x) for x in flat["controller.ffopid.K"].strip("[]").split(",")]
    overlay = read_parameter_file("config/realtime.yaml")
    assert values == overlay["controller"]["ffopid"]["K"]


def test_command_line_prints_the_delay_section(capsys):
    from pantograph_control.tools.tuning import main

    overlay = read_parameter_file("config/realtime.yaml")
    d = overlay["realtime"]["design_delay_periods"]
    assert main(["--loop-delay-periods", str(d), "--observer", "kalman", "--write-yaml"]) == 0
    out = capsys.readouterr().out
    assert repr(overlay["controller"]["ffopid"]["K"][0]) in out
