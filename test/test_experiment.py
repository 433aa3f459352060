"""The experiment's plan, records, schema, tables and plots; and nodes == in-process on one case."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from pantograph_control.core.controllers import CONTROLLERS
from pantograph_control.tools import study as ex
from pantograph_control.tools.study import demo, nodes, runners

#: Error scale of the synthetic runs per controller (1e-4 m times this).
SCALE = {"ffopid": 1, "ipid": 2, "nric": 3}
#: The package's files, loaded once for the module.
STUDY = ex.load_study_settings()


def synthetic_runner(case: ex.Case, study=None) -> ex.RunOutput:
    """A run with known numbers: error 1e-4 m * SCALE * (1 + payload / 4 kg), halved with payload estimation."""
    t = np.arange(0, 0.5001, 1e-3)
    scale = 1e-4 * SCALE[case.controller] * (1 + case.payload_kg / 4) * (0.5 if case.payload_estimation else 1.0)
    desired = np.column_stack([0.855 + 0.01 * np.sin(6 * t), -0.0145 + 0 * t, 0.02 * np.cos(6 * t)])
    error = np.column_stack([scale * np.ones_like(t), 0 * t, 0 * t])
    series = {"t_s": t, "ee_desired_m": desired, "ee_actual_m": desired - error,
              "force_N": np.column_stack([-165 + 0 * t, -198 + 0 * t, 10 * np.sin(20 * t)]),
              "q_m": (desired - error) / np.array([5.75, -4.75, -4.75])}
    if case.payload_estimation:  # the estimate converging on the true payload
        series["payload_estimate_kg"] = case.payload_kg * (1 - np.exp(-t / 0.05))
    if case.trajectory == "quintic" and case.controller == "nric" and case.payload_kg == 4.0:
        raise RuntimeError("synthetic failure")  # an exception must become an error record
    record = runners.record_from_series(case, series, backend="synthetic", status="ok", message="",
                                    gains={"K": [1.0, 2.0, 3.0]}, wall_time_s=0.01,
                                    force_limit_N=(1500.0, 1500.0, 1500.0), period_s=float(t[1] - t[0]),
                                    gains_source=(study or STUDY).gains_source(case))
    return ex.RunOutput(record, series)


def test_plan_covers_the_study():
    cases = ex.plan_cases()
    ids = [c.run_id for c in cases]
    noise_free, noisy = 3 * 5 * 2, 3 * 2 * 2  # Table 3 + pick-and-place; noise at 0 and 4 kg, two velocity sources
    plain = noise_free + noisy * ex.DEFAULT_SEEDS  # each noisy cell once per noise seed
    commanded = 3 * 2  # every controller, each commanded motion (waypoints, goal_0.1m)
    # + FFOPID and NRIC with payload estimation, + FFOPID's run-time payload change, plain and -pe
    assert len(ids) == len(set(ids)) == plain + plain * 2 // 3 + 2 + commanded
    seeded = [c for c in cases if c.noise_variance_m2 > 0]
    assert {c.noise_seed for c in seeded} == set(range(ex.DEFAULT_SEEDS))
    assert all(c.noise_seed is None for c in cases if c.noise_variance_m2 == 0)
    assert len(ex.plan_cases(seeds=3)) == len(cases) - noisy * 5 // 3 * (ex.DEFAULT_SEEDS - 3)
    with pytest.raises(ValueError, match="seeds"):
        ex.plan_cases(seeds=0)
    trajectory, at_s, payload_kg = ex.PAYLOAD_CHANGE
    changes = [c for c in cases if c.payload_change_s is not None]
    assert [c.run_id for c in changes] == [f"ffopid-{trajectory}-0to4kg-at2s", f"ffopid-{trajectory}-0to4kg-at2s-pe"]
    assert all(c.payload_change_s == at_s and c.payload_kg == payload_kg for c in changes)
    assert ex.paper_value(ex.load_paper_table(), changes[0]) is None  # not a Table 3 cell
    # The gains each row runs with: the noise-free design's overlay without noise, the file's with it
    # and for the commanded motions (as the nodes run them).
    assert {ex.gains_file(c) for c in cases if c.noise_variance_m2 == 0 and c.command is None} == {ex.NOISE_FREE_GAINS}
    assert {ex.gains_file(c) for c in cases if c.noise_variance_m2 > 0 or c.command is not None} == {None}
    moves = [c.run_id for c in cases if c.command is not None]
    assert moves == [f"{c}-commanded_{m}-0kg" for m in ("waypoints", "goal_0.1m") for c in CONTROLLERS]
    assert all(c.trajectory == "commanded" and not c.payload_estimation for c in cases if c.command)
    assert [c.run_id for c in ex.plan_cases(quick=True) if c.command] == moves
    for trajectory, command in (("commanded", None), ("sine_2", "goal_0.1m"), ("commanded", "wave")):
        with pytest.raises(ValueError, match="command"):
            ex.Case("ffopid", trajectory, 0.0, command=command)
    assert {c.controller for c in cases if c.payload_estimation} == {"ffopid", "nric"}
    assert "ffopid-pick_and_place-4kg-pe" in ids and "nric-sine_20-4kg-noise-kalman-pe-seed0" in ids
    assert len(ex.plan_cases(payload_estimation=False)) == plain + commanded
    assert ex.Case("ffopid", "sine_20", 0.0, 1e-9, "kalman", True, noise_seed=3).run_id == \
        "ffopid-sine_20-0kg-noise-kalman-pe-seed3"
    for trajectory in ex.TABLE3_TRAJECTORIES + ("pick_and_place",):
        for payload in (0.0, 4.0):
            for controller in CONTROLLERS:
                assert ex.Case(controller, trajectory, payload).run_id in ids
    assert "ffopid-sine_20-0kg-noise-kalman-seed9" in ids and "ffopid-sine_20-0kg-noise-plant-seed0" in ids
    quick = ex.plan_cases(quick=True)
    assert {c.velocity_source for c in quick} == {"plant", "kalman"}


def test_paper_table_matches_design_notes():
    table = ex.load_paper_table()
    assert table["sine_20"][4.0] == {"nric": 0.0079, "ipid": 0.0033, "ffopid": 0.0020}
    assert table["quintic"][0.0]["ffopid"] == pytest.approx(7.3e-4)
    assert table["pick_and_place"][4.0]["ffopid"] == pytest.approx(1e-4)
    assert ex.paper_value(table, ex.Case("ipid", "sine_2", 4.0)) == 0.0021
    assert ex.paper_value(table, ex.Case("ffopid", "sine_20", 0.0, 1e-9, "kalman")) is None


# The per-case figure groups of the full plan: every noise-free case and the first seed of each noisy cell, a -pe
# run beside its plain one; the synthetic nric-quintic-4kg fails and is left out of its figure.
PLAIN_AND_PE = ["ipid", "ffopid", "nric", "ffopid + payload est.", "nric + payload est."]
EXPECTED_FIGURE_GROUPS = {
    **{f"{t}-{p}kg": PLAIN_AND_PE for t in ("sine_2", "sine_6", "sine_20", "quintic", "pick_and_place")
       for p in (0, 4)},
    "quintic-4kg": ["ipid", "ffopid", "ffopid + payload est."],
    **{f"sine_20-{p}kg-noise-{v}": [label.replace(c, f"{c} ({v})") for label in PLAIN_AND_PE
                                     for c in ("ipid", "ffopid", "nric") if label.startswith(c)]
       for p in (0, 4) for v in ("plant", "kalman")},
    "sine_2-0to4kg-at2s": ["ffopid", "ffopid + payload est."],
    "sine_20-noise-compare": [f"{c} ({v})" for v in ("plant", "kalman") for _ in (0, 4)
                              for c in ("ipid", "ffopid", "nric")],
    **{f"commanded_{m}-0kg": ["ipid", "ffopid", "nric"] for m in ("waypoints", "goal_0.1m")},
}
# Drawn for real (the others are checked by what they are given): plotting itself is test_report's.
DRAWN_GROUPS = ("sine_20-noise-compare", "sine_2-0to4kg-at2s")


def test_run_write_and_validate(tmp_path, monkeypatch):
    from pantograph_control.tools import report

    cases = ex.plan_cases(seeds=2)
    records = ex.run_cases(cases, runner=synthetic_runner, jobs=2, out_dir=tmp_path, progress=False,
                           backend="synthetic")
    assert [r.run_id for r in records] == [c.run_id for c in cases]  # order kept across processes
    drawn, plot_runs = {}, report.plot_runs

    def plot_some(runs, out_dir, *, title=""):
        drawn[title] = [run.label for run in runs]
        return plot_runs(runs, out_dir, title=title) if title in DRAWN_GROUPS else {}

    monkeypatch.setattr(report, "plot_runs", plot_some)
    paths = ex.write_outputs(records, tmp_path, meta={"backend": "synthetic"})
    assert drawn == EXPECTED_FIGURE_GROUPS
    document = json.loads(paths["results_json"].read_text())
    ex.validate_results(document)
    assert len(document["runs"]) == len(cases)
    by_id = {r["run_id"]: r for r in document["runs"]}
    r = by_id["ipid-sine_6-4kg"]
    assert r["status"] == "ok"
    assert r["max_ee_error_m"] == pytest.approx(2e-4 * 2)
    assert r["rms_ee_error_m"] == pytest.approx(2e-4 * 2)
    assert r["peak_force_N"][:2] == [165.0, 198.0]
    assert r["paper_max_ee_error_m"] == 0.0020
    assert r["transient"]["window_s"] == ex.TRANSIENT_S
    assert by_id["nric-quintic-4kg"]["status"] == "error"
    assert "synthetic failure" in by_id["nric-quintic-4kg"]["message"]
    assert by_id["nric-quintic-4kg"]["max_ee_error_m"] is None  # NaN is not JSON

    text = paths["results_md"].read_text()
    # Table 3 side by side: paper and ours in one row, in mm.
    row = next(line for line in text.splitlines() if line.startswith("| sine_6 | 4 kg"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2:8] == ["4.800", "0.600", "2.000", "0.400", "0.660", "0.200"]
    # Beside them, the model-based controllers with the payload estimate (the -pe runs), in the paper's order.
    header = next(line for line in text.splitlines() if line.startswith("| trajectory | payload"))
    assert header.endswith("| NRIC ours + payload est. | FFOPID ours + payload est. |")
    assert cells[8:] == ["0.300", "0.100"]
    assert by_id["ffopid-sine_6-4kg-pe"]["payload_estimation"] is True
    assert by_id["ffopid-sine_6-4kg"]["payload_estimation"] is False
    assert (tmp_path / "payload_estimate.png").stat().st_size > 5000 and "(payload_estimate.png)" in text
    assert "nric-quintic-4kg: error" in text
    # The gains beside the ranking: one row per design and controller with the values the runs used.
    gains_rows = {tuple(cell.strip() for cell in line.split("|")[1:4]): line
                  for line in text.split("## Gains used")[1].split("## Every run")[0].splitlines()
                  if line.startswith("| ") and not line.startswith("| gains")}
    assert set(gains_rows) == {(label, source, c) for c in CONTROLLERS for label, source in (
        ("noise-free", "config/pantograph.yaml + config/noise_free.yaml"), ("noisy", "config/pantograph.yaml"))}
    assert "| K |" in text and "| nric | 1 / 2 / 3 |" in gains_rows[("noisy", "config/pantograph.yaml", "nric")]
    assert by_id["ipid-sine_6-4kg"]["gains_file"] == "config/pantograph.yaml + config/noise_free.yaml"
    assert by_id["ipid-sine_20-4kg-noise-kalman-seed1"]["gains_file"] == "config/pantograph.yaml"
    assert by_id["ipid-sine_20-4kg-noise-kalman-seed1"]["cell_id"] == "ipid-sine_20-4kg-noise-kalman"
    assert by_id["ipid-sine_20-4kg-noise-kalman-seed1"]["noise_seed"] == 1 and r["noise_seed"] is None
    every_run = text.split("## Every run")[1]
    assert "| ipid-sine_6-4kg | noise-free | ok |" in every_run
    assert "| ipid-sine_20-4kg-noise-kalman-seed0 | noisy | ok |" in every_run
    # The noise case as statistics over its seeds, each -pe cell paired with its plain cell on the same seed.
    noise = text.split("## The noise case over noise seeds")[1].split("## Run-time payload change")[0]
    assert "| ffopid-sine_20-4kg-noise-kalman | 2 | 0.200 | 0.200 | 0.200 | - | - |" in noise
    assert "| ffopid-sine_20-4kg-noise-kalman-pe | 2 | 0.100 | 0.100 | 0.100 | 0.500 | 0.500 |" in noise
    # The run-time payload change: its own section, not a Table 3 row, and drawn with the estimates.
    change = by_id["ffopid-sine_2-0to4kg-at2s-pe"]
    assert change["payload_change"] == {"at_s": 2.0, "before_kg": 0.0} and change["paper_max_ee_error_m"] is None
    assert by_id["ffopid-sine_2-4kg"]["payload_change"] is None
    section = text.split("## Run-time payload change")[1].split("## Gains used")[0]
    assert "| ffopid-sine_2-0to4kg-at2s-pe | noise-free | ok |" in section
    assert len([line for line in text.splitlines() if line.startswith("| sine_2 | 4 kg")]) == 1
    # The commanded motions: a row per command, max / RMS per controller (paper order), the file's gains.
    moves = text.split("## Commanded motions")[1].split("## Gains used")[0]
    assert "| command | motion + tail [s] | gains | NRIC max / RMS [mm] | IPID max / RMS [mm] | FFOPID" in moves
    assert "| waypoints | 0.500 | noisy | 0.3 / 0.3 | 0.2 / 0.2 | 0.1 / 0.1 |" in moves
    assert "| goal_0.1m | 0.500 | noisy | 0.3 / 0.3 | 0.2 / 0.2 | 0.1 / 0.1 |" in moves
    assert by_id["ffopid-commanded_goal_0.1m-0kg"]["gains_file"] == "config/pantograph.yaml"
    assert "| ipid-commanded_waypoints-0kg | noisy | ok |" in every_run
    assert by_id["ffopid-commanded_goal_0.1m-0kg"]["command"] == "goal_0.1m" and r["command"] is None
    assert "commanded" not in text.split("## Commanded motions")[0]  # not a Table 3 row
    for group in DRAWN_GROUPS:
        for name in ("ee_path.png", "joint_error.png", "forces.png"):
            assert (tmp_path / "plots" / group / name).stat().st_size > 5000
    assert (tmp_path / "table3.png").stat().st_size > 5000
    assert (tmp_path / "series" / "ffopid-sine_2-0kg.npz").is_file()


def test_the_study_reads_its_files_once(monkeypatch):
    """The file and its gains overlay are read when the study is loaded, never again per case."""
    from pantograph_control.core import parameter_file as config
    from pantograph_control.core.settings import load_settings

    reads = []
    read = config.read_parameter_sections
    monkeypatch.setattr(config, "read_parameter_sections", lambda *args: reads.append(args) or read(*args))
    study = ex.load_study_settings()
    assert len(reads) == 3  # the file alone; the file, then the overlay
    records = ex.run_cases(ex.plan_cases(quick=True), runner=synthetic_runner, study=study, jobs=1, progress=False)
    assert len(reads) == 3 and {r.status for r in records} == {"ok"}
    noise_free, noisy = ex.Case("ffopid", "sine_2", 0.0), ex.Case("ffopid", "sine_20", 0.0, 1e-9, "kalman")
    assert study.files(noise_free) == [*study.config_files, config.find_share_file(ex.NOISE_FREE_GAINS)]
    assert study.files(noisy) == [*study.config_files]
    overlay = config.read_parameter_file(config.find_share_file(ex.NOISE_FREE_GAINS))["controller"]["ffopid"]
    assert study.settings(noise_free).controller.gains("ffopid").to_mapping()["Kp"] == overlay["Kp"]
    assert study.settings(noisy) == load_settings()
    assert study.settings(noise_free).rates == study.settings(noisy).rates


def test_validator_names_the_bad_field():
    case = ex.Case("ffopid", "sine_2", 0.0)
    good = synthetic_runner(case).record.as_dict()
    ex.validate_record(good)
    for change, field in [
        (lambda d: d.pop("rms_ee_error_m"), "rms_ee_error_m"),
        (lambda d: d.update(extra=1), "extra"),
        (lambda d: d.update(peak_force_N=[1.0, 2.0]), "peak_force_N"),
        (lambda d: d["chatter"].update(saturation_share=-0.1), "chatter.saturation_share"),
        (lambda d: d.update(controller="pid"), "controller"),
        (lambda d: d.update(noise=True), "noise"),
        (lambda d: d.update(payload_estimation="yes"), "payload_estimation"),
        (lambda d: d.update(max_ee_error_m=None), "max_ee_error_m"),
        (lambda d: d.update(gains_file=None), "gains_file"),
        (lambda d: d.update(payload_change={"at_s": 2.0}), "payload_change must be null or an object with exactly"),
        (lambda d: d.update(payload_change=3), "payload_change must be null or an object"),
        (lambda d: d.update(payload_change={"at_s": -1.0, "before_kg": 0.0}), "payload_change.at_s"),
        (lambda d: d.update(noise_seed=-1), "noise_seed"),
        (lambda d: d.update(noise_seed=1.5), "noise_seed"),
        (lambda d: d.update(cell_id="ipid-sine_2-0kg"), "cell_id"),
        (lambda d: d.update(command="goal_0.1m"), "command"),  # a paper trajectory takes none
        (lambda d: d.update(command=3), "command"),
    ]:
        bad = json.loads(json.dumps(good))
        change(bad)
        with pytest.raises(ex.SchemaError, match=field.split(".")[-1]):
            ex.validate_record(bad)


def test_node_parameters_of_a_case():
    """-pe switches the controller node's payload estimator on; a run-time payload change is refused through the
    nodes with the reason (it is an in-process case; the nodes' own test changes the payload by parameter)."""
    assert ex.node_parameters(ex.Case("ffopid", "sine_2", 4.0, payload_estimation=True))["controller"][
        "controller.payload_estimation.enabled"] == "true"
    assert ex.node_parameters(ex.Case("ffopid", "sine_2", 4.0))["controller"][
        "controller.payload_estimation.enabled"] == "false"
    with pytest.raises(ValueError, match="in-process only"):
        nodes.run_through_nodes(ex.Case("ffopid", "sine_2", 4.0, payload_estimation=True, payload_change_s=2.0))
    with pytest.raises(ValueError, match="commanded motions run in-process only"):
        nodes.run_through_nodes(ex.Case("ffopid", "commanded", 0.0, command="goal_0.1m"))
    assert ex.node_parameters(ex.Case("nric", "sine_20", 0.0, 1e-9, "kalman"))["controller"]["estimator.type"] \
        == ex.OBSERVER_TYPE
    assert ex.node_parameters(ex.Case("nric", "sine_20", 0.0, 1e-9, "kalman", noise_seed=7))["plant"][
        "plant.noise_seed"] == "7"
    assert "plant.noise_seed" not in ex.node_parameters(ex.Case("nric", "sine_20", 0.0))["plant"]
    parameters = ex.node_parameters(ex.Case("ffopid", "sine_20", 4.0))
    assert parameters["controller"]["use_sim_time"] is True and parameters["trajectory"]["use_sim_time"] is True
    assert "use_sim_time" not in parameters["plant"]  # the plant is the clock source


def test_in_process_run_of_the_real_plant():
    pytest.importorskip("pybullet")
    output = ex.simulate_case(ex.Case("ffopid", "pick_and_place", 4.0))
    record = output.record.as_dict()
    ex.validate_record(record)
    assert record["backend"] == "in-process" and record["status"] == "ok"
    t = output.series["t_s"]
    e = np.linalg.norm(output.series["ee_desired_m"] - output.series["ee_actual_m"], axis=1)[t >= 0]
    assert record["max_ee_error_m"] == pytest.approx(float(e.max()))
    assert record["rms_ee_error_m"] == pytest.approx(math.sqrt(float(np.mean(e**2))))


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("case", [ex.Case("ffopid", "quintic", 0.0), ex.Case("ffopid", "quintic", 4.0, payload_estimation=True)],
                         ids=lambda case: case.run_id)
def test_through_nodes_gives_the_in_process_numbers(tmp_path, case):
    """The same case through the three nodes in lockstep (recorded, read from the bag) and in-process: the plain
    controller, and with the controller node's payload estimator (-pe); both at the noise-free gains overlay."""
    pytest.importorskip("rclpy")
    pytest.importorskip("pybullet")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    # Domain: the suite's $ROS_DOMAIN_ID (conftest.py derives it from the pid).
    nodes = ex.run_through_nodes(case, bag_dir=tmp_path / "bag", timeout_s=200.0)
    local = ex.simulate_case(case)
    assert nodes.record.status == "ok", nodes.record.message
    assert (tmp_path / "bag" / "metadata.yaml").is_file() and (tmp_path / "bag" / "params.yaml").is_file()
    np.testing.assert_allclose(nodes.series["t_s"], local.series["t_s"][local.series["t_s"] >= 0], atol=1e-12)
    # The forces are the same to the bit (the same tick on the same states, test_system.py checks each
    # sample). The error differs only in where E is read: the bag's error is taken against the plant's
    # simulated end-effector link (/pantograph/end_effector, the truth also under noise), the in-process
    # one against forward(q_true); the two differ by the PyBullet chain's compliance (4e-8 m on this quintic,
    # at most 9e-7 m along the 20 rad/s sine: test_plant_tracking.py).
    for key in ("max_ee_error_m", "rms_ee_error_m"):
        assert getattr(nodes.record, key) == pytest.approx(getattr(local.record, key), rel=0, abs=1e-7)
    assert nodes.record.peak_force_N == pytest.approx(local.record.peak_force_N, rel=1e-12)
    np.testing.assert_allclose(nodes.series["force_N"], local.series["force_N"][local.series["t_s"] >= 0],
                               rtol=1e-12, atol=1e-9)
    assert nodes.record.gains == local.record.gains and nodes.record.gains_file == local.record.gains_file
    if case.payload_estimation:  # the estimate moved the forces: the plain run's differ
        plain = ex.simulate_case(ex.Case("ffopid", "quintic", 4.0))
        assert np.max(np.abs(plain.series["force_N"] - local.series["force_N"])) > 1.0


def test_series_bag_reads_back_with_the_same_numbers(tmp_path):
    """The demo's in-process fallback: a run written as the node topics, measured from the bag."""
    pytest.importorskip("pybullet")
    from pantograph_control.tools.report import read_bag
    from pantograph_control.tools.report.bag import series_metrics

    output = ex.simulate_case(ex.Case("ffopid", "quintic", 4.0))
    ex.write_series_bag(tmp_path / "bag", output.series)
    metrics = series_metrics(read_bag(tmp_path / "bag", t0_ns=0), transient_s=ex.TRANSIENT_S)
    assert metrics.max_error_m == pytest.approx(output.record.max_ee_error_m, rel=1e-12)
    assert metrics.rms_error_m == pytest.approx(output.record.rms_ee_error_m, rel=1e-12)
    assert metrics.peak_force_N.tolist() == pytest.approx(output.record.peak_force_N, rel=1e-12)


def test_series_bag_params_are_the_layered_files_the_run_used(tmp_path):
    from pantograph_control.core.parameter_file import DEFAULT_CONFIG, find_share_file
    from pantograph_control.core.settings import load_settings

    base, overlay = tmp_path / "base.yaml", tmp_path / "overlay.yaml"
    base.write_text(Path(find_share_file(DEFAULT_CONFIG)).read_text(encoding="utf-8"))
    overlay.write_text("/**:\n  ros__parameters:\n    rates:\n      control_hz: 500.0\n")
    series = {k: [] for k in ("t_s", "ee_desired_m", "ee_actual_m", "force_N", "q_m")}
    ex.write_series_bag(tmp_path / "bag", series, (base, overlay))
    assert load_settings(tmp_path / "bag" / "params.yaml") == load_settings(base, overlay)
    assert load_settings(tmp_path / "bag" / "params.yaml").rates.control_hz == 500.0


def test_a_missing_config_exits_2_naming_the_file(tmp_path, capsys):
    missing = tmp_path / "missing.yaml"
    with pytest.raises(SystemExit) as stop:
        ex.main(["--config", str(missing), "--out", str(tmp_path / "out")])
    assert stop.value.code == 2
    assert f"error: --config {missing}: cannot read it (No such file or directory); expected a ROS 2 parameter" \
        in capsys.readouterr().err


def test_demo_falls_back_to_in_process(tmp_path, monkeypatch, capsys):
    pytest.importorskip("pybullet")

    def no_nodes(*args, **kwargs):
        raise ImportError("no rclpy here")

    monkeypatch.setattr(demo, "run_through_nodes", no_nodes)
    assert ex.main(["demo", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr()
    assert "running in-process instead" in out.err
    assert f"table:  {tmp_path / 'report' / 'report.md'}" in out.out
    for name in ("ee_path.png", "joint_error.png", "forces.png", "report.md"):
        assert (tmp_path / "report" / name).is_file()


def test_robustness_after_other_options_is_refused_saying_where_it_goes(capsys):
    with pytest.raises(SystemExit) as stop:
        ex.main(["--quick", "robustness"])
    assert stop.value.code == 2
    assert "robustness takes its own options: put it first" in capsys.readouterr().err
