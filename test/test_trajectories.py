"""Tests of pantograph_control.core.trajectories against closed-form and independent answers."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.settings import Geometry
from pantograph_control.core.parameter_file import read_parameter_file
from pantograph_control.core.kinematics import PantographKinematics, WorkspaceError
from pantograph_control.core.trajectories import (
    TRAJECTORIES,
    MultiSineSettings,
    PickAndPlaceSettings,
    QuinticSettings,
    Setpoint,
    TrajectorySettings,
    make_trajectory,
    quintic_blend,
)


@pytest.fixture(scope="module")
def kin():
    return PantographKinematics(Geometry())


@pytest.fixture(scope="module")
def settings():
    return TrajectorySettings()


def sample_ee(traj, t):
    """The end-effector state at global time ``t`` [s]: ``E_m`` [m], ``Ed_m_s`` [m/s], ``Edd_m_s2`` [m/s^2]."""
    E, Ed, Edd = (x[0] for x in traj.sample_ee_many([t]))
    return SimpleNamespace(E_m=E, Ed_m_s=Ed, Edd_m_s2=Edd)


def _all(kin, settings):
    return {name: make_trajectory(name, settings, kin) for name in list(TRAJECTORIES)}


# ------------------------------------------------------------------ settings
def test_yaml_section_matches_the_presets():
    document = read_parameter_file("config/pantograph.yaml")
    assert TrajectorySettings.from_mapping(document["trajectories"]) == TrajectorySettings()


def test_unknown_keys_and_bad_values_are_named():
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['bogus'\] in section 'trajectories.sine_20'"):
        TrajectorySettings.from_mapping({"sine_20": {"bogus": 1.0}})
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['sine_7'\]"):
        TrajectorySettings.from_mapping({"sine_7": {}})
    with pytest.raises(ConfigError, match=r"trajectories.sine_6.amplitude_y_m\[z\] must be a number, got 'a'"):
        TrajectorySettings.from_mapping({"sine_6": {"amplitude_y_m": [0.1, 0.1, "a"]}})
    with pytest.raises(ConfigError, match=r"trajectories.quintic.duration_s must be > 0, got -0.5"):
        TrajectorySettings.from_mapping({"quintic": {"duration_s": -0.5}})
    with pytest.raises(ConfigError, match=r"trajectories.pick_and_place.repetitions must be an integer >= 1"):
        TrajectorySettings.from_mapping({"pick_and_place": {"repetitions": 1.5}})
    with pytest.raises(ConfigError, match="frequency_ratios"):
        TrajectorySettings.from_mapping({"sine_2": {"frequency_ratios": [0.9, 0.5, 0.25]}})
    with pytest.raises(ConfigError, match="2 \\* ramp_s"):
        TrajectorySettings.from_mapping({"sine_2": {"ramp_s": 3.0}})


def test_partial_subsection_keeps_that_trajectorys_preset():
    s = TrajectorySettings.from_mapping({"sine_20": {"duration_s": 1.0}})
    assert s.sine_20.max_frequency_rad_s == 20.0 and s.sine_20.duration_s == 1.0


def test_unknown_name_lists_valid_names(kin, settings):
    with pytest.raises(ConfigError, match="unknown trajectory 'circle'; valid names are \\['quintic', 'sine_2'"):
        make_trajectory("circle", settings, kin)


# ----------------------------------------------------------- slider mapping
def test_slider_mapping_equals_kinematics_inverse(kin, settings):
    for name, traj in _all(kin, settings).items():
        for t in np.linspace(-0.1, traj.end_time_s + 0.1, 13):
            sp = traj.sample(t)
            E, Ed, Edd = (x[0] for x in traj.sample_ee_many([t]))
            assert isinstance(sp, Setpoint)
            np.testing.assert_allclose(sp.q_m, kin.inverse(E), rtol=0, atol=1e-15, err_msg=name)
            np.testing.assert_allclose(sp.qd_m_s, kin.velocity_inverse(Ed), atol=1e-15)
            np.testing.assert_allclose(sp.qdd_m_s2, kin.velocity_inverse(Edd), atol=1e-15)
        E_start = traj.sample_ee_many([traj.start_time_s - 1.0])[0][0]  # at rest at the start point
        np.testing.assert_allclose(traj.start.q_m, kin.inverse(E_start), atol=1e-15)


def test_setpoint_arrays_are_read_only(kin, settings):
    sp = make_trajectory("quintic", settings, kin).sample(0.2)
    with pytest.raises(ValueError):
        sp.q_m[0] = 1.0


# ------------------------------------------------------------- derivatives
@pytest.mark.parametrize("name", list(TRAJECTORIES))
def test_derivatives_match_central_differences(kin, settings, name):
    """Independent check: central differences of the analytic position and velocity."""
    traj = make_trajectory(name, settings, kin)
    t = np.linspace(0.0, traj.duration_s, 401)[1:-1]
    h = 1e-5
    E, Ed, Edd = traj.sample_ee_many(t)
    Ep, _, _ = traj.sample_ee_many(t + h)
    Em, _, _ = traj.sample_ee_many(t - h)
    # Velocity differences use a smaller step: the quintic pieces' jerk jumps where they join.
    hv = 1e-6
    _, Edp, _ = traj.sample_ee_many(t + hv)
    _, Edm, _ = traj.sample_ee_many(t - hv)
    scale_v = np.abs(Ed).max() + 1e-3
    scale_a = np.abs(Edd).max() + 1e-3
    np.testing.assert_allclose((Ep - Em) / (2 * h), Ed, atol=1e-6 * scale_v)
    np.testing.assert_allclose((Ep - 2 * E + Em) / h**2, Edd, atol=2e-3 * scale_a)
    np.testing.assert_allclose((Edp - Edm) / (2 * hv), Edd, atol=1e-4 * scale_a)


def test_quintic_law_closed_form():
    u = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    s, ds, d2s = quintic_blend(u)
    np.testing.assert_allclose(s, 10 * u**3 - 15 * u**4 + 6 * u**5, atol=1e-15)
    np.testing.assert_allclose(ds, [0.0, 30 * 0.0625 * 0.5625, 1.875, 30 * 0.5625 * 0.0625, 0.0], atol=1e-14)
    np.testing.assert_allclose(d2s, 60 * u - 180 * u**2 + 120 * u**3, atol=1e-13)
    # Jerk (eq. 47) by differentiating d2s: 60 - 360u + 360u^2, quadratic and continuous.
    h = 1e-6
    jerk = (quintic_blend(u[1:-1] + h)[2] - quintic_blend(u[1:-1] - h)[2]) / (2 * h)
    np.testing.assert_allclose(jerk, 60 - 360 * u[1:-1] + 360 * u[1:-1] ** 2, atol=1e-5)


# ------------------------------------------------------ boundary conditions
def test_quintic_is_rest_to_rest_between_the_yaml_points(kin, settings):
    traj = make_trajectory("quintic", settings, kin)
    assert traj.duration_s == 0.5
    for t, point in [(0.0, settings.quintic.start_m), (0.5, settings.quintic.goal_m)]:
        ee = sample_ee(traj, t)
        np.testing.assert_allclose(ee.E_m, point, atol=1e-15)
        np.testing.assert_allclose(ee.Ed_m_s, 0.0, atol=1e-15)
        np.testing.assert_allclose(ee.Edd_m_s2, 0.0, atol=1e-15)
    # Peak speed of the quintic, 1.875 |delta| / T, at mid-stroke.
    delta = np.subtract(settings.quintic.goal_m, settings.quintic.start_m)
    np.testing.assert_allclose(sample_ee(traj, 0.25).Ed_m_s, 1.875 * delta / 0.5, rtol=1e-14)
    # Holds at rest outside the motion.
    np.testing.assert_allclose(sample_ee(traj, -1.0).E_m, settings.quintic.start_m)
    np.testing.assert_allclose(sample_ee(traj, 7.0).E_m, settings.quintic.goal_m)
    assert not np.any(traj.sample(7.0).qd_m_s)


def test_start_time_delays_the_motion(kin, settings):
    late = make_trajectory("quintic", settings, kin, start_time_s=0.3)
    early = make_trajectory("quintic", settings, kin)
    assert late.end_time_s == pytest.approx(0.8)
    np.testing.assert_allclose(late.sample(0.3 + 0.1234).q_m, early.sample(0.1234).q_m, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(late.sample(0.2).q_m, early.start.q_m)


def test_repetitions_go_back_and_forth(kin):
    s = TrajectorySettings.from_mapping({"quintic": {"repetitions": 3}})
    traj = make_trajectory("quintic", s, kin)
    assert traj.duration_s == pytest.approx(1.5)
    np.testing.assert_allclose(sample_ee(traj, 1.0).E_m, s.quintic.start_m, atol=1e-15)
    np.testing.assert_allclose(sample_ee(traj, 1.5).E_m, s.quintic.goal_m, atol=1e-15)
    # The second stroke is the first one backwards in time.
    a, b = sample_ee(traj, 0.1), sample_ee(traj, 1.0 - 0.1)
    np.testing.assert_allclose(b.E_m, a.E_m, atol=1e-15)
    np.testing.assert_allclose(b.Ed_m_s, -a.Ed_m_s, atol=1e-15)
    np.testing.assert_allclose(b.Edd_m_s2, a.Edd_m_s2, atol=1e-15)


@pytest.mark.parametrize("name", ["sine_2", "sine_6", "sine_20"])
def test_sines_start_and_end_at_rest_on_the_center(kin, settings, name):
    traj = make_trajectory(name, settings, kin)
    center = getattr(settings, name).center_m
    for t in (0.0, traj.duration_s):
        ee = sample_ee(traj, t)
        np.testing.assert_allclose(ee.E_m, center, atol=1e-12)
        np.testing.assert_allclose(ee.Ed_m_s, 0.0, atol=1e-12)
        np.testing.assert_allclose(ee.Edd_m_s2, 0.0, atol=1e-12)
    # Continuity at the start: nothing jumps between t = 0- and t = 0+.
    E, Ed, Edd = traj.sample_ee_many([-1e-9, 1e-9])
    np.testing.assert_allclose(np.diff(Edd, axis=0), 0.0, atol=1e-6)


def test_sine_between_the_ramps_is_the_pure_sum_of_sines(kin, settings):
    st = settings.sine_20
    traj = make_trajectory("sine_20", settings, kin)
    t = 1.0
    expected = np.array(st.center_m) + st.amplitudes_m @ np.sin(st.frequencies_rad_s * t)
    np.testing.assert_allclose(sample_ee(traj, t).E_m, expected, atol=1e-15)
    np.testing.assert_allclose(st.frequencies_rad_s, [20.0, 10.0, 5.0])


@pytest.mark.parametrize("name, omega", [("sine_2", 2.0), ("sine_6", 6.0), ("sine_20", 20.0)])
def test_highest_frequency_content(kin, settings, name, omega):
    """Least-squares fit over the steady part recovers the amplitudes at omega, omega/2, omega/4 and nothing above."""
    traj = make_trajectory(name, settings, kin)
    st = getattr(settings, name)
    t = np.arange(st.ramp_s, st.duration_s - st.ramp_s, 1e-3)
    E, _, _ = traj.sample_ee_many(t)
    probe = np.array([omega, omega / 2, omega / 4, 1.5 * omega, 2.0 * omega])
    basis = np.hstack([np.ones((t.size, 1)), np.sin(np.outer(t, probe)), np.cos(np.outer(t, probe))])
    coef, *_ = np.linalg.lstsq(basis, E, rcond=None)
    sine = coef[1:6].T  # (axis, probe)
    np.testing.assert_allclose(sine[:, :3], st.amplitudes_m, atol=1e-9)
    np.testing.assert_allclose(sine[:, 3:], 0.0, atol=1e-9)
    # The motion covers at least one full period of its highest frequency at full amplitude.
    assert st.duration_s - 2 * st.ramp_s >= 2 * math.pi / omega


def test_pick_and_place_dimensions_and_continuity(kin, settings):
    st = settings.pick_and_place
    traj = make_trajectory("pick_and_place", settings, kin)
    assert traj.duration_s == 0.5
    t = np.linspace(0.0, 0.5, 50001)
    E, Ed, Edd = traj.sample_ee_many(t)
    rel = E - np.array(st.start_m)
    np.testing.assert_allclose(rel[:, 0], 0.0, atol=0)  # stays in the yz plane through the pick point
    assert rel[:, 1].max() == pytest.approx(0.025, abs=1e-12)  # 25 mm up
    assert rel[:, 1].min() == pytest.approx(0.0, abs=1e-15)
    assert rel[-1, 2] == pytest.approx(0.305, abs=1e-15)  # 305 mm across
    np.testing.assert_allclose(rel[-1, 1], 0.0, atol=1e-15)  # and 25 mm down again
    # Vertical ends: pure lift before the horizontal move starts, pure lowering after it ends.
    before = t < st.horizontal_start_s
    assert np.all(rel[before, 2] == 0.0) and np.all(rel[before, 1] > -1e-15)
    # Velocity and acceleration are continuous: no jump between neighbouring 10 us samples
    # bigger than the jerk bound allows (quintic jerk peak 60 L / T^3 per component).
    jerk_bound = 60 * max(st.lift_m / st.vertical_time_s**3, st.stroke_m / (0.5 - 2 * st.horizontal_start_s) ** 3)
    dt = t[1] - t[0]
    assert np.abs(np.diff(Edd, axis=0)).max() <= jerk_bound * dt * 1.001
    assert np.abs(np.diff(Ed, axis=0)).max() <= np.abs(Edd).max() * dt * 1.001
    for sp in (sample_ee(traj, 0.0), sample_ee(traj, 0.5)):
        np.testing.assert_allclose(sp.Ed_m_s, 0.0, atol=1e-15)
        np.testing.assert_allclose(sp.Edd_m_s2, 0.0, atol=1e-15)
    # The corner is rounded: at the peak of the lift the move across is under way.
    assert Ed[np.searchsorted(t, st.vertical_time_s), 2] > 0.1


def test_pick_and_place_return_stroke(kin):
    s = TrajectorySettings.from_mapping({"pick_and_place": {"repetitions": 2}})
    traj = make_trajectory("pick_and_place", s, kin)
    np.testing.assert_allclose(sample_ee(traj, 1.0).E_m, s.pick_and_place.start_m, atol=1e-15)
    E, Ed, Edd = traj.sample_ee_many(np.array([0.5 - 1e-7, 0.5 + 1e-7]))
    np.testing.assert_allclose(Ed, 0.0, atol=1e-9)


# ---------------------------------------------------------------- workspace
def test_default_trajectories_keep_a_reach_margin(kin, settings):
    for name, traj in _all(kin, settings).items():
        q, _, _ = traj.sample_many(np.arange(0.0, traj.duration_s + 1e-3, 1e-3))
        reach = np.linalg.norm(q, axis=1)
        assert reach.max() < 0.18, name  # limit 0.19 m
        assert q[:, 0].min() > 0.1, name


def test_out_of_range_amplitude_is_refused_with_time_and_limit(kin):
    s = TrajectorySettings.from_mapping({"sine_20": {"amplitude_x_m": [0.3, 0.03, 0.02]}})
    with pytest.raises(WorkspaceError) as info:
        make_trajectory("sine_20", s, kin)
    message = str(info.value)
    assert "trajectory 'sine_20' leaves the workspace at t = " in message
    assert "stretched-singularity limit 0.190000 m" in message
    assert "trajectories.sine_20" in message
    # The time reported is the first crossing: just before it the trajectory is inside.
    t_cross = float(message.split("at t = ")[1].split(" s")[0])
    assert 0.0 < t_cross < 2.0
    # Independent check of "first": the same motion, sampled directly, is inside 1 ms earlier.
    st = s.sine_20
    def reach(t):
        w = quintic_blend(t / st.ramp_s)[0]
        E = np.array(st.center_m) + w * (st.amplitudes_m @ np.sin(st.frequencies_rad_s * t))
        return np.linalg.norm(E / kin.magnification)
    assert reach(t_cross - 1e-3) <= 0.19 < reach(t_cross + 1e-3)


def test_pick_and_place_outside_workspace_is_refused(kin):
    s = TrajectorySettings.from_mapping({"pick_and_place": {"start_m": [1.2, -0.0145, -0.1525]}})
    with pytest.raises(WorkspaceError, match="at t = 0.000 s"):
        make_trajectory("pick_and_place", s, kin)


def test_settings_dataclasses_validate_standalone():
    with pytest.raises(ConfigError, match="trajectories.quintic.goal_m must have 3 entries"):
        QuinticSettings(goal_m=(1.0, 2.0))
    with pytest.raises(ConfigError, match="vertical_time_s must be <= duration_s / 2"):
        PickAndPlaceSettings(vertical_time_s=0.3)
    with pytest.raises(ConfigError, match="stroke_m must be nonzero"):
        PickAndPlaceSettings(stroke_m=0.0)
    with pytest.raises(ConfigError, match="max_frequency_rad_s must be > 0"):
        MultiSineSettings(max_frequency_rad_s=0.0)
