"""Running the study's cases in-process on the PyBullet plant, and the settings they run with (loaded once)."""

from __future__ import annotations

import math
import os
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from pantograph_control.core.closed_loop import compute_metrics
from pantograph_control.tools.study.commanded import commanded_motion
from pantograph_control.tools.study.plan import (
    NOISE_FREE_GAINS, OBSERVER_TYPE, START_DESCRIPTION, TRANSIENT_S, Case, gains_file, load_paper_table, paper_value
)
from pantograph_control.tools.study.schema import RunRecord

__all__ = ["RunOutput", "StudySettings", "load_study_settings", "record_from_series", "measured_record",
           "error_record", "simulate_case", "run_cases"]


@dataclass
class RunOutput:
    """What a runner returns: the record (without paper number) and the time series."""

    record: RunRecord
    series: dict = field(default_factory=dict)  # t_s, ee_desired_m, ee_actual_m, force_N (numpy)


def _record(case: Case, backend: str, **measured) -> RunRecord:
    """The record of ``case``: the fields the case and the backend set, and ``measured``."""
    change = None if case.payload_change_s is None else {"at_s": float(case.payload_change_s), "before_kg": 0.0}
    return RunRecord(run_id=case.run_id, controller=case.controller, trajectory=case.trajectory,
                     payload_kg=float(case.payload_kg), noise=case.noise_variance_m2 > 0,
                     noise_variance_m2=float(case.noise_variance_m2), velocity_source=case.velocity_source,
                     payload_estimation=case.payload_estimation, backend=backend, start=START_DESCRIPTION,
                     paper_max_ee_error_m=None, noise_seed=case.noise_seed, cell_id=case.cell_id,
                     command=case.command, payload_change=change, **measured)


def record_from_series(case: Case, series: dict, *, backend: str, status: str, message: str,
                       gains: dict, wall_time_s: float, force_limit_N, period_s: float,
                       gains_source: str = "") -> RunRecord:
    """Measure the series with the core's definitions (every backend and the report); ``period_s`` [s]: the
    samples' control period; ``gains_source``: the file(s) of the gains (:meth:`StudySettings.gains_source`)."""
    t = np.asarray(series["t_s"], dtype=float)
    m = compute_metrics(t, series["ee_actual_m"], series["ee_desired_m"], series["force_N"], period_s,
                        force_limit_N, start_window_s=TRANSIENT_S)
    t = t[t >= 0.0]  # a settle pre-roll (t < 0) is not part of the run
    return _record(
        case, backend, status=status, message=message, max_ee_error_m=m.max_error_m, rms_ee_error_m=m.rms_error_m,
        max_ee_error_axis_m=m.max_error_axis_m.tolist(), peak_force_N=m.peak_force_N.tolist(),
        transient={"window_s": TRANSIENT_S, "max_ee_error_m": m.start_max_error_m},
        steady={"max_ee_error_m": m.steady_max_error_m, "rms_ee_error_m": m.steady_rms_error_m},
        chatter={"force_rate_rms_N_s": m.rms_force_rate_N_s.tolist(), "saturation_share": m.saturation_fraction},
        gains=gains, duration_s=float(t[-1] - t[0]), wall_time_s=float(wall_time_s), gains_file=gains_source)


def error_record(case: Case, message: str, backend: str) -> RunRecord:
    """A record for a run that produced nothing (an exception)."""
    nan, nan3 = math.nan, [math.nan] * 3
    return _record(case, backend, status="error", message=message, max_ee_error_m=nan, rms_ee_error_m=nan,
                   max_ee_error_axis_m=nan3, peak_force_N=nan3,
                   transient={"window_s": TRANSIENT_S, "max_ee_error_m": nan},
                   steady={"max_ee_error_m": nan, "rms_ee_error_m": nan},
                   chatter={"force_rate_rms_N_s": nan3, "saturation_share": nan},
                   gains={}, duration_s=nan, wall_time_s=nan, gains_file="")


@dataclass(frozen=True)
class StudySettings:
    """The study's parameter files, loaded once, alone and under each gains overlay; picklable (it goes to the
    workers whole). ``config_files`` go to the nodes and beside a bag, never read again; ``label`` names them in
    ``results.json``; ``layered``: ``{gains_file(case): Settings}`` (None: the files alone)."""

    config_files: tuple
    label: str
    layered: dict
    overlay_files: dict

    def settings(self, case: Case | None = None):
        """The settings ``case`` runs with (no case: the files')."""
        return self.layered[None if case is None else gains_file(case)]

    def files(self, case: Case) -> list[Path]:
        """The parameter files of ``case``, in the order they are layered."""
        overlay = gains_file(case)
        return [*self.config_files] + ([] if overlay is None else [self.overlay_files[overlay]])

    def gains_source(self, case: Case) -> str:
        """``results.json``'s ``gains_file``: the parameter file(s), and the overlay after them if any."""
        return " + ".join(filter(None, (self.label, gains_file(case))))


def load_study_settings(*config_paths) -> StudySettings:
    """Load ``config_paths`` (layered; none: the package's file) alone and under each gains overlay of the plan
    (:data:`~pantograph_control.tools.study.plan.NOISE_FREE_GAINS`, layered as one more ``--params-file``)."""
    from pantograph_control.core.parameter_file import DEFAULT_CONFIG, find_share_file
    from pantograph_control.core.settings import load_settings

    files = tuple(Path(p) for p in config_paths) or (find_share_file(DEFAULT_CONFIG),)
    overlays = {NOISE_FREE_GAINS: find_share_file(NOISE_FREE_GAINS)}
    layered = {None: load_settings(*files), **{name: load_settings(*files, path) for name, path in overlays.items()}}
    return StudySettings(files, " + ".join(map(str, config_paths)) or DEFAULT_CONFIG, layered, overlays)


def simulate_case(case: Case, study: StudySettings | None = None, *, duration_s: float | None = None) -> RunOutput:
    """Run ``case`` in-process: ``run_closed_loop`` on the PyBullet plant (``study`` default:
    :func:`load_study_settings`); ``duration_s`` [s] stops early (default: the trajectory's end; a commanded
    motion's end plus its tail)."""
    from pantograph_control.core.composition import build_control_stack
    from pantograph_control.core.payload_estimation import PayloadEstimationSettings
    from pantograph_control.core.perturbations import PayloadChange
    from pantograph_control.tools.simulate import run_stack

    study = study if study is not None else load_study_settings()
    settings = study.settings(case)
    # The model assumes payload_kg of the file; "kalman": a model-based observer on the same model;
    # -pe: the payload estimator updates that model's payload and inertia error.
    stack = build_control_stack(
        settings, controller_type=case.controller, use_estimator=case.velocity_source == "kalman",
        estimator_type=OBSERVER_TYPE,
        payload_estimation=PayloadEstimationSettings(enabled=True) if case.payload_estimation else None)
    trajectory = case.trajectory
    if case.command is not None:  # the commanded motion, accepted at t = 0 as the trajectory node would
        trajectory, motion_s = commanded_motion(settings, case.command)
        duration_s = motion_s if duration_s is None else duration_s
    at = None if case.payload_change_s is None else int(round(case.payload_change_s * settings.rates.control_hz))
    wall0 = time.perf_counter()
    result = run_stack(
        settings, stack, trajectory, duration_s=duration_s, noise_variance_m2=case.noise_variance_m2,
        noise_seed=case.noise_seed, payload_kg=case.payload_kg if at is None else 0.0,
        wrap=None if at is None else lambda plant: PayloadChange(plant, at, case.payload_kg))
    wall = time.perf_counter() - wall0
    series = {"t_s": result.t, "ee_desired_m": result.E_des, "ee_actual_m": result.E,
              "force_N": result.f, "q_m": result.q, "q_des_m": result.q_des}
    if result.payload_estimate_kg is not None:  # (estimate, applied to the model) [kg]: the estimate
        series["payload_estimate_kg"] = result.payload_estimate_kg[:, 0]
    return RunOutput(measured_record(case, study, series, "in-process", result.failure or "", wall), series)


def measured_record(case: Case, study: StudySettings, series: dict, backend: str, failure: str, wall_time_s: float,
                    note: str = "") -> RunRecord:
    """:func:`record_from_series` of a run of ``case`` with the settings of ``study``; ``failure`` (``""``:
    none) and ``note`` make its message."""
    settings = study.settings(case)
    return record_from_series(
        case, series, backend=backend, status="failed" if failure else "ok",
        message="; ".join(m for m in (failure, note) if m), gains=settings.controller.gains(case.controller).to_mapping(),
        wall_time_s=wall_time_s, force_limit_N=settings.actuators.force_limit_N,
        period_s=settings.rates.control_period_s, gains_source=study.gains_source(case))


def _guarded(runner: Callable[..., RunOutput], case: Case, study: StudySettings, backend: str) -> RunOutput:
    """Run one case; an exception becomes an ``error`` record instead of ending the study."""
    try:
        return runner(case, study)
    except Exception as exc:  # noqa: BLE001 - one bad run must not lose the others
        detail = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return RunOutput(error_record(case, detail, backend), {})


def run_cases(cases: Sequence[Case], *, runner: Callable[..., RunOutput] = simulate_case,
              study: StudySettings | None = None, jobs: int | None = None, out_dir=None, progress: bool = True,
              backend: str = "in-process") -> list[RunRecord]:
    """Run ``cases`` (``runner(case, study)`` each; ``study`` default: :func:`load_study_settings`) over ``jobs``
    processes (1: in this process), with a progress bar; records in the order of ``cases``, time series saved
    to ``out_dir/series/<run_id>.npz`` when ``out_dir`` is given."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from pantograph_control.tools.progress import progress_bar

    study = study if study is not None else load_study_settings()
    jobs = max(1, int(jobs or os.cpu_count() or 1))
    outputs: dict[int, RunOutput] = {}
    bar = progress_bar(len(cases), desc="runs", unit="run", disable=not progress)
    if jobs == 1 or len(cases) == 1:
        for i, case in enumerate(cases):
            bar.set_postfix_str(case.run_id)
            outputs[i] = _guarded(runner, case, study, backend)
            bar.update()
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = {pool.submit(_guarded, runner, case, study, backend): i for i, case in enumerate(cases)}
            for future in as_completed(futures):
                outputs[i := futures[future]] = future.result()
                bar.set_postfix_str(cases[i].run_id)
                bar.update()
    bar.close()
    table = load_paper_table()
    for i, case in enumerate(cases):
        outputs[i].record.paper_max_ee_error_m = paper_value(table, case)
        if out_dir is not None and outputs[i].series:
            (Path(out_dir) / "series").mkdir(parents=True, exist_ok=True)
            np.savez_compressed(Path(out_dir) / "series" / f"{case.run_id}.npz",
                                **{k: np.asarray(v) for k, v in outputs[i].series.items()})
    return [outputs[i].record for i in range(len(cases))]
