"""The in-process study gives the numbers of the committed snapshot, run for run.

``test/snapshots/study_results.json`` holds the metrics of ``make study`` at the shipped gains.
A refactoring must leave every one of them unchanged, to :data:`REL_TOL` (:data:`REL_TOL_PE` for the
payload-estimating runs): the loop is deterministic on one machine, but another CPU gives other last bits. Only a change that moves the numbers on purpose
updates the snapshot, and says so.

``make test`` runs :data:`SUBSET` (every controller, trajectory kind, payload, velocity source and the
payload-estimating variant, the run-time payload change and each commanded motion at least once, one noise
seed per noisy cell it checks, ~15 s); ``make study-check`` (``PANTOGRAPH_FULL_SNAPSHOT=1``) runs all 258 runs, every noisy
cell over its 10 seeds (~13 min on two loaded cores).
"""

from __future__ import annotations

import copy
import json
import math
import os
from pathlib import Path

import pytest

from pantograph_control.tools import study as ex

SNAPSHOT = Path(__file__).resolve().parent / "snapshots" / "study_results.json"
FULL = os.environ.get("PANTOGRAPH_FULL_SNAPSHOT") == "1"
SUBSET = ("ffopid-sine_2-0kg", "ipid-sine_6-4kg", "nric-quintic-4kg", "ffopid-sine_20-4kg", "ipid-sine_20-0kg",
          "nric-pick_and_place-4kg", "ffopid-sine_20-4kg-noise-kalman-seed0", "ipid-sine_20-0kg-noise-plant-seed3",
          "ffopid-pick_and_place-4kg-pe", "nric-sine_20-4kg-pe", "ffopid-sine_20-4kg-noise-kalman-pe-seed0",
          "ffopid-sine_2-0to4kg-at2s-pe", "ffopid-commanded_goal_0.1m-0kg", "ipid-commanded_waypoints-0kg")
COMPARED = ("status", "max_ee_error_m", "rms_ee_error_m", "max_ee_error_axis_m", "peak_force_N",
            "transient", "steady", "chatter", "gains", "paper_max_ee_error_m", "duration_s", "gains_file",
            "payload_change")

#: Relative tolerance on every number [-]. Another CPU (or BLAS, or PyBullet build) reassociates
#: floating-point sums differently: the study's figures then differ from the snapshot's around the 13th
#: digit (1e-13 relative seen), which 1e-9 covers with four orders of margin for the closed loop to
#: amplify them. It is still far below anything real: the study's claims are at 1 %, and a change of
#: the code, the gains or the physics settings moves the figures by 1e-6 relative or more (tested below).
#: Strings, None and exact zeros (e.g. a saturation share of 0) are compared exactly.
REL_TOL = 1e-9

#: Relative tolerance for the payload-estimating runs (``-pe``) [-]. Their estimator updates a covariance
#: with matrix products and ``np.linalg.solve`` every period: BLAS kernels that differ by CPU type give other
#: last bits, and the estimate feeds back into the loop. Measured: every other run reproduces the snapshot
#: bit for bit on a second machine, the ``-pe`` runs differ by up to 2.7e-8 (a force-rate RMS of
#: ffopid-sine_2-0kg-pe); 3e-7 leaves a factor 10 and still catches a change of 1e-6.
REL_TOL_PE = 3e-7


def mismatches(expected, actual, rel_tol: float = REL_TOL, path: str = "") -> list[str]:
    """Where ``actual`` differs from ``expected`` (nested dicts, lists, numbers, strings, None), as paths."""
    if isinstance(expected, dict) and isinstance(actual, dict):
        if expected.keys() != actual.keys():
            return [f"{path} keys {sorted(expected)} != {sorted(actual)}"]
        return [m for key in expected for m in mismatches(expected[key], actual[key], rel_tol, f"{path}.{key}")]
    if isinstance(expected, list) and isinstance(actual, list):
        if len(expected) != len(actual):
            return [f"{path} length {len(expected)} != {len(actual)}"]
        return [m for i, (e, a) in enumerate(zip(expected, actual))
                for m in mismatches(e, a, rel_tol, f"{path}[{i}]")]
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (expected, actual))
    if numbers and math.isclose(expected, actual, rel_tol=rel_tol, abs_tol=0.0):
        return []
    if not numbers and type(expected) is type(actual) and expected == actual:
        return []
    return [f"{path}: {expected!r} -> {actual!r}"]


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
    changed = {run_id: found for run_id, run in study.items()
               if (found := mismatches(snapshot[run_id].get(key), run.get(key), _rel_tol(run), key))}
    assert study, "no run to compare"
    assert not changed, f"{key} moved from the snapshot in {len(changed)} runs: {dict(list(changed.items())[:3])}"


@pytest.mark.slow
def test_ffopid_tracks_the_commanded_goal_within_0p05_mm(snapshot, study):
    """Issue 19's goal: FFOPID max error <= 0.05 mm on the 0.1 m goal at the default limits, run and snapshot."""
    for runs in (snapshot, study):
        goal = runs["ffopid-commanded_goal_0.1m-0kg"]
        assert goal["status"] == "ok" and goal["duration_s"] > 0.5 and goal["max_ee_error_m"] <= 0.05e-3


def _rel_tol(run: dict) -> float:
    return REL_TOL_PE if run.get("payload_estimation") else REL_TOL


def _scaled(value, factor):
    """``value`` with every float multiplied by ``factor`` (nested dicts and lists)."""
    if isinstance(value, dict):
        return {key: _scaled(v, factor) for key, v in value.items()}
    if isinstance(value, list):
        return [_scaled(v, factor) for v in value]
    return value * factor if isinstance(value, float) else value


def test_the_comparison_takes_last_bits_and_catches_a_real_change(snapshot):
    """Another CPU's last bits (1e-12 relative) pass; 1e-6 relative on any figure fails, and so does a string."""
    runs = [run for run in snapshot.values() if run["run_id"] in SUBSET]
    assert {_rel_tol(run) for run in runs} == {REL_TOL, REL_TOL_PE}  # both kinds of run
    for run in runs:
        for key in COMPARED:
            expected = run.get(key)
            assert mismatches(expected, _scaled(expected, 1.0 + 1e-12), _rel_tol(run), key) == []
            if _scaled(expected, 2.0) != expected:  # holds a nonzero float
                assert mismatches(expected, _scaled(expected, 1.0 + 1e-6), _rel_tol(run), key), (run["run_id"], key)
    run = snapshot["ffopid-sine_20-4kg"]
    moved = copy.deepcopy(run)
    moved["max_ee_error_axis_m"][1] *= 1.0 + 1e-6
    assert mismatches(run["max_ee_error_axis_m"], moved["max_ee_error_axis_m"]) == [
        f"[1]: {run['max_ee_error_axis_m'][1]!r} -> {moved['max_ee_error_axis_m'][1]!r}"]
    assert mismatches("ok", "failed") and mismatches(None, 0.0) and mismatches([1.0], [1.0, 2.0])
    assert mismatches(0.0, 1e-300)  # an exact zero stays exact
    # ffopid-sine_2-0kg-pe's force-rate RMS [N/s] in the snapshot and on a second machine (same code):
    assert mismatches(82.92365627252408, 82.92365405860438) and not mismatches(
        82.92365627252408, 82.92365405860438, REL_TOL_PE)


def test_the_run_figures_the_docs_quote_are_the_snapshot_s():
    """``<run id>`: X mm max, Y mm RMS`` in README.md and docs/*.md: the snapshot's figures at the digits quoted."""
    import re

    runs = {r["run_id"]: r for r in json.loads(SNAPSHOT.read_text(encoding="utf-8"))["runs"]}
    root = SNAPSHOT.parents[2]
    quoted = 0
    for path in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        text = path.read_text(encoding="utf-8")
        for m in re.finditer(r"`((?:ffopid|ipid|nric)-[\w-]+)`: ([\d.]+) mm(?: max, ([\d.]+) mm RMS)?", text):
            run = runs.get(m.group(1))
            assert run is not None, f"{path.name}: {m.group(1)} is not a run of the snapshot"
            for figure, key in ((m.group(2), "max_ee_error_m"), (m.group(3), "rms_ee_error_m")):
                if figure is not None:
                    digits = len(figure.split(".")[1]) if "." in figure else 0
                    assert round(run[key] * 1e3, digits) == float(figure), (path.name, m.group(1), key, figure)
            quoted += 1
    assert quoted >= 2
