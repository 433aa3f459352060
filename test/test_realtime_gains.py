"""Real-time gains from the measured loop delay (tools/tuning/, tools/delay_study.py) and NRIC in real time."""

import json
import math
import shlex
from pathlib import Path
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from pantograph_control.core.controllers import ControllerSettings, make_controller
from pantograph_control.core.dynamics import NominalModel
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.settings import load_settings
from pantograph_control.core.parameter_file import read_parameter_file
from pantograph_control.core.trajectories import make_trajectory
from pantograph_control.core.perturbations import DelayedPlant
from pantograph_control.tools.delay_study import run_delayed, run_with_unanswered_states
from pantograph_control.tools.tuning import TuningOptions, main, spectral_radius, tune
from pantograph_control.tools.tuning.cli import delay_periods_from_latency, measured_latency_s
from pantograph_control.tools.tuning.loops import delay_margin_periods, mode_loop_matrix
from pantograph_control.tools.tuning.procedure import report_delay_margin

SETTINGS = load_settings()
T = SETTINGS.rates.control_period_s
OVERLAY = "config/realtime.yaml"


# ------------------------------------------------------------ the design delay
@pytest.mark.parametrize("latency_ms, d", [(0.0, 1), (0.3, 1), (1.0, 1), (1.01, 2), (2.0, 2), (7.5, 8)])
def test_a_latency_below_one_period_is_the_lockstep_loop(latency_ms, d):
    """The plant steps [t_k, t_k+1] at t_k+1 with the newest command: d = max(1, ceil(latency / T))."""
    assert delay_periods_from_latency(latency_ms * 1e-3, T) == d


@pytest.mark.parametrize("latency_s, period_s", [(-1e-3, T), (math.nan, T), (1e-3, 0.0)])
def test_a_bad_latency_or_period_is_refused(latency_s, period_s):
    with pytest.raises(ValueError, match="expected a latency"):
        delay_periods_from_latency(latency_s, period_s)


def _bench_result(tmp_path, runs):
    path = tmp_path / "realtime.json"
    path.write_text(json.dumps({"runs": runs}))
    return path


def test_the_delay_is_read_from_the_bench_result(tmp_path, capsys):
    path = _bench_result(tmp_path, {"composed": {"state_to_command_latency_here":
                                                 {"n": 10, "median_ms": 1.4, "p99_ms": 9.0, "max_ms": 30.0}}})
    assert measured_latency_s(path) == pytest.approx(1.4e-3)
    assert measured_latency_s(path, statistic="p99_ms") == pytest.approx(9.0e-3)
    out = tmp_path / "overlay.yaml"
    assert main(["--delay-from", str(path), "--write-overlay", str(out)]) == 0
    written = read_parameter_file(out)
    assert written["realtime"]["design_delay_periods"] == 2  # ceil(1.4 ms / 1 ms)
    expected = tune(SETTINGS, TuningOptions(loop_delay_periods=2)).settings
    assert ControllerSettings.from_mapping(written["controller"]).gains("nric") == expected.gains("nric")
    assert "state -> command median 1.400 ms" in out.read_text()


def test_a_bench_result_without_the_run_says_what_it_has(tmp_path):
    path = _bench_result(tmp_path, {"realtime": {"state_to_command_latency_here": {"n": 0}}})
    with pytest.raises(ValueError, match=r"no run 'composed'; it has \['realtime'\]"):
        measured_latency_s(path)
    with pytest.raises(ValueError, match="no state_to_command_latency_here.median_ms"):
        measured_latency_s(path, "realtime")


def test_delay_margin_is_the_last_stable_delay():
    """For the gains of each design delay d: stable at d (gain margin 2 there) and up to the margin, unstable after."""
    for d in (1, 2, 4):
        report = tune(SETTINGS, TuningOptions(loop_delay_periods=d))
        g = report.settings.ffopid
        mu = report.sliding_pole_rad_s + 2.0 * report.error_pole_rad_s
        margin = delay_margin_periods(mu, g.Kp[0], g.Ki[0], T, None, "measured")
        assert margin >= d
        assert spectral_radius(mode_loop_matrix(mu, g.Kp[0], g.Ki[0], T, None, "measured", margin)) < 1.0
        assert spectral_radius(mode_loop_matrix(mu, g.Kp[0], g.Ki[0], T, None, "measured", margin + 1)) >= 1.0
        assert report_delay_margin(report, T) <= margin


# ------------------------------------------------------------ the shipped overlay
@pytest.mark.parametrize("overlay", [OVERLAY, "config/realtime_composed.yaml", "config/realtime_500hz.yaml",
                                     "config/realtime_250hz.yaml", "config/realtime_composed_500hz.yaml",
                                     "config/realtime_composed_250hz.yaml"])
def test_shipped_overlay_is_regenerated_by_the_command_in_its_header(tmp_path, overlay):
    """Each real-time overlay (both layouts, 1000/500/250 Hz: pantograph_launch --check picks among them) is
    exactly what the command in its header writes."""
    text = Path(overlay).read_text(encoding="utf-8")
    line = next(ln for ln in text.splitlines() if "tools.tuning" in ln and "--write-overlay" in ln)
    args = shlex.split(line.lstrip("# ").split("  #")[0])[3:]  # after "python -m pantograph_control.tools.tuning"
    i = args.index("--write-overlay")
    out = tmp_path / "realtime.yaml"
    args[i + 1] = str(out)
    assert main(args) == 0
    assert out.read_text() == text


def test_a_loop_near_its_limit_gets_gains_within_1_5x_of_the_lockstep_gains():
    """Issue 10: with a state -> command median below 2 periods the design delay is at most 2 and the
    gains are within about 1.5x of the lockstep gains, for all three controllers."""
    d = delay_periods_from_latency(1.4e-3, T)
    realtime = tune(SETTINGS, TuningOptions(loop_delay_periods=d)).settings
    assert d <= 2
    for name in ("ipid", "ffopid", "nric"):
        lockstep, delayed = SETTINGS.controller.gains(name), realtime.gains(name)
        assert np.all(np.asarray(lockstep.K) / np.asarray(delayed.K) <= 1.5), name
        assert np.all(np.asarray(lockstep.Kp) / np.asarray(delayed.Kp) <= 1.5), name


# ------------------------------------------------------------ the delayed plant
class _Recorder:
    def __init__(self):
        self.forces = []

    def step(self, force):
        self.forces.append(float(force[0]))


def test_delayed_plant_applies_each_force_d_minus_1_periods_later():
    for d in (1, 2, 4):
        plant = _Recorder()
        delayed = DelayedPlant(plant, d)
        for k in range(6):
            delayed.step(np.array([k + 1.0, 0.0, 0.0]))
        # Until the first force has waited d - 1 periods, the plant holds it (a drive's first set-point).
        assert plant.forces == [1.0] * (d - 1) + [k + 1.0 for k in range(6 - d + 1)], d
    with pytest.raises(ValueError, match="integer >= 1"):
        DelayedPlant(_Recorder(), 0)


def test_delayed_plant_follows_a_delay_that_changes():
    plant = _Recorder()
    delayed = DelayedPlant(plant, lambda k: 1 if k < 3 else 3)
    for k in range(6):
        delayed.step(np.array([k + 1.0, 0.0, 0.0]))
    assert plant.forces == [1.0, 2.0, 3.0, 2.0, 3.0, 4.0]  # at once, then the force of step k - 2
    with pytest.raises(ValueError, match="integer >= 1"):
        DelayedPlant(_Recorder(), lambda k: 0).step(np.zeros(3))


@pytest.mark.slow
def test_ffopid_meets_the_real_time_target_at_a_design_delay_of_2_in_process():
    """Issue 10 target: FFOPID sine_2 0 kg max error <= 0.05 mm in real time (lockstep 0.014 mm), with the
    gains of a loop near its limit (d = 2) at their design delay."""
    d = 2
    settings = replace(SETTINGS, controller=tune(SETTINGS, TuningOptions(loop_delay_periods=d)).settings)
    error, failure = run_delayed(settings, "ffopid", "sine_2", 0.0, d)
    assert not failure and error <= 0.05e-3


# ------------------------------------------------------------ NRIC in real time
def _ramp(q0, v, t):
    return SimpleNamespace(q_m=q0 + v * t, qd_m_s=v.copy(), qdd_m_s2=np.zeros(3))


def _nric_and_start():
    kin = PantographKinematics(SETTINGS.geometry)
    q0 = make_trajectory("sine_2", SETTINGS.trajectories, kin).sample(0.0).q_m
    nric = make_controller("nric", SETTINGS.controller, NominalModel.from_settings(SETTINGS),
                           SETTINGS.rates.control_hz, SETTINGS.actuators.force_limit_N)
    return nric, np.asarray(q0, dtype=float)


def test_nric_internal_model_steps_to_the_state_time_over_unanswered_states():
    """Every other state unanswered (updates at t = 0, 2T, 4T, ...): on a ramp started on it, the
    internal model stays on the desired trajectory (exact integration), so NRIC is FFOPID."""
    nric, q0 = _nric_and_start()
    ffopid = make_controller("ffopid", SETTINGS.controller, NominalModel.from_settings(SETTINGS),
                             SETTINGS.rates.control_hz, SETTINGS.actuators.force_limit_N)
    v = np.array([0.02, -0.01, 0.01])
    robot = q0 + np.array([1e-4, -2e-4, 5e-5])
    nric.reset(robot, np.zeros(3))
    nric.set_internal_state(q0, v)
    ffopid.reset(robot, np.zeros(3))
    for k in range(0, 200, 2):
        t = k * T
        desired = _ramp(q0, v, t)
        q = robot + v * t
        np.testing.assert_allclose(nric.update(t, q, v, desired), ffopid.update(t, q, v, desired),
                                   rtol=1e-9, atol=1e-6)
        np.testing.assert_allclose(nric.internal_state[0], desired.q_m, atol=1e-12)


def test_a_counted_model_clock_lags_by_the_closed_form():
    """The explanation of NRIC's real-time error (docs/controllers.md): a model stepped one period per
    answered state, with a fraction phi of the states unanswered, lags a ramp of speed v by
    e_DN = k1 phi v / ((1 - phi) k2) (the internal loop qdd_N = qdd_D + k1 (qd_D - qd_N) + k2 (q_D - q_N)
    in the model's slower time). Emulated by giving the controller the count of updates as its time."""
    nric, q0 = _nric_and_start()
    g = SETTINGS.controller.nric
    k1, k2 = g.k1[0], g.k2[0]
    v = np.array([0.005, -0.003, 0.002])
    nric.reset(q0, v)
    phi = 0.5  # every other state unanswered
    for n in range(1500):  # n updates: true time 2 n T, model clock n T
        t_true = 2 * n * T
        nric.update(n * T, q0 + v * t_true, v, _ramp(q0, v, t_true))
    lag = (q0 + v * t_true) - nric.internal_state[0]  # the model is stepped at the start of an update
    np.testing.assert_allclose(lag, k1 * phi * v / ((1 - phi) * k2), rtol=0.05)


def test_nric_tracks_as_ffopid_with_one_state_in_eight_unanswered():
    """In-process with 12.5 % of the states unanswered (the shipped real-time loop missed 12.2 %):
    NRIC's error is FFOPID's, not the counted clock's millimetres."""
    errors = {c: run_with_unanswered_states(SETTINGS, c, "sine_2", 8, duration_s=0.6) for c in ("ffopid", "nric")}
    assert errors["nric"] <= 1.2 * errors["ffopid"] + 1e-7, errors


def test_a_long_gap_steps_the_model_at_most_one_over_k1():
    """A stall of 1000 periods without a reset: the model steps at most h = floor(1 / (T k1)) periods with
    b held (h k1 <= 1, inside the discrete loop's h k1 < 2), never the whole gap."""
    nric, q0 = _nric_and_start()
    v = np.array([0.005, -0.003, 0.002])
    nric.reset(q0, v)
    nric.set_internal_state(q0, v)
    nric.update(0.0, q0, v, _ramp(q0, v, 0.0))
    nric.update(1000 * T, q0, v, _ramp(q0, v, 1000 * T))
    h = math.floor(1.0 / (T * max(SETTINGS.controller.nric.k1))) * T
    np.testing.assert_allclose(nric.internal_state[0], q0 + v * h, atol=1e-12)
