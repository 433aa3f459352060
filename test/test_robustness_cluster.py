"""The robustness study on a real Dask cluster, and interrupted: nothing lost, the same file bit for bit.

A ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1 (own port; every
process stopped at the end), a small study through the CLI, one worker killed once the
first sample is on disk: the study must complete with every sample, equal to the local
pool's sample for sample and byte for byte. Then a local study is interrupted with
SIGINT (Ctrl-C) and resumed: same file again.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pantograph_control.tools.robustness.backends import LocalPool
from pantograph_control.tools.robustness.localcluster import PACKAGE_ROOT, LocalDaskProcesses
from pantograph_control.tools.robustness.sampling import controller_names
from pantograph_control.tools.robustness.study import RESULT_FILE, SAMPLES_FILE, StudyPlan, run_study

pytestmark = pytest.mark.slow

SEED, SAMPLES, DURATION_SCALE = 11, 6, 0.06


def _cli(out: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(PACKAGE_ROOT), os.environ.get("PYTHONPATH")) if p))
    command = [sys.executable, "-m", "pantograph_control.tools.experiment", "robustness", "--samples", str(SAMPLES),
               "--seed", str(SEED), "--out", str(out), "--duration-scale", str(DURATION_SCALE), "--batch-size", "1",
               "--no-plots", "--no-progress", *extra]
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def _wait_for_samples(path: Path, count: int, process: subprocess.Popen, timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.is_file() and len(path.read_text().splitlines()) >= count:
            return
        if process.poll() is not None:
            pytest.fail(f"the study ended before {count} samples were on disk: {process.stdout.read()}")
        time.sleep(0.05)
    pytest.fail(f"fewer than {count} samples in {path} after {timeout_s} s")


def _disturb_once_on_disk(study: subprocess.Popen, samples: Path, count: int, disturb) -> tuple[str, int]:
    """Call ``disturb()`` once ``count`` samples are on disk, then let the study end; (its output, samples then)."""
    try:
        _wait_for_samples(samples, count, study)
        disturb()
        on_disk = len(samples.read_text().splitlines())
        output, _ = study.communicate(timeout=180)
    finally:
        if study.poll() is None:
            os.killpg(study.pid, signal.SIGKILL)
            study.wait()
    return output, on_disk


@pytest.fixture(scope="module")
def local_reference(tmp_path_factory) -> bytes:
    """robustness.json of the study on the local pool (2 processes)."""
    out = tmp_path_factory.mktemp("local") / "study"
    plan = StudyPlan(seed=SEED, samples=SAMPLES, only=None, duration_scale=DURATION_SCALE,
                     controllers=controller_names())
    run = run_study(out, LocalPool(2), plan=plan, progress=False, plots=False, batch_size=1)
    assert run.complete and run.ran == SAMPLES
    return (out / RESULT_FILE).read_bytes()


def _assert_same_study(path: Path, reference: bytes) -> None:
    got = json.loads(path.read_text())
    want = json.loads(reference)
    assert [(r["sample"], r["controller"]) for r in got["samples"]] == [
        (k, c) for k in range(SAMPLES) for c in controller_names()], "every sample, once, in order"
    for mine, theirs in zip(got["samples"], want["samples"]):
        assert mine == theirs, f"sample {mine['sample']} {mine['controller']} differs from the local pool's"
    assert path.read_bytes() == reference  # meta included, byte for byte


@pytest.mark.timeout(240)
def test_cluster_study_survives_a_killed_worker_and_equals_the_local_pool(tmp_path, local_reference):
    out = tmp_path / "cluster"
    with LocalDaskProcesses(workers=2, log_dir=tmp_path) as cluster:
        study = _cli(out, "--scheduler", cluster.address)
        output, killed_at = _disturb_once_on_disk(study, out / SAMPLES_FILE, 1, lambda: cluster.kill_worker(0))
        assert study.returncode == 0, output
        assert killed_at < SAMPLES, "the worker must die while the study still runs"
        assert "Remove worker" in cluster.log("scheduler") and "worker-0" in cluster.log("scheduler")
    assert cluster.scheduler.poll() is not None and all(w.poll() is not None for w in cluster.workers)
    _assert_same_study(out / RESULT_FILE, local_reference)


@pytest.mark.timeout(240)
def test_an_interrupted_study_resumes_to_the_same_file(tmp_path, local_reference):
    out = tmp_path / "interrupted"
    study = _cli(out, "--jobs", "1")
    # SIGINT to the process group: what Ctrl-C in a terminal sends
    output, _ = _disturb_once_on_disk(study, out / SAMPLES_FILE, 2, lambda: os.killpg(study.pid, signal.SIGINT))
    assert study.returncode == 130, output
    assert "--resume" in output
    kept = len((out / SAMPLES_FILE).read_text().splitlines())
    assert 2 <= kept < SAMPLES and not (out / RESULT_FILE).exists()
    resumed = run_study(out, LocalPool(2), resume=True, progress=False, plots=False)
    assert resumed.ran == SAMPLES - kept
    _assert_same_study(out / RESULT_FILE, local_reference)
