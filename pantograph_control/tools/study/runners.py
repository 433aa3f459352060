"""Running the study's cases: in-process on the PyBullet plant, or through the three nodes in lockstep."""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from pantograph_control.core.closed_loop import compute_metrics
from pantograph_control.tools.study.plan import (
    OBSERVER_TYPE,
    START_DESCRIPTION,
    TRANSIENT_S,
    Case,
    load_paper_table,
    paper_value,
)
from pantograph_control.tools.study.schema import RunRecord

__all__ = ["RunOutput", "error_record", "simulate_case", "run_cases", "node_parameters",
           "run_through_nodes", "nodes_runner"]


@dataclass
class RunOutput:
    """What a runner returns: the record (without paper number) and the time series."""

    record: RunRecord
    series: dict = field(default_factory=dict)  # t_s, ee_desired_m, ee_actual_m, force_N (numpy)


def _record_from_series(case: Case, series: dict, *, backend: str, status: str, message: str,
                        gains: dict, wall_time_s: float, force_limit_N, period_s: float) -> RunRecord:
    """Measure the series with the core's definitions (shared by every backend and the report).

    ``period_s`` is the control period [s] of the series' samples (the force rate's step).
    """
    t = np.asarray(series["t_s"], dtype=float)
    keep = t >= 0.0  # a settle pre-roll (t < 0) is not part of the run
    m = compute_metrics(t, series["ee_actual_m"], series["ee_desired_m"], series["force_N"], period_s,
                        force_limit_N, start_window_s=TRANSIENT_S)
    t = t[keep]
    return RunRecord(
        run_id=case.run_id,
        controller=case.controller,
        trajectory=case.trajectory,
        payload_kg=float(case.payload_kg),
        noise=case.noise_variance_m2 > 0,
        noise_variance_m2=float(case.noise_variance_m2),
        velocity_source=case.velocity_source,
        payload_estimation=case.payload_estimation,
        backend=backend,
        status=status,
        message=message,
        max_ee_error_m=m.max_error_m,
        rms_ee_error_m=m.rms_error_m,
        max_ee_error_axis_m=m.max_error_axis_m.tolist(),
        peak_force_N=m.peak_force_N.tolist(),
        transient={"window_s": TRANSIENT_S, "max_ee_error_m": m.start_max_error_m},
        steady={"max_ee_error_m": m.steady_max_error_m, "rms_ee_error_m": m.steady_rms_error_m},
        chatter={"force_rate_rms_N_s": m.rms_force_rate_N_s.tolist(), "saturation_share": m.saturation_fraction},
        start=START_DESCRIPTION,
        gains=gains,
        paper_max_ee_error_m=None,
        duration_s=float(t[-1] - t[0]),
        wall_time_s=float(wall_time_s),
    )


def error_record(case: Case, message: str, backend: str) -> RunRecord:
    """A record for a run that produced nothing (an exception)."""
    nan3 = [math.nan] * 3
    return RunRecord(
        run_id=case.run_id, controller=case.controller, trajectory=case.trajectory,
        payload_kg=float(case.payload_kg), noise=case.noise_variance_m2 > 0,
        noise_variance_m2=float(case.noise_variance_m2), velocity_source=case.velocity_source,
        payload_estimation=case.payload_estimation, backend=backend, status="error", message=message,
        max_ee_error_m=math.nan, rms_ee_error_m=math.nan, max_ee_error_axis_m=nan3, peak_force_N=nan3,
        transient={"window_s": TRANSIENT_S, "max_ee_error_m": math.nan},
        steady={"max_ee_error_m": math.nan, "rms_ee_error_m": math.nan},
        chatter={"force_rate_rms_N_s": nan3, "saturation_share": math.nan},
        start=START_DESCRIPTION, gains={}, paper_max_ee_error_m=None,
        duration_s=math.nan, wall_time_s=math.nan,
    )


def _case_settings(config_path):
    from pantograph_control.core.settings import load_settings

    return load_settings(config_path)


def simulate_case(case: Case, config_path=None) -> RunOutput:
    """Run ``case`` in-process: ``run_closed_loop`` on the PyBullet plant.

    Parameters
    ----------
    case : Case
    config_path : path, optional
        Parameter YAML (default: the package's ``config/pantograph.yaml``).
    """
    from pantograph_control.core.composition import build_control_stack
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.closed_loop import run_closed_loop
    from pantograph_control.core.payload_estimation import PayloadEstimationSettings
    from pantograph_control.core.trajectories import make_trajectory
    from pantograph_sim.plant import Plant, PlantSettings

    settings = _case_settings(config_path)
    rate = settings.rates.control_hz
    kinematics = PantographKinematics(settings.geometry)
    limits = settings.actuators.force_limit_N
    # The model assumes payload_kg of the file; "kalman": a model-based observer on the same model;
    # -pe: the payload estimator updates that model's payload and inertia error.
    stack = build_control_stack(
        settings, controller_type=case.controller, use_estimator=case.velocity_source == "kalman",
        estimator_type=OBSERVER_TYPE,
        payload_estimation=PayloadEstimationSettings(enabled=True) if case.payload_estimation else None)
    trajectory = make_trajectory(case.trajectory, settings.trajectories, kinematics)
    plant_settings = dataclasses.replace(settings.plant or PlantSettings(),
                                         noise_variance_m2=float(case.noise_variance_m2))
    wall0 = time.perf_counter()
    with Plant(settings, plant=plant_settings, payload_kg=case.payload_kg) as plant:
        result = run_closed_loop(stack.controller, trajectory, plant, rate, estimator=stack.estimator,
                                 kinematics=kinematics, force_limit_N=limits,
                                 payload_estimator=stack.payload_estimator)
    wall = time.perf_counter() - wall0
    series = {"t_s": result.t, "ee_desired_m": result.E_des, "ee_actual_m": result.E,
              "force_N": result.f, "q_m": result.q, "q_des_m": result.q_des}
    if result.payload_estimate_kg is not None:  # (estimate, applied to the model) [kg]: the estimate
        series["payload_estimate_kg"] = result.payload_estimate_kg[:, 0]
    record = _record_from_series(
        case, series, backend="in-process", status="failed" if result.failure else "ok",
        message=result.failure or "", gains=settings.controller.gains(case.controller).to_mapping(),
        wall_time_s=wall, force_limit_N=limits, period_s=settings.rates.control_period_s,
    )
    return RunOutput(record, series)


def _guarded(runner: Callable[..., RunOutput], case: Case, config_path, backend: str) -> RunOutput:
    """Run one case; an exception becomes an ``error`` record instead of ending the study."""
    try:
        return runner(case, config_path)
    except Exception as exc:  # noqa: BLE001 - one bad run must not lose the others
        detail = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return RunOutput(error_record(case, detail, backend), {})


def run_cases(cases: Sequence[Case], *, runner: Callable[..., RunOutput] = simulate_case,
              config_path=None, jobs: int | None = None, out_dir=None, progress: bool = True,
              backend: str = "in-process") -> list[RunRecord]:
    """Run ``cases`` over ``jobs`` processes (1: in this process), with a progress bar.

    Time series are saved to ``out_dir/series/<run_id>.npz`` when ``out_dir`` is given.
    Records come back in the order of ``cases``.
    """
    from tqdm import tqdm

    jobs = max(1, int(jobs or os.cpu_count() or 1))
    table = load_paper_table()
    outputs: dict[int, RunOutput] = {}
    bar = tqdm(total=len(cases), desc="runs", unit="run", disable=not progress, file=sys.stderr)
    if jobs == 1 or len(cases) == 1:
        for i, case in enumerate(cases):
            bar.set_postfix_str(case.run_id)
            outputs[i] = _guarded(runner, case, config_path, backend)
            bar.update()
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = {pool.submit(_guarded, runner, case, config_path, backend): i
                       for i, case in enumerate(cases)}
            for future in as_completed(futures):
                i = futures[future]
                outputs[i] = future.result()
                bar.set_postfix_str(cases[i].run_id)
                bar.update()
    bar.close()
    records = []
    for i, case in enumerate(cases):
        output = outputs[i]
        output.record.paper_max_ee_error_m = paper_value(table, case)
        if out_dir is not None and output.series:
            series_dir = Path(out_dir) / "series"
            series_dir.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(series_dir / f"{case.run_id}.npz",
                                **{k: np.asarray(v) for k, v in output.series.items()})
        records.append(output.record)
    return records


# -------------------------------------------------------------- through nodes
def _ros_float(value: float) -> str:
    """A float as a ROS ``-p`` value that stays a double (``4`` would become an integer)."""
    text = repr(float(value))
    return text if ("." in text or "e" in text or "inf" in text or "nan" in text) else text + ".0"


def node_parameters(case: Case) -> dict[str, dict]:
    """The ``-p`` overrides of each node for ``case`` (everything else comes from the file).

    Lockstep, so the controller and the trajectory node run on the plant's ``/clock``
    (``use_sim_time``, :func:`pantograph_control.tools.launcher.node_overrides`).
    """
    from pantograph_control.tools.launcher import node_overrides

    common = {"clock_mode": "lockstep"}
    sim_time = node_overrides("lockstep")
    parameters = {
        # The plant carries the real payload and the measurement noise, and starts on the
        # trajectory's first point; the controller's model keeps the file's payload.
        "plant": {**common, "trajectory.name": case.trajectory, "payload_kg": _ros_float(case.payload_kg),
                  "plant.noise_variance_m2": _ros_float(case.noise_variance_m2)},
        "controller": {**common, "controller.type": case.controller,
                       "estimator.type": OBSERVER_TYPE if case.velocity_source == "kalman" else "measured"},
        "trajectory": {**common, "trajectory.name": case.trajectory},
    }
    return {name: {**sim_time.get(name, {}), **values} for name, values in parameters.items()}


def run_through_nodes(case: Case, config_path=None, *, bag_dir=None, domain_id: int | None = None,
                      timeout_s: float | None = None, output=None, progress: bool = False) -> RunOutput:
    """Run ``case`` through the three nodes in lockstep, recorded to a bag, measured from it.

    Order: the recorder subscribes first (with the nodes' lockstep QoS, before any
    publisher exists); then the plant starts (it publishes its state at t = 0 and
    only re-sends it until answered); once the recorder has matched the plant's
    publishers, the controller starts (it answers only once it has a trajectory
    window); once the recorder has matched the controller's publishers, the
    trajectory node starts, and its first window starts the lockstep exchange. The run
    is stopped once the recorded ``tracking_error`` reaches the trajectory's end
    time; samples after it are not measured. rclpy, the launcher and the recorder
    are imported here only.

    Parameters
    ----------
    case : Case
    config_path : path, optional
        Parameter YAML (default: the package's).
    bag_dir : path, optional
        Where the bag goes (default: a temporary directory, deleted afterwards).
    domain_id : int, optional
        ROS domain of the run (default: ``$ROS_DOMAIN_ID`` or one derived from the pid).
    timeout_s : float, optional
        Wall-clock bound of the whole run [s] (default: 60 s + 40x the simulated time).
    output : file, optional
        Where the nodes' output lines go (default: discarded).
    progress : bool
        Show a progress bar of the simulated time.
    """
    import shutil
    import tempfile

    from pantograph_control.core.config import DEFAULT_CONFIG, find_share_file
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.tools.launcher import ManagedProcess, node_command, stop_all
    from pantograph_control.tools.recording import ARCHITECTURE_TOPICS, BagRecorder, architecture_subscriptions
    from pantograph_control.tools.report import ReportError, read_bag
    from pantograph_control.core.trajectories import make_trajectory

    settings = _case_settings(config_path)
    params_file = Path(config_path) if config_path else find_share_file(DEFAULT_CONFIG)
    kinematics = PantographKinematics(settings.geometry)
    end_s = make_trajectory(case.trajectory, settings.trajectories, kinematics).end_time_s
    end_ns = int(round(end_s * 1e9))
    if domain_id is None:
        domain_id = int(os.environ.get("ROS_DOMAIN_ID", 100 + os.getpid() % 100))
    if timeout_s is None:
        timeout_s = 60.0 + 40.0 * end_s
    temporary = bag_dir is None
    work = Path(tempfile.mkdtemp(prefix="pantograph_run_")) if temporary else Path(bag_dir).parent
    bag = work / case.run_id if temporary else Path(bag_dir)
    if bag.exists():
        shutil.rmtree(bag)
    work.mkdir(parents=True, exist_ok=True)

    known = architecture_subscriptions("lockstep")
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1")
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    root = str(Path(__file__).resolve().parents[3])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    parameters = node_parameters(case)
    # Receive time as bag time (as ros2 bag record); the report reads the header stamps (sim time).
    recorder = BagRecorder(bag, ARCHITECTURE_TOPICS, params_file=params_file, stamp="receive",
                           domain_id=domain_id, known_topics=known,
                           custom_data={"pantograph.run_id": case.run_id, "pantograph.clock_mode": "lockstep"})
    processes = []
    failure = ""
    wall0 = time.perf_counter()
    deadline = time.monotonic() + timeout_s

    from tqdm import tqdm

    bar = tqdm(total=round(end_s, 3), unit="sim s", desc=case.run_id, disable=not progress, mininterval=1.0,
               file=sys.stderr, bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.3f}/{total:.3f} sim s [{elapsed}]")

    def wait_for(predicate, what: str) -> None:
        while not predicate():
            stamp = recorder.latest_stamp_ns("/pantograph/tracking_error")
            if stamp is not None:
                bar.update(round(min(stamp, end_ns) * 1e-9 - bar.n, 3))
            dead = [p.name for p in processes if p.poll() is not None]
            if dead:
                tail = " | ".join(processes[[p.name for p in processes].index(dead[0])].lines[-5:])
                raise RuntimeError(f"{dead[0]} node exited while waiting for {what}: {tail}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"no {what} within {timeout_s:.0f} s")
            time.sleep(0.02)

    plant_topics = ["/pantograph/joint_states", "/pantograph/end_effector", "/clock"]
    controller_topics = [f"/pantograph/{t}" for t in
                         ("force_command", "desired_end_effector", "actual_end_effector", "tracking_error")]
    recorder.start()
    try:
        # Every publisher must be matched before the exchange starts: lockstep runs at once, and
        # what is published before matching is never delivered. The plant only re-sends its
        # t = 0 state until answered, and the controller answers only once it has a trajectory
        # window, so the trajectory node, started last, starts the run.
        for name, ready, what in (
            ("plant", lambda: all(recorder.matched_publishers(t) > 0 for t in plant_topics),
             "the plant's publishers"),
            ("controller", lambda: all(recorder.matched_publishers(t) > 0 for t in controller_topics),
             "the controller's publishers"),
            ("trajectory", lambda: (recorder.latest_stamp_ns("/pantograph/tracking_error") or -1) >= end_ns,
             f"tracking error up to t = {end_s:g} s"),
        ):
            command = node_command(name, params_file, parameters[name])
            processes.append(ManagedProcess(name, command, env=env, output=output))
            wait_for(ready, what)
        recorder.snapshot_parameters()  # while the nodes still answer
    except (RuntimeError, TimeoutError) as exc:
        failure = str(exc)
    finally:
        bar.close()
        stop_all(processes, grace_s=5.0)
        recorder.stop()
    wall = time.perf_counter() - wall0
    try:
        # A lockstep bag with a gap is refused: the run is then reported as failed, never patched up.
        run = read_bag(bag, label=case.controller, t0_ns=0)
    except ReportError as exc:
        raise RuntimeError(f"the bag of {case.run_id} is not a complete record: {exc}") from exc
    finally:
        if temporary:
            shutil.rmtree(work, ignore_errors=True)
    keep = run.t_s <= end_s + 1e-9
    t = run.t_s[keep]
    notes = []
    expected = int(round(end_s * settings.rates.control_hz)) + 1
    if not failure and len(t) < expected:
        failure = f"{expected - len(t)} of {expected} tracking samples not recorded"
    q_index = np.clip(np.searchsorted(run.joint_t_s, t), 0, max(len(run.joint_t_s) - 1, 0))
    if not failure and not np.array_equal(run.joint_t_s[q_index], t):
        failure = "joint_states lacks samples of the run"
    series = {"t_s": t, "ee_desired_m": run.ee_desired_m[keep], "ee_actual_m": run.ee_actual_m[keep],
              "force_N": run.force_N[keep], "q_m": run.joint_q_m[q_index]}
    if not failure and len(t) and t[0] > 0.5 / settings.rates.control_hz:
        failure = f"the bag starts at t = {t[0]:.4f} s (first samples not recorded)"
    if case.noise_variance_m2 > 0 and not run.info.get("error_against", "").startswith("plant"):
        # Without the plant's end_effector topic in the bag, E is the controller's measured (noisy)
        # end-effector, so the error includes the magnified measurement noise (in-process uses the true E).
        notes.append("error against the measured (noisy) end-effector position")
    note = "; ".join(notes)
    record = _record_from_series(
        case, series, backend="nodes", status="failed" if failure else "ok", message="; ".join(m for m in (failure, note) if m),
        gains=settings.controller.gains(case.controller).to_mapping(), wall_time_s=wall,
        force_limit_N=settings.actuators.force_limit_N, period_s=settings.rates.control_period_s,
    )
    return RunOutput(record, series)


def nodes_runner(case: Case, config_path=None) -> RunOutput:
    """:func:`run_through_nodes` for :func:`run_cases`; a ``-pe`` case is refused (the node has no estimator)."""
    if case.payload_estimation:
        raise ValueError(f"{case.run_id}: payload estimation runs in-process only (the controller node has none)")
    return run_through_nodes(case, config_path)
