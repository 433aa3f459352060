"""The robustness study's parts: distributions, worlds, speed scaling, delay, statistics, store, CLI errors.

Millisecond tests; the real-cluster test (a killed worker, bit-for-bit against the local
pool) is test_robustness_cluster.py.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.settings import load_settings
from pantograph_control.core.parameter_file import read_parameter_file
from pantograph_control.core.trajectories import make_trajectory
from pantograph_control.tools.robustness import cli
from pantograph_control.tools.robustness.backends import DaskCluster, LocalPool, StudyError, batches_of, execute
from pantograph_control.tools.robustness.outputs import markdown, summarize, worst_samples
from pantograph_control.tools.robustness.sampling import (
    LINK_MASS_FIELDS,
    PAPER_TRAJECTORIES,
    Distribution,
    RobustnessSettings,
    draw_world,
)
from pantograph_control.tools.robustness.study import RESULT_FILE, SAMPLES_FILE, StudyPlan, run_study
from pantograph_control.core.perturbations import DelayedPlant, SpeedScaledTrajectory


# ------------------------------------------------------------------ distributions
def test_shipped_section_is_the_documented_default(config_file):
    assert RobustnessSettings.from_mapping(read_parameter_file(config_file)["robustness"]) == RobustnessSettings()


@pytest.mark.parametrize(
    "mapping, message",
    [
        ({"payload_kg": {"distribution": "normal", "low": 0.0, "high": 1.0}}, "robustness.payload_kg.distribution"),
        ({"payload_kg": {"distribution": "uniform", "low": 0.0, "high": 5.0}}, "[0, 4.0] kg"),
        ({"payload_kg": {"distribution": "uniform", "low": 2.0, "high": 1.0}}, "robustness.payload_kg.high must be >="),
        ({"payload_kg": {"distribution": "uniform", "low": 0.0}}, "needs both 'low' and 'high'"),
        ({"payload_kg": {"low": 0.0, "high": 1.0}}, "needs a 'distribution'"),
        ({"payload_kg": {"distribution": "uniform", "low": 0.0, "high": 1.0, "sigma": 1}}, "unknown key(s) ['sigma']"),
        ({"payload_kg": 2.0}, "robustness.payload_kg must be a mapping"),
        ({"delay_periods": {"distribution": "uniform", "low": 0.0, "high": 2.0}}, "robustness.delay_periods.distribution"),
        ({"delay_periods": {"distribution": "integers", "low": -1, "high": 2}}, "robustness.delay_periods"),
        ({"trajectory": {"distribution": "choice", "values": ["sine_99"]}}, "sine_99"),
        ({"trajectory": {"distribution": "choice", "values": []}}, "non-empty list"),
        ({"speed_scale": {"distribution": "uniform", "low": 0.0, "high": 1.0}}, "robustness.speed_scale must be > 0"),
        ({"link_mass_scale": {"distribution": "choice", "values": [1.0, -0.5]}}, "robustness.link_mass_scale"),
        ({"velocity_source": "magic"}, "robustness.velocity_source"),
        ({"duration_scale": 1.5}, "robustness.duration_scale must be in (0, 1]"),
        ({"samples": 10}, "unknown key(s) ['samples'] in section 'robustness'"),
    ],
)
def test_bad_sections_are_refused_naming_the_key(mapping, message):
    with pytest.raises(ConfigError) as info:
        RobustnessSettings.from_mapping(mapping)
    assert message in str(info.value)


def test_draws_stay_in_their_support_and_cover_it():
    rng = np.random.default_rng(0)
    integers = Distribution("integers", low=0, high=2)
    uniform = Distribution("uniform", low=0.8, high=1.2)
    choice = Distribution("choice", values=("a", "b"))
    ints = [integers.draw(rng) for _ in range(300)]
    floats = np.array([uniform.draw(rng) for _ in range(3000)])
    assert set(ints) == {0, 1, 2}  # both ends included
    assert floats.min() >= 0.8 and floats.max() < 1.2
    # mean of U[a, b] is (a + b) / 2, standard error (b - a) / sqrt(12 n)
    assert abs(floats.mean() - 1.0) < 4 * 0.4 / math.sqrt(12 * floats.size)
    assert {choice.draw(rng) for _ in range(50)} == {"a", "b"}


# ------------------------------------------------------------------------ worlds
def test_a_world_depends_on_seed_and_index_only():
    settings = RobustnessSettings()
    later = [draw_world(settings, 7, k) for k in (5, 2, 9)]
    assert draw_world(settings, 7, 2) == later[1]  # order of drawing does not matter
    assert draw_world(settings, 7, 2) != draw_world(settings, 8, 2)
    assert draw_world(settings, 7, 2) != draw_world(settings, 7, 3)
    world = later[0]
    assert set(world.link_mass_scale) == set(LINK_MASS_FIELDS) and len(LINK_MASS_FIELDS) == 12
    assert len(set(world.link_mass_scale.values())) == 12  # one draw per link
    assert world.trajectory in PAPER_TRAJECTORIES and 0.5 <= world.speed_scale < 1.5
    assert world.noise_variance_m2 in (0.0, 1e-9) and world.delay_periods in (0, 1, 2)
    json.dumps(world.parameters())  # JSON-able as recorded


def test_bad_seed_or_index_is_refused():
    with pytest.raises(ConfigError, match="seed must be an integer >= 0"):
        draw_world(RobustnessSettings(), -1, 0)
    with pytest.raises(ConfigError, match="sample must be an integer >= 0"):
        draw_world(RobustnessSettings(), 1, 1.5)


# --------------------------------------------------------------------- wrappers
@pytest.fixture(scope="module")
def settings(config_file):
    return load_settings(config_file)


@pytest.mark.parametrize("speed", [0.5, 1.37])
def test_speed_scaled_trajectory_is_the_same_path_in_scaled_time(settings, speed):
    base = make_trajectory("sine_6", settings.trajectories, PantographKinematics(settings.geometry))
    scaled = SpeedScaledTrajectory(base, speed)
    assert scaled.end_time_s == pytest.approx(base.end_time_s / speed)
    t = np.linspace(0.0, scaled.end_time_s, 401)
    q, qd, qdd = scaled.sample_many(t)
    q_base, qd_base, qdd_base = base.sample_many(t * speed)
    np.testing.assert_array_equal(q, q_base)
    np.testing.assert_allclose(qd, speed * qd_base, rtol=1e-12)
    np.testing.assert_allclose(qdd, speed**2 * qdd_base, rtol=1e-12)
    # chain rule against the scaled positions themselves: central differences of q_s
    h = 1e-5
    tm = t[1:-1]
    fd = (scaled.sample_many(tm + h)[0] - scaled.sample_many(tm - h)[0]) / (2 * h)
    np.testing.assert_allclose(fd, qd[1:-1], atol=1e-7)
    np.testing.assert_array_equal(scaled.sample(t[17]).q_m, q[17])


def test_speed_scale_must_be_positive(settings):
    base = make_trajectory("quintic", settings.trajectories, PantographKinematics(settings.geometry))
    with pytest.raises(ValueError, match="speed_scale must be a finite number > 0"):
        SpeedScaledTrajectory(base, 0.0)


class _RecordingPlant:
    control_period_s = 1e-3

    def __init__(self):
        self.applied = []

    def reset(self, q, qd=None):
        self.applied.clear()

    def step(self, force):
        self.applied.append(float(force[0]))


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_delay_line_applies_each_command_d_periods_late(delay):
    plant = _RecordingPlant()
    delayed = DelayedPlant(plant, delay + 1)  # a world's delay_periods: the periods after the hold
    delayed.reset(np.zeros(3))
    for k in range(6):
        delayed.step([float(k + 1), 0.0, 0.0])
    # tick k applies command k - d; before the first command is due, the first one is held
    assert plant.applied == [float(max(k - delay, 0) + 1) for k in range(6)]
    delayed.reset(np.zeros(3))  # a reset forgets what was pending
    delayed.step([9.0, 0.0, 0.0])
    assert plant.applied == [9.0]


# ------------------------------------------------------------------- statistics
def _record(sample, controller, error, status="ok"):
    return {"sample": sample, "controller": controller, "status": status, "reason": "" if status == "ok" else "x",
            "max_ee_error_m": error, "trajectory": "quintic", "speed_scale": 1.0, "payload_kg": 0.0,
            "noise_variance_m2": 0.0, "delay_periods": 0, "link_mass_scale": {"a": 1.0}}


def test_summary_counts_failures_as_infinite_errors():
    ff = [0.5e-3, 2e-3, 0.7e-3, None]
    ip = [0.9e-3, 1e-3, None, None]
    records = [_record(k, "ffopid", e, "ok" if e else "diverged") for k, e in enumerate(ff)]
    records += [_record(k, "ipid", e, "ok" if e else "workspace_left") for k, e in enumerate(ip)]
    summary = summarize(records, ["ipid", "ffopid"])
    ffopid = summary["controllers"]["ffopid"]
    assert ffopid["runs"] == 4 and ffopid["failures"] == {"diverged": 1}
    assert ffopid["p50_m"] == pytest.approx(np.percentile([0.5e-3, 2e-3, 0.7e-3], 50))
    assert ffopid["max_m"] == 2e-3
    assert ffopid["under_1mm"] == 2 / 4  # the failure counts in the denominator
    assert summary["controllers"]["ipid"]["failures"] == {"workspace_left": 2}
    # samples: 0 win, 1 loss, 2 win (ipid failed), 3 tie (both failed) -> 2.5 / 4
    assert summary["win_rate"] == {"ipid": 2.5 / 4}
    assert [runs[0]["sample"] for runs in worst_samples(records, 2)] == [2, 3]  # failures first, then by index
    text = markdown({"seed": 1, "controllers": ["ipid", "ffopid"], "velocity_source": "kalman", "duration_scale": 1.0,
                     "package_version": "0", "distributions": {}}, records, "DIR", plots=False)
    assert "| ffopid | 4 | 0.700 | 1.870 | 2.000 | 50.0 % | diverged 1 |" in text
    assert "--seed 1 --only 2 --config DIR/config.yaml" in text


# ---------------------------------------------------------------- study on disk
class _InlineBackend:
    """Tasks in a thread of this process (the study's code path without process start-up)."""

    name = "inline"

    def slots(self):
        return 1

    def executor(self):
        return cf.ThreadPoolExecutor(1)

    def describe(self):
        return "inline"

    def close(self):
        pass


def _tiny_plan(seed=4, samples=3):
    return StudyPlan(seed=seed, samples=samples, only=None, duration_scale=0.004, controllers=("ipid", "ffopid"))


@pytest.mark.timeout(60)
def test_resume_runs_only_the_missing_samples_and_gives_the_same_file(tmp_path, config_file):
    whole = run_study(tmp_path / "whole", _InlineBackend(), plan=_tiny_plan(), config_path=config_file,
                      progress=False, plots=False)
    assert whole.complete and whole.ran == 3
    reference = (tmp_path / "whole" / RESULT_FILE).read_bytes()

    cut = tmp_path / "cut"
    run_study(cut, _InlineBackend(), plan=_tiny_plan(), config_path=config_file, progress=False, plots=False)
    lines = (cut / SAMPLES_FILE).read_text().splitlines(keepends=True)
    (cut / SAMPLES_FILE).write_text(lines[0] + lines[2][:40])  # one sample lost, one torn mid-write
    (cut / RESULT_FILE).unlink()
    resumed = run_study(cut, _InlineBackend(), resume=True, progress=False, plots=False)
    assert resumed.ran == 2 and resumed.complete
    assert (cut / RESULT_FILE).read_bytes() == reference
    document = json.loads(reference)
    assert [(r["sample"], r["controller"]) for r in document["samples"]] == [
        (k, c) for k in range(3) for c in ("ipid", "ffopid")]
    assert document["meta"]["seed"] == 4 and document["meta"]["distributions"]["payload_kg"]["high"] == 4.0


@pytest.mark.timeout(60)
def test_only_reruns_exactly_the_worlds_of_the_whole_study(tmp_path, config_file):
    plan = _tiny_plan()
    run_study(tmp_path / "whole", _InlineBackend(), plan=plan, config_path=config_file, progress=False, plots=False)
    rerun = StudyPlan(seed=plan.seed, samples=3, only=(2, 1), duration_scale=plan.duration_scale,
                      controllers=plan.controllers)
    run_study(tmp_path / "rerun", _InlineBackend(), plan=rerun, config_path=config_file, progress=False, plots=False)
    whole = json.loads((tmp_path / "whole" / RESULT_FILE).read_text())["samples"]
    again = json.loads((tmp_path / "rerun" / RESULT_FILE).read_text())["samples"]
    assert again == [r for r in whole if r["sample"] in (1, 2)]


def test_an_existing_study_is_never_overwritten(tmp_path, config_file):
    run_study(tmp_path, _InlineBackend(), plan=_tiny_plan(samples=1), config_path=config_file, progress=False,
              plots=False)
    before = (tmp_path / SAMPLES_FILE).read_bytes()
    with pytest.raises(StudyError, match="already holds a study; complete it with --resume"):
        run_study(tmp_path, _InlineBackend(), plan=_tiny_plan(samples=1), config_path=config_file, progress=False)
    assert (tmp_path / SAMPLES_FILE).read_bytes() == before


def test_a_task_that_raises_is_recorded_for_each_of_its_samples():
    seen, failed = [], []

    def task(x, batch):
        if 3 in batch:
            raise RuntimeError("worker lost")
        return [x * k for k in batch]

    execute(_InlineBackend(), task, (10,), batches_of(range(5), 2), lambda b, r: seen.append(r),
            lambda b, reason: failed.append((b, reason)))
    assert sorted(seen) == [[0, 10], [40]]
    assert failed == [((2, 3), "task failed on the inline backend: RuntimeError: worker lost")]


def _die_once(marker: str, batch):
    """A task whose first call kills its worker process (as the kernel's OOM killer would)."""
    if not os.path.exists(marker):
        Path(marker).touch()
        os._exit(1)
    return list(batch)


def test_a_killed_local_worker_process_loses_no_task(tmp_path):
    seen = []
    execute(LocalPool(1), _die_once, (str(tmp_path / "died"),), batches_of(range(4), 1),
            lambda b, r: seen.append(r), lambda b, reason: pytest.fail(reason))
    assert (tmp_path / "died").exists() and sorted(seen) == [[0], [1], [2], [3]]


# --------------------------------------------------------------- bad input, CLI
@pytest.mark.parametrize(
    "argv, message",
    [
        (["--samples", "0", "--seed", "1"], "--samples must be an integer >= 1, got 0"),
        (["--samples", "-3", "--seed", "1"], "--samples must be an integer >= 1"),
        (["--samples", "2", "--seed", "-1"], "--seed must be an integer >= 0"),
        (["--samples", "2", "--seed", "1", "--duration-scale", "2"], "--duration-scale must be in (0, 1]"),
        (["--samples", "2", "--seed", "1", "--scheduler", "localhost:8786"], "tcp://HOST:PORT"),
        (["--samples", "2", "--seed", "1", "--jobs", "0"], "--jobs must be an integer >= 1"),
        (["--samples", "2", "--seed", "1", "--batch-size", "0"], "--batch-size must be an integer >= 1"),
    ],
)
def test_bad_input_is_an_error_before_any_work(tmp_path, capsys, argv, message):
    out = tmp_path / "study"
    assert cli.main(argv + ["--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_an_unknown_distribution_in_the_file_is_an_error_before_any_work(tmp_path, capsys, config_file):
    text = Path(config_file).read_text().replace('payload_kg: {distribution: "uniform"', 'payload_kg: {distribution: "gauss"')
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    out = tmp_path / "study"
    assert cli.main(["--samples", "2", "--seed", "1", "--config", str(bad), "--out", str(out), "--jobs", "1"]) == 2
    err = capsys.readouterr().err
    assert "robustness.payload_kg.distribution must be one of ['uniform', 'integers', 'choice'], got 'gauss'" in err
    assert not out.exists()


def test_an_unreachable_scheduler_is_an_error():
    with pytest.raises(StudyError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        DaskCluster("tcp://127.0.0.1:9", connect_timeout_s=0.5)


def test_the_experiment_cli_dispatches_the_subcommand(capsys):
    from pantograph_control.tools.experiment import main

    with pytest.raises(SystemExit) as info:
        main(["robustness", "--help"])
    assert info.value.code == 0
    assert "--scheduler" in capsys.readouterr().out


def test_the_help_offers_one_config_file_and_a_second_is_refused(tmp_path, capsys, config_file):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    assert "repeat to layer" not in capsys.readouterr().out
    out = tmp_path / "study"
    with pytest.raises(SystemExit) as info:
        cli.main(["--samples", "1", "--seed", "1", "--config", str(config_file), "--config", str(config_file),
                  "--out", str(out)])
    assert info.value.code == 2
    assert "takes one --config file" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("batch_size", [0, -2, 1.5, True])
def test_a_bad_batch_size_is_refused_not_turned_into_no_batches(batch_size):
    with pytest.raises(StudyError, match="batch size must be an integer >= 1"):
        batches_of(range(10), batch_size)


def test_resume_with_a_new_plan_is_refused_before_any_work(tmp_path):
    with pytest.raises(StudyError, match="resume takes the plan and config of the study directory"):
        run_study(tmp_path, LocalPool(1), config_path="config/pantograph.yaml", resume=True)
    assert not any(tmp_path.iterdir())


def test_an_unknown_commanded_motion_is_refused_naming_the_known_ones():
    from pantograph_control.tools.study.commanded import COMMANDS, commanded_motion

    with pytest.raises(ValueError, match="unknown commanded motion 'spin'; expected one of") as refused:
        commanded_motion(load_settings(), "spin")
    assert all(name in str(refused.value) for name in COMMANDS)
