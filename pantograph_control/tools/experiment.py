"""The paper's simulation study (section 7, Table 3) and more, run in parallel, tabulated and plotted.

``pantograph_experiment --out DIR [--through-nodes] [--jobs N] [--quick]`` runs

* the three controllers (``ffopid``, ``ipid``, ``nric``) on ``sine_2``,
  ``sine_6``, ``sine_20`` and ``quintic`` at 0 and 4 kg (Table 3);
* ``pick_and_place`` for the three controllers at 0 and 4 kg (the paper gives
  FFOPID at 4 kg: 0.1 mm);
* the noise case: ``sine_20`` at 0 kg with Gaussian noise of variance 1e-9 m^2
  on the measured slider positions, once with the velocity *estimated* from
  the noisy positions by the core's Kalman estimator (``velocity_source:
  kalman``, with the desired acceleration as its hint, as in the controller node)
  and once with the plant's own velocity (``velocity_source: plant``);

and writes into ``DIR``:

* ``results.json``: one record per run (schema: :class:`RunRecord`, checked
  by :func:`validate_record`; documented in docs/reproducing.md);
* ``results.md``: our maximum errors beside the paper's Table 3 (from
  ``pantograph_control/data/paper_table3.yaml``), then every run with its
  RMS error, start-transient / steady split, peak forces and chatter;
* ``plots/<case>/{ee_path,joint_error,forces}.png``: the three controllers
  overlaid per case (the paper's figures), and ``table3.png`` (ours vs paper);
* ``series/<run>.npz``: the time series of every run.

How each run starts (the same in-process and through the nodes): the plant is
put at rest exactly on the trajectory's first point, the controller and the
estimator are reset on the first measurement (cold integrators, so a
controller without a model must first build up its gravity force), and the
trajectory holds that point until its ``start_time_s``. The *transient* is the
first :data:`TRANSIENT_S` seconds, reported apart from the *steady* rest.

The controllers' nominal model assumes the payload of the config file
(``payload_kg``, 0 kg): the 4 kg runs test robustness to an unmodelled payload,
as in the paper. Every controller uses its own gains from the same file
(``controller.<name>``), recorded in each result.

In-process (default) a run is :func:`pantograph_control.core.closed_loop.run_closed_loop`
on the PyBullet plant (:class:`pantograph_sim.plant.Plant`), runs spread over
``--jobs`` processes. ``--through-nodes`` runs each case through the three
ROS nodes in lockstep (:mod:`pantograph_control.tools.launcher`), records a bag and
measures it with the report's reader: the same definitions, so both paths
must give the same numbers (rclpy is imported only on that path).

``python -m pantograph_control.tools.experiment demo --out DIR`` is the short demo:
one representative case with FFOPID through the nodes (in-process if the nodes
are not available), recorded to a bag, reported, in well under two minutes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from pantograph_control.tools.report import RunSeries, compute_metrics

__all__ = [
    "CONTROLLERS",
    "TABLE3_TRAJECTORIES",
    "PAYLOADS_KG",
    "NOISE_VARIANCE_M2",
    "TRANSIENT_S",
    "SCHEMA_VERSION",
    "Case",
    "RunRecord",
    "SchemaError",
    "validate_record",
    "validate_results",
    "plan_cases",
    "load_paper_table",
    "simulate_case",
    "run_cases",
    "write_outputs",
    "main",
]

CONTROLLERS = ("ffopid", "ipid", "nric")
TABLE3_TRAJECTORIES = ("sine_2", "sine_6", "sine_20", "quintic")
PAYLOADS_KG = (0.0, 4.0)
NOISE_VARIANCE_M2 = 1.0e-9
VELOCITY_SOURCES = ("plant", "kalman")
#: The estimator behind the ``kalman`` velocity source, in-process and through the nodes alike.
OBSERVER_TYPE = "kalman_disturbance"
#: Start transient reported apart [s] (the simulation's start window).
TRANSIENT_S = 0.1
SCHEMA_VERSION = 1
BACKENDS = ("in-process", "nodes", "synthetic")


# ------------------------------------------------------------------- cases
@dataclass(frozen=True)
class Case:
    """One run of the study.

    Attributes
    ----------
    controller : str
        ``ffopid``, ``ipid`` or ``nric``.
    trajectory : str
        A trajectory name of ``config/pantograph.yaml``.
    payload_kg : float
        Real payload at E [kg] (the controller's model does not know it).
    noise_variance_m2 : float
        Variance of the Gaussian noise on the measured slider positions [m^2].
    velocity_source : str
        ``plant``: the controller sees the plant's velocity; ``kalman``: the
        velocity estimated from the (noisy) positions by the core's estimator.
    payload_estimation : bool
        The controller's model gets the online payload estimate
        (:mod:`pantograph_control.core.payload_estimation`); run id ends in ``-pe``.
    """

    controller: str
    trajectory: str
    payload_kg: float
    noise_variance_m2: float = 0.0
    velocity_source: str = "plant"
    payload_estimation: bool = False

    @property
    def run_id(self) -> str:
        """File-name-safe unique name, e.g. ``ffopid-sine_20-0kg-noise-kalman``."""
        name = f"{self.controller}-{self.trajectory}-{self.payload_kg:g}kg"
        if self.noise_variance_m2 > 0:
            name += "-noise"
        if self.noise_variance_m2 > 0 or self.velocity_source != "plant":
            name += f"-{self.velocity_source}"
        if self.payload_estimation:
            name += "-pe"
        return name

    @property
    def group(self) -> str:
        """The case without the controller: the runs overlaid on one set of plots."""
        return self.run_id.split("-", 1)[1]


#: The controllers whose nominal model can use the payload estimate (IPID has none).
MODEL_BASED_CONTROLLERS = ("ffopid", "nric")


def plan_cases(quick: bool = False, payload_estimation: bool = True) -> list[Case]:
    """Every run of the study (``quick``: a small subset with the same kinds of runs).

    The quick subset: the three controllers on ``sine_20`` and ``quintic`` at
    0 kg, FFOPID on ``pick_and_place`` at 4 kg and FFOPID's noise pair.
    With ``payload_estimation``, every run of a model-based controller is
    repeated with the online payload estimate (``-pe``).
    """
    cases = _plain_cases(quick)
    if payload_estimation:
        cases += [dataclasses.replace(c, payload_estimation=True) for c in cases
                  if c.controller in MODEL_BASED_CONTROLLERS]
    return cases


def _plain_cases(quick: bool) -> list[Case]:
    """The paper's controllers as printed (no payload estimation)."""
    cases: list[Case] = []
    if quick:
        for trajectory in ("sine_20", "quintic"):
            cases += [Case(c, trajectory, 0.0) for c in CONTROLLERS]
        cases.append(Case("ffopid", "pick_and_place", 4.0))
        cases += [Case("ffopid", "sine_20", 0.0, NOISE_VARIANCE_M2, v) for v in VELOCITY_SOURCES]
        return cases
    for trajectory in TABLE3_TRAJECTORIES + ("pick_and_place",):
        for payload in PAYLOADS_KG:
            cases += [Case(c, trajectory, payload) for c in CONTROLLERS]
    for source in VELOCITY_SOURCES:
        for payload in PAYLOADS_KG:
            cases += [Case(c, "sine_20", payload, NOISE_VARIANCE_M2, source) for c in CONTROLLERS]
    return cases


# ------------------------------------------------------------------ schema
class SchemaError(ValueError):
    """A results record does not match :class:`RunRecord`; the message names the field."""


@dataclass
class RunRecord:
    """One record of ``results.json``; every field carries its unit in its name.

    Attributes
    ----------
    run_id, controller, trajectory : str
    payload_kg : float
        Real payload [kg].
    noise : bool
        Whether measured positions were noisy.
    noise_variance_m2 : float
        Their noise variance [m^2] (0 without noise).
    velocity_source : str
        ``plant`` or ``kalman`` (see :class:`Case`).
    payload_estimation : bool
        Whether the controller's model used the online payload estimate.
    backend : str
        ``in-process``, ``nodes`` (or ``synthetic`` in tests).
    status : str
        ``ok``; ``failed`` (the plant left the workspace or diverged: metrics
        cover the samples up to then); ``error`` (no metrics; see ``message``).
    message : str
        Why a run failed, else empty.
    max_ee_error_m, rms_ee_error_m : float
        ``max_t |E_des - E|`` and its RMS over ``t >= 0`` [m].
    max_ee_error_axis_m : list of 3 floats
        Per-axis maximum of ``|E_des - E|`` [m].
    peak_force_N : list of 3 floats
        ``max_t |f_i|`` [N].
    transient : dict
        ``{"window_s", "max_ee_error_m"}``: the first ``window_s`` seconds.
    steady : dict
        ``{"max_ee_error_m", "rms_ee_error_m"}``: after the transient.
    chatter : dict
        ``{"force_rate_rms_N_s": [3], "saturation_share": float}``.
    start : str
        How the run starts.
    gains : dict
        The controller's gains, as in the YAML file.
    paper_max_ee_error_m : float or None
        Table 3's number for this case, if the paper gives one [m].
    duration_s, wall_time_s : float
        Simulated [s] and wall-clock [s] time of the run.
    schema_version : int
    """

    run_id: str
    controller: str
    trajectory: str
    payload_kg: float
    noise: bool
    noise_variance_m2: float
    velocity_source: str
    payload_estimation: bool
    backend: str
    status: str
    message: str
    max_ee_error_m: float
    rms_ee_error_m: float
    max_ee_error_axis_m: list
    peak_force_N: list
    transient: dict
    steady: dict
    chatter: dict
    start: str
    gains: dict
    paper_max_ee_error_m: float | None
    duration_s: float
    wall_time_s: float
    schema_version: int = SCHEMA_VERSION

    def as_dict(self) -> dict:
        """JSON-able dict (NaN becomes None, as JSON has no NaN)."""
        return _json_safe(dataclasses.asdict(self))


def _json_safe(value):
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


_NUMBER = (int, float)
_SUBFIELDS = {
    "transient": {"window_s": "number", "max_ee_error_m": "metric"},
    "steady": {"max_ee_error_m": "metric", "rms_ee_error_m": "metric"},
    "chatter": {"force_rate_rms_N_s": "vector", "saturation_share": "metric"},
}


def _check(name: str, value, kind: str, status: str) -> None:
    if kind == "number":
        if isinstance(value, bool) or not isinstance(value, _NUMBER):
            raise SchemaError(f"{name} must be a number, got {value!r}")
    elif kind == "metric":  # None only when the run produced no samples
        if value is None and status == "error":
            return
        if isinstance(value, bool) or not isinstance(value, _NUMBER) or value < 0:
            raise SchemaError(f"{name} must be a number >= 0, got {value!r}")
    elif kind == "vector":
        if not isinstance(value, list) or len(value) != 3:
            raise SchemaError(f"{name} must be a list of 3 numbers (x, y, z), got {value!r}")
        for i, v in enumerate(value):
            _check(f"{name}[{'xyz'[i]}]", v, "metric", status)


def validate_record(record: dict) -> None:
    """Check one ``results.json`` record against :class:`RunRecord`.

    Raises
    ------
    SchemaError
        Naming the first field that is missing, unknown or of the wrong type/range.
    """
    if not isinstance(record, dict):
        raise SchemaError(f"a record must be an object, got {type(record).__name__}")
    expected = {f.name for f in dataclasses.fields(RunRecord)}
    missing = sorted(expected - set(record))
    unknown = sorted(set(record) - expected)
    if missing:
        raise SchemaError(f"record {record.get('run_id', '?')}: missing field(s) {missing}")
    if unknown:
        raise SchemaError(f"record {record.get('run_id')}: unknown field(s) {unknown}")
    status = record["status"]
    if status not in ("ok", "failed", "error"):
        raise SchemaError(f"status must be ok, failed or error, got {status!r}")
    for name in ("run_id", "controller", "trajectory", "velocity_source", "backend", "message", "start"):
        if not isinstance(record[name], str):
            raise SchemaError(f"{name} must be a string, got {record[name]!r}")
    if record["controller"] not in CONTROLLERS:
        raise SchemaError(f"controller must be one of {CONTROLLERS}, got {record['controller']!r}")
    if record["velocity_source"] not in VELOCITY_SOURCES:
        raise SchemaError(f"velocity_source must be one of {VELOCITY_SOURCES}, got {record['velocity_source']!r}")
    if record["backend"] not in BACKENDS:
        raise SchemaError(f"backend must be one of {BACKENDS}, got {record['backend']!r}")
    for name in ("noise", "payload_estimation"):
        if not isinstance(record[name], bool):
            raise SchemaError(f"{name} must be true or false, got {record[name]!r}")
    _check("payload_kg", record["payload_kg"], "metric", "ok")
    _check("noise_variance_m2", record["noise_variance_m2"], "metric", "ok")
    if record["noise"] != (record["noise_variance_m2"] > 0):
        raise SchemaError("noise must be true exactly when noise_variance_m2 > 0")
    for name in ("max_ee_error_m", "rms_ee_error_m", "duration_s", "wall_time_s"):
        _check(name, record[name], "metric", status)
    for name in ("max_ee_error_axis_m", "peak_force_N"):
        _check(name, record[name], "vector", status)
    for name, sub in _SUBFIELDS.items():
        value = record[name]
        if not isinstance(value, dict) or set(value) != set(sub):
            raise SchemaError(f"{name} must be an object with exactly {sorted(sub)}, got {value!r}")
        for key, kind in sub.items():
            _check(f"{name}.{key}", value[key], kind, status)
    if not isinstance(record["gains"], dict):
        raise SchemaError(f"gains must be an object, got {record['gains']!r}")
    paper = record["paper_max_ee_error_m"]
    if paper is not None:
        _check("paper_max_ee_error_m", paper, "metric", "ok")
    if record["schema_version"] != SCHEMA_VERSION:
        raise SchemaError(f"schema_version must be {SCHEMA_VERSION}, got {record['schema_version']!r}")


def validate_results(document: dict) -> None:
    """Check a whole ``results.json`` document (``{"schema_version", "runs": [...], ...}``)."""
    if not isinstance(document, dict) or not isinstance(document.get("runs"), list):
        raise SchemaError("results.json must be an object with a list 'runs'")
    for record in document["runs"]:
        validate_record(record)


# ---------------------------------------------------------------- paper data
def load_paper_table() -> dict:
    """The paper's Table 3 (and pick-and-place) from the package data: ``{traj: {payload: {ctrl: m}}}``."""
    from importlib import resources

    import yaml

    text = resources.files("pantograph_control.data").joinpath("paper_table3.yaml").read_text("utf-8")
    document = yaml.safe_load(text)
    table = {}
    for trajectory, by_payload in document["max_ee_error_m"].items():
        table[trajectory] = {float(p): dict(v) for p, v in by_payload.items()}
    return table


def paper_value(table: dict, case: Case) -> float | None:
    """Table 3's number for ``case`` (noiseless only), or None."""
    if case.noise_variance_m2 > 0:
        return None
    value = table.get(case.trajectory, {}).get(float(case.payload_kg), {}).get(case.controller)
    return None if value is None else float(value)


START_DESCRIPTION = (
    "plant at rest on the trajectory's first point; controller and estimator reset on the first "
    "measurement (cold integrators); start point held until trajectories.start_time_s"
)


# ------------------------------------------------------------------- running
@dataclass
class RunOutput:
    """What a runner returns: the record (without paper number) and the time series."""

    record: RunRecord
    series: dict = field(default_factory=dict)  # t_s, ee_desired_m, ee_actual_m, force_N (numpy)


def _record_from_series(case: Case, series: dict, *, backend: str, status: str, message: str,
                        gains: dict, wall_time_s: float, force_limit_N) -> RunRecord:
    """Measure the series with the report's definitions (shared by every backend)."""
    t = np.asarray(series["t_s"], dtype=float)
    keep = t >= 0.0  # a settle pre-roll (t < 0) is not part of the run
    error = np.asarray(series["ee_desired_m"])[keep] - np.asarray(series["ee_actual_m"])[keep]
    m = compute_metrics(t[keep], error, t[keep], np.asarray(series["force_N"])[keep],
                        transient_s=TRANSIENT_S, force_limit_N=force_limit_N)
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
        max_ee_error_m=m.max_ee_error_m,
        rms_ee_error_m=m.rms_ee_error_m,
        max_ee_error_axis_m=m.max_ee_error_axis_m,
        peak_force_N=m.peak_force_N,
        transient={"window_s": TRANSIENT_S, "max_ee_error_m": m.transient_max_ee_error_m},
        steady={"max_ee_error_m": m.steady_max_ee_error_m, "rms_ee_error_m": m.steady_rms_ee_error_m},
        chatter={"force_rate_rms_N_s": m.force_rate_rms_N_s, "saturation_share": m.saturation_share},
        start=START_DESCRIPTION,
        gains=gains,
        paper_max_ee_error_m=None,
        duration_s=m.duration_s,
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
        max_ee_error_m=math.nan,
        rms_ee_error_m=math.nan, max_ee_error_axis_m=nan3, peak_force_N=nan3,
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
    from pantograph_control.core.controllers import make_controller
    from pantograph_control.core.dynamics import NominalPlant
    from pantograph_control.core.estimation import EstimatorSettings, make_estimator
    from pantograph_control.core.payload_estimation import CorrectedModel, PayloadEstimationSettings, PayloadEstimator
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.closed_loop import run_closed_loop
    from pantograph_control.core.trajectories import make_trajectory
    from pantograph_sim.plant import Plant, PlantSettings

    settings = _case_settings(config_path)
    rate = settings.rates.control_hz
    kinematics = PantographKinematics(settings.geometry)
    model = NominalPlant.from_settings(settings)  # payload_kg of the file: the model's assumption
    if case.payload_estimation:
        model = CorrectedModel(model)  # the estimator updates its payload and inertia error
    limits = settings.actuators.force_limit_N
    controller = make_controller(case.controller, settings.controller, model, rate, limits)
    trajectory = make_trajectory(case.trajectory, settings.trajectories, kinematics)
    plant_settings = dataclasses.replace(settings.plant or PlantSettings(),
                                         noise_variance_m2=float(case.noise_variance_m2))
    estimator = None
    if case.velocity_source == "kalman":
        est_settings = dataclasses.replace(settings.estimator or EstimatorSettings(), type=OBSERVER_TYPE)
        # A model-based observer: it predicts with the nominal model and the force applied last
        # (control_step.TrackingStep hands it over, in-process and in the controller node alike).
        estimator = make_estimator(est_settings, rate, model=model)
    payload_estimator = None
    if case.payload_estimation:
        payload_estimator = PayloadEstimator(model, rate, PayloadEstimationSettings(enabled=True),
                                             getattr(estimator, "velocity_increment_std_m_s", 0.0))
    wall0 = time.perf_counter()
    with Plant(settings, plant=plant_settings, payload_kg=case.payload_kg) as plant:
        result = run_closed_loop(controller, trajectory, plant, rate, estimator=estimator,
                                 kinematics=kinematics, force_limit_N=limits,
                                 payload_estimator=payload_estimator)
    wall = time.perf_counter() - wall0
    series = {"t_s": result.t, "ee_desired_m": result.E_des, "ee_actual_m": result.E,
              "force_N": result.f, "q_m": result.q, "q_des_m": result.q_des}
    if result.payload_estimate_kg is not None:
        series["payload_estimate_kg"] = result.payload_estimate_kg[:, 0]
    record = _record_from_series(
        case, series, backend="in-process", status="failed" if result.failure else "ok",
        message=result.failure or "", gains=settings.controller.gains(case.controller).to_mapping(),
        wall_time_s=wall, force_limit_N=limits,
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


# ------------------------------------------------------------------ outputs
def _mm(value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{1e3 * value:.3f}"


def table3_markdown(records: Sequence[RunRecord]) -> str:
    """Our max end-effector error beside the paper's Table 3 [mm], noiseless runs."""
    by_key = {(r.trajectory, r.payload_kg, r.controller): r for r in records
              if not r.noise and not r.payload_estimation}
    estimating = {(r.trajectory, r.payload_kg, r.controller): r for r in records
                  if not r.noise and r.payload_estimation}
    pe_columns = [c for c in ("nric", "ffopid") if any(k[2] == c for k in estimating)]
    table = load_paper_table()
    lines = [
        "| trajectory | payload | "
        + " | ".join(f"{c.upper()} paper | {c.upper()} ours" for c in ("nric", "ipid", "ffopid"))
        + "".join(f" | {c.upper()} ours + payload est." for c in pe_columns) + " |",
        "|---|---|" + "---|---|" * 3 + "---|" * len(pe_columns),
    ]
    trajectories = [t for t in TABLE3_TRAJECTORIES + ("pick_and_place",)
                    if any(k[0] == t for k in by_key)]
    for trajectory in trajectories:
        for payload in PAYLOADS_KG:
            if not any((trajectory, payload, c) in by_key for c in CONTROLLERS):
                continue
            cells = []
            for controller in ("nric", "ipid", "ffopid"):
                paper = table.get(trajectory, {}).get(payload, {}).get(controller)
                ours = by_key.get((trajectory, payload, controller))
                mark = "" if ours is None or ours.status == "ok" else f" ({ours.status})"
                cells += [_mm(paper), (_mm(ours.max_ee_error_m) + mark) if ours else "-"]
            for controller in pe_columns:
                ours = estimating.get((trajectory, payload, controller))
                mark = "" if ours is None or ours.status == "ok" else f" ({ours.status})"
                cells.append((_mm(ours.max_ee_error_m) + mark) if ours else "-")
            lines.append(f"| {trajectory} | {payload:g} kg | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def runs_markdown(records: Sequence[RunRecord]) -> str:
    """Every run: errors, split, forces, chatter."""
    lines = [
        "| run | status | max \\|e\\| [mm] | max per axis x/y/z [mm] | RMS [mm] | transient max [mm] "
        "| steady max [mm] | steady RMS [mm] | peak f x/y/z [N] | RMS df/dt x/y/z [kN/s] | saturated [%] | wall [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in records:
        rate = r.chatter["force_rate_rms_N_s"]
        sat = r.chatter["saturation_share"]
        lines.append(
            f"| {r.run_id} | {r.status} | {_mm(r.max_ee_error_m)} "
            f"| {' / '.join(_mm(v) for v in r.max_ee_error_axis_m)} | {_mm(r.rms_ee_error_m)} "
            f"| {_mm(r.transient['max_ee_error_m'])} | {_mm(r.steady['max_ee_error_m'])} "
            f"| {_mm(r.steady['rms_ee_error_m'])} "
            f"| {' / '.join('-' if not _finite(v) else f'{v:.0f}' for v in r.peak_force_N)} "
            f"| {' / '.join('-' if not _finite(v) else f'{v / 1e3:.1f}' for v in rate)} "
            f"| {'-' if not _finite(sat) else f'{100 * sat:.1f}'} "
            f"| {'-' if not _finite(r.wall_time_s) else f'{r.wall_time_s:.1f}'} |"
        )
    return "\n".join(lines) + "\n"


def _finite(value) -> bool:
    return value is not None and isinstance(value, (int, float)) and math.isfinite(value)


def _series_of(record: RunRecord, out_dir: Path, force_limit_N) -> RunSeries | None:
    path = out_dir / "series" / f"{record.run_id}.npz"
    if not path.is_file():
        return None
    data = np.load(path)
    t = data["t_s"]
    keep = t >= 0
    des, act = data["ee_desired_m"][keep], data["ee_actual_m"][keep]
    label = record.controller if not record.noise else f"{record.controller} ({record.velocity_source})"
    return RunSeries(label=label + (" + payload est." if record.payload_estimation else ""),
                     t_s=t[keep], ee_desired_m=des, ee_actual_m=act, ee_error_m=des - act,
                     force_t_s=t[keep], force_N=data["force_N"][keep], force_limit_N=tuple(force_limit_N))


def plot_table3(records: Sequence[RunRecord], path: Path) -> None:
    """Grouped bars of max end-effector error, ours (solid) vs the paper (hatched), log scale."""
    from pantograph_control.tools.report import _pyplot

    plt = _pyplot()
    table = load_paper_table()
    groups = [(t, p) for t in TABLE3_TRAJECTORIES + ("pick_and_place",) for p in PAYLOADS_KG
              if any(r.trajectory == t and r.payload_kg == p and not r.noise for r in records)]
    if not groups:
        return
    fig, ax = plt.subplots(figsize=(max(8, 1.3 * len(groups)), 4.5))
    width = 0.13
    colors = {"nric": "tab:red", "ipid": "tab:blue", "ffopid": "tab:green"}
    for j, controller in enumerate(("nric", "ipid", "ffopid")):
        ours = []
        paper = []
        for trajectory, payload in groups:
            match = [r for r in records if (r.trajectory, r.payload_kg, r.controller) == (trajectory, payload, controller)
                     and not r.noise and not r.payload_estimation]
            ours.append(match[0].max_ee_error_m if match and _finite(match[0].max_ee_error_m) else np.nan)
            paper.append(table.get(trajectory, {}).get(payload, {}).get(controller, np.nan))
        x = np.arange(len(groups)) + (j - 1) * 2 * width
        ax.bar(x - width / 2, np.array(ours) * 1e3, width, color=colors[controller], label=f"{controller} ours")
        ax.bar(x + width / 2, np.array(paper, dtype=float) * 1e3, width, color="white",
               edgecolor=colors[controller], hatch="///", label=f"{controller} paper")
    ax.set_xticks(np.arange(len(groups)))
    ax.set_xticklabels([f"{t}\n{p:g} kg" for t, p in groups], fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("max |E_des - E| [mm]")
    ax.set_title("Maximum end-effector tracking error: this reproduction vs the paper's Table 3")
    ax.grid(True, axis="y", alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_payload_estimates(records: Sequence[RunRecord], out_dir: Path, path: Path) -> bool:
    """The payload estimate over time of every FFOPID ``-pe`` run on pick-and-place and sine_20; False if none."""
    from pantograph_control.tools.report import _pyplot

    chosen = [r for r in records if r.payload_estimation and r.controller == "ffopid"
              and r.trajectory in ("pick_and_place", "sine_20")
              and (out_dir / "series" / f"{r.run_id}.npz").is_file()]
    series = [(r, np.load(out_dir / "series" / f"{r.run_id}.npz")) for r in chosen]
    series = [(r, d) for r, d in series if "payload_estimate_kg" in d]
    if not series:
        return False
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for record, data in series:
        keep = data["t_s"] >= 0
        line, = ax.plot(data["t_s"][keep], data["payload_estimate_kg"][keep], label=record.run_id, lw=1)
        ax.axhline(record.payload_kg, color=line.get_color(), ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("payload estimate [kg] (dotted: true)")
    ax.set_title("Online payload estimate (FFOPID, -pe runs)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def write_outputs(records: Sequence[RunRecord], out_dir, *, config_path=None, plots: bool = True,
                  meta: dict | None = None) -> dict[str, Path]:
    """Write ``results.json`` (validated), ``results.md`` and the plots; return their paths."""
    from pantograph_control.tools.report import plot_runs

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    document = {"schema_version": SCHEMA_VERSION, "meta": _json_safe(meta or {}),
                "runs": [r.as_dict() for r in records]}
    validate_results(document)
    paths = {"results_json": out / "results.json", "results_md": out / "results.md"}
    paths["results_json"].write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")

    figures: list[str] = []
    if plots:
        try:
            limits = _case_settings(config_path).actuators.force_limit_N
        except Exception:
            limits = (1500.0, 1500.0, 1500.0)
        groups: dict[str, list[RunRecord]] = {}
        for r in records:
            # A -pe run is drawn with its plain counterpart: same figures, one more line each.
            groups.setdefault(r.run_id.split("-", 1)[1].removesuffix("-pe"), []).append(r)
        if any(r.noise for r in records):  # the noise pair side by side, per controller
            groups["sine_20-noise-compare"] = [r for r in records if r.noise and not r.payload_estimation]
        for group, members in groups.items():
            runs = [s for s in (_series_of(r, out, limits) for r in members) if s is not None]
            if runs:
                plot_runs(runs, out / "plots" / group, title=group)
                figures.append(group)
        plot_table3(records, out / "table3.png")
        paths["table3_png"] = out / "table3.png"
        if plot_payload_estimates(records, out, out / "payload_estimate.png"):
            paths["payload_estimate_png"] = out / "payload_estimate.png"

    md = ["# Pantograph study: reproduction of the paper's section 7", ""]
    if meta:
        md += [f"- {k}: {v}" for k, v in meta.items()] + [""]
    md += [
        "## Maximum end-effector error [mm], beside the paper's Table 3", "",
        "max over the run of |E_des - E| (Euclidean norm). Paper numbers from "
        "`pantograph_control/data/paper_table3.yaml`; the pick-and-place paper number is FFOPID at 4 kg.", "",
        table3_markdown(records),
        "![table3](table3.png)" if plots else "", "",
        "![payload estimate](payload_estimate.png)" if plots and any(r.payload_estimation for r in records) else "",
        "",
        "## Gains used", "",
        "Every controller tuned by the same procedure (`python -m pantograph_control.tools.tuning`, docs/tuning.md); "
        "errors scale steeply with the gains (about as the inverse square of the pole scale), so compare "
        "controllers only at these gains.", "",
        gains_markdown(records), "",
        "## Every run", "",
        f"Transient: the first {TRANSIENT_S:g} s; steady: the rest. Chatter: RMS of df/dt per axis and "
        "the share of samples with any axis at its force limit. Each run starts: " + START_DESCRIPTION + ".", "",
        runs_markdown(records),
    ]
    failed = [r for r in records if r.status != "ok"]
    if failed:
        md += ["## Failed runs", ""] + [f"- {r.run_id}: {r.status}: {r.message}" for r in failed] + [""]
    if figures:
        md += ["## Figures (per case: ee_path.png, joint_error.png, forces.png)", ""]
        md += [f"- [{g}](plots/{g}/joint_error.png), [forces](plots/{g}/forces.png), "
               f"[path](plots/{g}/ee_path.png)" for g in figures]
    paths["results_md"].write_text("\n".join(md) + "\n", encoding="utf-8")
    return paths


def gains_markdown(records: Sequence[RunRecord]) -> str:
    """Markdown table of the gains each controller ran with (per axis x / y / z)."""
    used: dict[str, dict] = {}
    for record in records:
        used.setdefault(record.controller, record.gains)
    keys = sorted({key for gains in used.values() for key in gains}, key=lambda k: (k not in _GAIN_ORDER, _GAIN_ORDER.get(k, 0), k))
    lines = ["| controller | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for controller, gains in sorted(used.items()):
        cells = []
        for key in keys:
            value = gains.get(key, "-")
            if isinstance(value, (list, tuple)):
                value = " / ".join(f"{v:.6g}" for v in value)
            elif isinstance(value, float):
                value = f"{value:.6g}"
            cells.append(str(value))
        lines.append(f"| {controller} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


_GAIN_ORDER = {"K": 0, "Kp": 1, "Ki": 2, "gamma": 3, "k1": 4, "k2": 5, "integral_limit_N": 6}


# -------------------------------------------------------------- through nodes
def _ros_float(value: float) -> str:
    """A float as a ROS ``-p`` value that stays a double (``4`` would become an integer)."""
    text = repr(float(value))
    return text if ("." in text or "e" in text or "inf" in text or "nan" in text) else text + ".0"


def node_parameters(case: Case) -> dict[str, dict]:
    """The ``-p`` overrides of each node for ``case`` (everything else comes from the file)."""
    common = {"clock_mode": "lockstep"}
    return {
        # The plant carries the real payload and the measurement noise, and starts on the
        # trajectory's first point; the controller's model keeps the file's payload.
        "plant": {**common, "trajectory.name": case.trajectory, "payload_kg": _ros_float(case.payload_kg),
                  "plant.noise_variance_m2": _ros_float(case.noise_variance_m2)},
        "controller": {**common, "controller.type": case.controller,
                       "estimator.type": OBSERVER_TYPE if case.velocity_source == "kalman" else "measured"},
        "trajectory": {**common, "trajectory.name": case.trajectory},
    }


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
    from pantograph_control.tools.report import read_bag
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
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    parameters = node_parameters(case)
    # Receive time as bag time (as ros2 bag record); the report reads the header stamps (sim time).
    recorder = BagRecorder(bag, ARCHITECTURE_TOPICS, params_file=params_file, stamp="receive",
                           domain_id=domain_id, known_topics=known,
                           custom_data={"pantograph.run_id": case.run_id})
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
        run = read_bag(bag, label=case.controller, t0_ns=0)
    finally:
        if temporary:
            shutil.rmtree(work, ignore_errors=True)
    keep = run.t_s <= end_s + 1e-9
    t = run.t_s[keep]
    f_keep = run.force_t_s <= end_s + 1e-9
    notes = []
    force_t, unique = np.unique(run.force_t_s[f_keep], return_index=True)  # a repeated answer: once
    force = run.force_N[f_keep][unique]
    if not (len(force_t) == len(t) and np.allclose(force_t, t, rtol=0, atol=1e-12)):
        notes.append(f"{len(t) - len(force_t)} force samples not recorded (interpolated)")
        force = np.column_stack([np.interp(t, force_t, force[:, i]) for i in range(3)])
    expected = int(round(end_s * settings.rates.control_hz)) + 1
    if not failure and len(np.unique(np.round(t * settings.rates.control_hz))) < expected:
        failure = f"{expected - len(t)} of {expected} tracking samples not recorded"
    series = {"t_s": t, "ee_desired_m": run.ee_desired_m[keep], "ee_actual_m": run.ee_actual_m[keep],
              "force_N": force, "q_m": np.column_stack([np.interp(t, run.joint_t_s, run.joint_q_m[:, i]) for i in range(3)])}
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
        force_limit_N=settings.actuators.force_limit_N,
    )
    return RunOutput(record, series)


# ----------------------------------------------------------------------- demo
DEMO_CASE = Case("ffopid", "sine_20", 4.0)


def run_demo(out_dir, config_path=None) -> int:
    """One representative case (FFOPID, sine_20, 4 kg): run, record, report; print where things are."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    print(f"demo: {DEMO_CASE.run_id}, output in {out}", file=sys.stderr)
    try:
        print("demo: starting the recorder, then the plant, controller and trajectory nodes (lockstep)",
              file=sys.stderr)
        output = run_through_nodes(DEMO_CASE, config_path, bag_dir=out / "bag", progress=True)
        if output.record.status != "ok":
            print(f"demo: the run through the nodes did not complete: {output.record.message}", file=sys.stderr)
        how = "through the nodes in lockstep"
    except Exception as exc:  # noqa: BLE001 - a demo shows something rather than nothing
        # No rclpy, or the nodes failed: the same case in-process, written as the node topics.
        print(f"demo: the run through the nodes failed ({exc}); running in-process instead", file=sys.stderr)
        output = _demo_in_process(out, config_path)
        how = "in-process (PyBullet plant), written to a bag of the node topics"
    records = [output.record]
    records[0].paper_max_ee_error_m = paper_value(load_paper_table(), DEMO_CASE)
    from pantograph_control.tools.report import main as report_main

    status = report_main([str(out / "bag"), "--out", str(out / "report"), "--labels", DEMO_CASE.controller,
                          "--title", DEMO_CASE.run_id, "--end-s", f"{records[0].duration_s:.6f}"])
    if status:
        return status
    r = records[0]
    print(f"\n{r.run_id} ({how}): max |e| = {_mm(r.max_ee_error_m)} mm "
          f"(paper: {_mm(r.paper_max_ee_error_m)} mm), RMS {_mm(r.rms_ee_error_m)} mm, "
          f"peak force {' / '.join(f'{v:.0f}' for v in r.peak_force_N)} N")
    print(f"bag:    {out / 'bag'}")
    print(f"table:  {out / 'report' / 'report.md'}")
    print(f"plots:  {out / 'report'}/ee_path.png, joint_error.png, forces.png")
    return 0


def _demo_in_process(out: Path, config_path) -> RunOutput:
    """The demo case in-process, its series written to a bag of the node topics (no DDS needed)."""
    output = simulate_case(DEMO_CASE, config_path)
    write_series_bag(out / "bag", output.series, config_path)
    return output


def write_series_bag(bag, series: dict, config_path=None) -> None:
    """Write a run's time series as the node topics would carry them (rosbag2, MCAP).

    Stamps are the simulated times (as header.stamp and bag time), so the
    report reads it exactly as a bag recorded from the nodes in lockstep.
    """
    import shutil

    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from pantograph_control.core.config import DEFAULT_CONFIG, find_share_file

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    names = ["slider_x", "slider_y", "slider_z"]
    t = np.asarray(series["t_s"])
    keep = t >= 0
    E_des, E = np.asarray(series["ee_desired_m"])[keep], np.asarray(series["ee_actual_m"])[keep]
    f, q = np.asarray(series["force_N"])[keep], np.asarray(series["q_m"])[keep]
    t = t[keep]
    bag = Path(bag)
    if bag.exists():
        shutil.rmtree(bag)
    kinds = {
        "joint_states": "sensor_msgs/msg/JointState",
        "force_command": "sensor_msgs/msg/JointState",
        "desired_end_effector": "geometry_msgs/msg/PointStamped",
        "actual_end_effector": "geometry_msgs/msg/PointStamped",
        "tracking_error": "geometry_msgs/msg/Vector3Stamped",
    }
    empty = np.zeros(0)
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {k: writer.add_connection(f"/pantograph/{k}", v, typestore=ts) for k, v in kinds.items()}
        for i in range(len(t)):
            ns = int(round(t[i] * 1e9))
            header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                              frame_id="world")
            msgs = {
                "joint_states": T["sensor_msgs/msg/JointState"](header=header, name=names, position=q[i],
                                                                 velocity=empty, effort=f[i]),
                "force_command": T["sensor_msgs/msg/JointState"](header=header, name=names, position=empty,
                                                                  velocity=empty, effort=f[i]),
                "desired_end_effector": T["geometry_msgs/msg/PointStamped"](
                    header=header, point=T["geometry_msgs/msg/Point"](*E_des[i])),
                "actual_end_effector": T["geometry_msgs/msg/PointStamped"](
                    header=header, point=T["geometry_msgs/msg/Point"](*E[i])),
                "tracking_error": T["geometry_msgs/msg/Vector3Stamped"](
                    header=header, vector=T["geometry_msgs/msg/Vector3"](*(E_des[i] - E[i]))),
            }
            for k, v in kinds.items():
                writer.write(conns[k], ns, ts.serialize_cdr(msgs[k], v))
    params = Path(config_path) if config_path else find_share_file(DEFAULT_CONFIG)
    shutil.copyfile(params, bag / "params.yaml")


# ------------------------------------------------------------------------ CLI
def main(argv: Sequence[str] | None = None) -> int:
    """``pantograph_experiment``: the paper's study, tabulated beside Table 3 and plotted."""
    parser = argparse.ArgumentParser(prog="pantograph_experiment", description=main.__doc__)
    parser.add_argument("mode", nargs="?", choices=("run", "demo"), default="run",
                        help="run: the study (default); demo: one case through the nodes, recorded and reported")
    parser.add_argument("--out", default=None,
                        help="output directory (default: results/experiment, or out/demo for the demo)")
    parser.add_argument("--config", help="parameter YAML (default: the package's config/pantograph.yaml)")
    parser.add_argument("--through-nodes", action="store_true", help="run each case through the ROS nodes in lockstep")
    parser.add_argument("--jobs", type=int, default=None, help="parallel processes (default: all cores)")
    parser.add_argument("--quick", action="store_true", help="a small subset of the runs")
    parser.add_argument("--only", nargs="*", help="run ids (or substrings) to keep")
    parser.add_argument("--no-plots", action="store_true")
    args = parser.parse_args(argv)
    if args.out is None:
        args.out = "out/demo" if args.mode == "demo" else "results/experiment"
    if args.mode == "demo":
        return run_demo(args.out, args.config)

    # The controller node has no payload estimation yet: through the nodes, the plain variant only.
    cases = plan_cases(quick=args.quick, payload_estimation=not args.through_nodes)
    if args.only:
        cases = [c for c in cases if any(s in c.run_id for s in args.only)]
        if not cases:
            parser.error(f"--only {args.only} matches no run")
    backend = "nodes" if args.through_nodes else "in-process"
    runner = _nodes_runner if args.through_nodes else simulate_case
    jobs = 1 if args.through_nodes else args.jobs
    started = time.time()
    records = run_cases(cases, runner=runner, config_path=args.config, jobs=jobs, out_dir=args.out,
                        backend=backend)
    meta = {"backend": backend, "runs": len(records), "quick": args.quick,
            "config": args.config or "package default", "wall_time_s": round(time.time() - started, 1),
            "jobs": jobs or os.cpu_count()}
    paths = write_outputs(records, args.out, config_path=args.config, plots=not args.no_plots, meta=meta)
    bad = [r for r in records if r.status != "ok"]
    print(f"{len(records)} runs ({len(bad)} not ok) in {meta['wall_time_s']} s")
    print(f"table:   {paths['results_md']}")
    print(f"records: {paths['results_json']}")
    if "table3_png" in paths:
        print(f"plots:   {Path(args.out) / 'plots'}/<case>/*.png and {paths['table3_png']}")
    return 0


def _nodes_runner(case: Case, config_path=None) -> RunOutput:
    if case.payload_estimation:
        raise ValueError(f"{case.run_id}: payload estimation runs in-process only (the controller node has none)")
    return run_through_nodes(case, config_path)


if __name__ == "__main__":
    sys.exit(main())
