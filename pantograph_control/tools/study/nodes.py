"""Running a study case through the three nodes in lockstep, recorded to a bag and measured from it
(rclpy, the launcher and the recorder are imported inside the functions only)."""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pantograph_control.tools.study.plan import OBSERVER_TYPE, Case
from pantograph_control.tools.study.runners import RunOutput, StudySettings, load_study_settings, measured_record

__all__ = ["node_parameters", "run_through_nodes"]

PLANT_TOPICS = ("/pantograph/joint_states", "/pantograph/end_effector", "/clock")
CONTROLLER_TOPICS = tuple(f"/pantograph/{t}" for t in
                          ("force_command", "desired_end_effector", "actual_end_effector", "tracking_error"))
#: The topics with a header stamp (``/clock`` has none).
STAMPED_TOPICS = tuple(t for t in PLANT_TOPICS + CONTROLLER_TOPICS if t != "/clock")


def _ros_float(value: float) -> str:
    """A float as a ROS ``-p`` value that stays a double (``4`` would become an integer)."""
    text = repr(float(value))
    return text if ("." in text or "e" in text or "inf" in text or "nan" in text) else text + ".0"


def node_parameters(case: Case) -> dict[str, dict]:
    """The ``-p`` overrides of each node for ``case`` (everything else comes from the files), in lockstep."""
    from pantograph_control.tools.launcher import node_overrides

    common = {"clock_mode": "lockstep"}
    sim_time = node_overrides("lockstep")
    parameters = {
        # The plant carries the real payload and the measurement noise, and starts on the
        # trajectory's first point; the controller's model keeps the file's payload (-pe: the
        # controller node's payload estimator corrects it, as in-process).
        "plant": {**common, "trajectory.name": case.trajectory, "payload_kg": _ros_float(case.payload_kg),
                  "plant.noise_variance_m2": _ros_float(case.noise_variance_m2),
                  **({} if case.noise_seed is None else {"plant.noise_seed": str(int(case.noise_seed))})},
        "controller": {**common, "controller.type": case.controller,
                       "estimator.type": OBSERVER_TYPE if case.velocity_source == "kalman" else "measured",
                       "controller.payload_estimation.enabled": "true" if case.payload_estimation else "false"},
        "trajectory": {**common, "trajectory.name": case.trajectory},
    }
    return {name: {**sim_time.get(name, {}), **values} for name, values in parameters.items()}


def _node_env(domain_id: int) -> dict:
    """The nodes' environment: the launcher's (this source tree first on the path), the run's ROS domain,
    unbuffered output."""
    from pantograph_control.tools.processes import child_environment

    env = dict(child_environment(), ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1")
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return env


def _start_nodes(processes: list, recorder, commands: dict, env: dict, end_s: float, timeout_s: float,
                 output, bar) -> None:
    """Start the plant, the controller, the trajectory node (which starts the run), each once the recorder
    matched the one before: lockstep runs at once, and what is published before matching is never delivered.
    The processes are appended to ``processes`` as they start (the caller stops them whatever happens)."""
    from pantograph_control.tools.launcher import ManagedProcess

    end_ns = int(round(end_s * 1e9))
    deadline = time.monotonic() + timeout_s

    def wait_for(predicate, what: str) -> None:
        while not predicate():
            stamp = recorder.latest_stamp_ns("/pantograph/tracking_error")
            if stamp is not None:
                bar.update(round(min(stamp, end_ns) * 1e-9 - bar.n, 3))
            dead = [p for p in processes if p.poll() is not None]
            if dead:
                raise RuntimeError(f"{dead[0].name} node exited while waiting for {what}: "
                                   + " | ".join(dead[0].lines[-5:]))
            if time.monotonic() > deadline:
                raise TimeoutError(f"no {what} within {timeout_s:.0f} s")
            time.sleep(0.02)

    stages = (
        ("plant", lambda: all(recorder.matched_publishers(t) > 0 for t in PLANT_TOPICS), "the plant's publishers"),
        ("controller", lambda: all(recorder.matched_publishers(t) > 0 for t in CONTROLLER_TOPICS),
         "the controller's publishers"),
        # Until the recorder itself has every stamped topic up to the end: the nodes stop next, and a
        # recorder behind them (a loaded machine) would lose the messages still on their way to it.
        ("trajectory", lambda: all((recorder.latest_stamp_ns(t) or -1) >= end_ns for t in STAMPED_TOPICS),
         f"every recorded topic up to t = {end_s:g} s"),
    )
    for name, ready, what in stages:
        processes.append(ManagedProcess(name, commands[name], env=env, output=output))
        wait_for(ready, what)


def _run_recorded(case: Case, study: StudySettings, bag: Path, end_s: float, domain_id: int, timeout_s: float,
                  output, progress: bool) -> tuple[str, float]:
    """Record ``case``'s run to ``bag``; returns why it stopped early (``""``: it did not) and its wall time [s]."""
    from tqdm import tqdm

    from pantograph_control.tools.launcher import node_command, stop_all
    from pantograph_control.tools.recording import ARCHITECTURE_TOPICS, BagRecorder, architecture_subscriptions

    files = study.files(case)  # the gains overlay of the case after the file (later files win), as in-process
    parameters = node_parameters(case)
    commands = {name: node_command(name, files, parameters[name]) for name in parameters}
    # Receive time as bag time (as ros2 bag record); the report reads the header stamps (sim time).
    recorder = BagRecorder(bag, ARCHITECTURE_TOPICS, params_file=files[0], stamp="receive", domain_id=domain_id,
                           period_s=study.settings(case).rates.control_period_s,
                           known_topics=architecture_subscriptions("lockstep"),
                           custom_data={"pantograph.run_id": case.run_id, "pantograph.clock_mode": "lockstep"})
    bar = tqdm(total=round(end_s, 3), unit="sim s", desc=case.run_id, disable=not progress, mininterval=1.0,
               file=sys.stderr, bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.3f}/{total:.3f} sim s [{elapsed}]")
    failure, processes = "", []
    wall0 = time.perf_counter()
    recorder.start()
    try:
        _start_nodes(processes, recorder, commands, _node_env(domain_id), end_s, timeout_s, output, bar)
        recorder.snapshot_parameters()  # while the nodes still answer
    except (RuntimeError, TimeoutError) as exc:
        failure = str(exc)
    finally:
        bar.close()
        stop_all(processes, grace_s=5.0)
        recorder.stop()
    return failure, time.perf_counter() - wall0


def _series_of_bag(case: Case, bag: Path, end_s: float, control_hz: float) -> tuple[dict, str, str]:
    """The run's series read from ``bag`` up to ``end_s`` [s], what it lacks (``""``: nothing) and a note."""
    from pantograph_control.tools.report import ReportError, read_bag

    try:
        # A lockstep bag with a gap is refused: the run is then reported as failed, never patched up.
        run = read_bag(bag, label=case.controller, t0_ns=0)
    except ReportError as exc:
        raise RuntimeError(f"the bag of {case.run_id} is not a complete record: {exc}") from exc
    keep = run.t_s <= end_s + 1e-9
    t = run.t_s[keep]
    lacking = ""
    expected = int(round(end_s * control_hz)) + 1
    if len(t) < expected:
        lacking = f"{expected - len(t)} of {expected} tracking samples not recorded"
    q_index = np.clip(np.searchsorted(run.joint_t_s, t), 0, max(len(run.joint_t_s) - 1, 0))
    if not lacking and not np.array_equal(run.joint_t_s[q_index], t):
        lacking = "joint_states lacks samples of the run"
    series = {"t_s": t, "ee_desired_m": run.ee_desired_m[keep], "ee_actual_m": run.ee_actual_m[keep],
              "force_N": run.force_N[keep], "q_m": run.joint_q_m[q_index]}
    if not lacking and len(t) and t[0] > 0.5 / control_hz:
        lacking = f"the bag starts at t = {t[0]:.4f} s (first samples not recorded)"
    note = ""
    if case.noise_variance_m2 > 0 and not run.info.get("error_against", "").startswith("plant"):
        # Without the plant's end_effector topic in the bag, E is the controller's measured (noisy)
        # end-effector, so the error includes the magnified measurement noise (in-process uses the true E).
        note = "error against the measured (noisy) end-effector position"
    return series, lacking, note


def run_through_nodes(case: Case, study: StudySettings | None = None, *, bag_dir=None, domain_id: int | None = None,
                      timeout_s: float | None = None, output=None, progress: bool = False) -> RunOutput:
    """Run ``case`` through the three nodes in lockstep, recorded to a bag, measured from it.

    The recorder subscribes first, then the nodes start in turn (:func:`_start_nodes`); the run stops once
    the recorded ``tracking_error`` reaches the trajectory's end. Defaults: ``study``,
    :func:`load_study_settings`; ``bag_dir``, a temporary directory (deleted afterwards); ``domain_id``,
    ``$ROS_DOMAIN_ID`` or one derived from the pid; ``timeout_s`` (wall clock), 60 s + 40x the simulated
    time; ``output`` (the nodes' lines), discarded.
    """
    if case.payload_change_s is not None:
        raise ValueError(f"{case.run_id}: a run-time payload change runs in-process only "
                         "(through the nodes: test/test_payload_estimation_nodes.py)")
    if case.command is not None:
        raise ValueError(f"{case.run_id}: the study's commanded motions run in-process only (this runner does not "
                         "send commands to the trajectory node; through the nodes: test/test_commanded_nodes.py)")
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.trajectories import make_trajectory

    study = study if study is not None else load_study_settings()
    settings = study.settings(case)
    end_s = make_trajectory(case.trajectory, settings.trajectories, PantographKinematics(settings.geometry)).end_time_s
    if domain_id is None:
        domain_id = int(os.environ.get("ROS_DOMAIN_ID", 100 + os.getpid() % 100))
    temporary = bag_dir is None
    work = Path(tempfile.mkdtemp(prefix="pantograph_run_")) if temporary else Path(bag_dir).parent
    bag = work / case.run_id if temporary else Path(bag_dir)
    if bag.exists():
        shutil.rmtree(bag)
    work.mkdir(parents=True, exist_ok=True)
    try:
        failure, wall = _run_recorded(case, study, bag, end_s, domain_id,
                                      60.0 + 40.0 * end_s if timeout_s is None else timeout_s, output, progress)
        series, lacking, note = _series_of_bag(case, bag, end_s, settings.rates.control_hz)
    finally:
        if temporary:
            shutil.rmtree(work, ignore_errors=True)
    return RunOutput(measured_record(case, study, series, "nodes", failure or lacking, wall, note), series)
