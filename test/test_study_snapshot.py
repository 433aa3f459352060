"""The in-process study gives the numbers of the committed snapshot, run for run.

``test/snapshots/study_results.json`` holds the metrics of ``make study`` at the shipped gains.
A refactoring must leave every one of them unchanged (exactly: the loop is deterministic).
Only a change that moves the numbers on purpose updates the snapshot, and says so.

``make test`` runs :data:`SUBSET` (every controller, trajectory kind, payload, velocity source and the
payload-estimating variant and the run-time payload change at least once, one noise seed per noisy cell
it checks, ~15 s); ``make study-check`` (``PANTOGRAPH_FULL_SNAPSHOT=1``) runs all 252 runs, every noisy
cell over its 10 seeds (~13 min on two loaded cores).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from pantograph_control.tools import experiment as ex

SNAPSHOT = Path(__file__).resolve().parent / "snapshots" / "study_results.json"
FULL = os.environ.get("PANTOGRAPH_FULL_SNAPSHOT") == "1"
SUBSET = ("ffopid-sine_2-0kg", "ipid-sine_6-4kg", "nric-quintic-4kg", "ffopid-sine_20-4kg", "ipid-sine_20-0kg",
          "nric-pick_and_place-4kg", "ffopid-sine_20-4kg-noise-kalman-seed0", "ipid-sine_20-0kg-noise-plant-seed3",
          "ffopid-pick_and_place-4kg-pe", "nric-sine_20-4kg-pe", "ffopid-sine_20-4kg-noise-kalman-pe-seed0",
          "ffopid-sine_2-0to4kg-at2s-pe")
COMPARED = ("status", "max_ee_error_m", "rms_ee_error_m", "max_ee_error_axis_m", "peak_force_N",
            "transient", "steady", "chatter", "gains", "paper_max_ee_error_m", "duration_s", "gains_file",
            "payload_change")


@pytest.fixture(scope="module")
def snapshot() -> dict[str, dict]:
    return {run["run_id"]: run for run in json.loads(SNAPSHOT.read_text())["runs"]}


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> dict[str, dict]:
    cases = [case for case in ex.plan_cases() if FULL or case.run_id in SUBSET]
    records = ex.run_cases(cases, jobs=2, progress=False)
    out = tmp_path_factory.mktemp("study")
    ex.write_outputs(records, out, plots=False, meta={"backend": "in-process"})
    return {run["run_id"]: run for run in json.loads((out / "results.json").read_text())["runs"]}


@pytest.mark.slow
def test_the_study_plans_the_snapshot_runs(snapshot, study):
    assert sorted(case.run_id for case in ex.plan_cases()) == sorted(snapshot)
    assert sorted(study) == sorted(snapshot if FULL else SUBSET)


@pytest.mark.slow
@pytest.mark.parametrize("key", COMPARED)
def test_every_run_equals_the_snapshot(snapshot, study, key):
    changed = {run_id: (snapshot[run_id].get(key), run.get(key))
               for run_id, run in study.items() if run.get(key) != snapshot[run_id].get(key)}
    assert study, "no run to compare"
    assert not changed, f"{key} moved from the snapshot in {len(changed)} runs: {dict(list(changed.items())[:3])}"
