"""A robustness study on disk: ``study.json`` (the plan), ``config.yaml``, ``samples.jsonl`` (flushed as each
sample finishes, so ``--resume`` runs only the others), then robustness.json, robustness.md and plots/ (the
same whether resumed or not); docs/reproducing.md."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.parameter_file import DEFAULT_CONFIG, find_share_file, read_parameter_file
from pantograph_control.tools.robustness.backends import StudyError, batches_of, execute
from pantograph_control.tools.robustness.outputs import markdown, write_json, write_plots
from pantograph_control.tools.robustness.sampling import RobustnessSettings, draw_world
from pantograph_control.tools.robustness.tasks import StudySpec, failed_record, run_batch

__all__ = ["StudyPlan", "SampleStore", "StudyRun", "load_spec", "run_study"]

STUDY_FILE = "study.json"
CONFIG_FILE = "config.yaml"
SAMPLES_FILE = "samples.jsonl"
RESULT_FILE = "robustness.json"
REPORT_FILE = "robustness.md"

#: Largest automatic batch [samples per task]; batching only trims the task count.
MAX_AUTO_BATCH = 4


def _index(value, minimum: int) -> bool:
    return not isinstance(value, bool) and isinstance(value, int) and value >= minimum


@dataclass(frozen=True)
class StudyPlan:
    """What a study runs (``study.json``): samples ``0 .. samples - 1``, or just those of ``only``;
    ``duration_scale`` (if set) overrides ``robustness.duration_scale``."""

    seed: int
    samples: int
    only: tuple | None
    duration_scale: float | None
    controllers: tuple

    def __post_init__(self):
        for name, value, minimum in (("--seed", self.seed, 0), ("--samples", self.samples, 1)):
            if not _index(value, minimum):
                raise StudyError(f"{name} must be an integer >= {minimum}, got {value!r}")
        if self.only is not None:
            if not self.only or not all(_index(k, 0) for k in self.only):
                raise StudyError(f"--only must list sample indices >= 0, got {self.only!r}")
            object.__setattr__(self, "only", tuple(sorted(set(self.only))))
        if self.duration_scale is not None and not (
                isinstance(self.duration_scale, (int, float)) and 0.0 < self.duration_scale <= 1.0):
            raise StudyError(f"--duration-scale must be in (0, 1], got {self.duration_scale!r}")
        if not self.controllers:
            raise StudyError("a study needs at least one controller")
        object.__setattr__(self, "controllers", tuple(self.controllers))

    def indices(self) -> list[int]:
        """Every sample index of the study, in order."""
        return list(self.only) if self.only is not None else list(range(self.samples))


class SampleStore:
    """The study directory: its plan, its config copy and the finished samples."""

    def __init__(self, directory):
        self.directory = Path(directory)
        self.samples_path = self.directory / SAMPLES_FILE
        self.config_path = self.directory / CONFIG_FILE

    def create(self, plan: StudyPlan, config_path: Path) -> None:
        """Start a new study: write the plan and copy the parameter file (refuses an existing study)."""
        if (self.directory / STUDY_FILE).is_file():
            raise StudyError(f"{self.directory} already holds a study; complete it with --resume {self.directory} "
                             "or choose another --out")
        self.directory.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(config_path, self.config_path)
        (self.directory / STUDY_FILE).write_text(json.dumps(asdict(plan), indent=1) + "\n", encoding="utf-8")
        self.samples_path.write_text("", encoding="utf-8")

    def plan(self) -> StudyPlan:
        """The plan of an existing study."""
        path = self.directory / STUDY_FILE
        if not path.is_file():
            raise StudyError(f"--resume {self.directory}: no {STUDY_FILE} there (not a robustness study directory)")
        try:
            document = json.loads(path.read_text(encoding="utf-8"))
            return StudyPlan(seed=document["seed"], samples=document["samples"],
                             only=tuple(document["only"]) if document.get("only") else None,
                             duration_scale=document.get("duration_scale"), controllers=tuple(document["controllers"]))
        except (ValueError, KeyError, TypeError) as exc:
            raise StudyError(f"{path} is damaged ({exc}); start the study again") from None

    def finished(self) -> dict[int, list]:
        """``{sample: records}`` of every complete line; a torn last line (a crash mid-write) is dropped."""
        if not self.samples_path.is_file():
            return {}
        done, good = {}, []
        text = self.samples_path.read_text(encoding="utf-8")
        for line in text.splitlines(keepends=True):
            try:
                entry = json.loads(line)
                done[int(entry["sample"])] = entry["records"]
            except (ValueError, KeyError, TypeError):
                continue
            if line.endswith("\n"):
                good.append(line)
        if "".join(good) != text:  # rewrite without the torn line, so appends start on a fresh line
            tmp = self.samples_path.with_suffix(".tmp")
            tmp.write_text("".join(good), encoding="utf-8")
            tmp.replace(self.samples_path)
        return done

    def append(self, sample: int, records: list) -> None:
        """Add one finished sample, on disk before this returns."""
        with open(self.samples_path, "a", encoding="utf-8") as stream:
            stream.write(json.dumps({"sample": sample, "records": records}, allow_nan=False) + "\n")
            stream.flush()
            os.fsync(stream.fileno())


def load_spec(config_path, plan: StudyPlan) -> StudySpec:
    """Read the file once: the settings and its ``robustness:`` section; every error here comes before any work."""
    from pantograph_control.core.settings import Settings

    try:
        document = read_parameter_file(config_path)
        settings = Settings.from_document(document, source=str(config_path))
        robustness = RobustnessSettings.from_mapping(document.get("robustness"))
    except (ConfigError, FileNotFoundError) as exc:
        raise StudyError(f"{config_path}: {exc}") from None
    for name in plan.controllers:
        settings.controller.gains(name)  # an unknown controller raises ConfigError naming the valid ones
    scale = plan.duration_scale if plan.duration_scale is not None else robustness.duration_scale
    return StudySpec(settings, robustness, plan.seed, plan.controllers, float(scale))


@dataclass
class StudyRun:
    """What one invocation did (not in robustness.json): ``ran`` of ``total`` samples in ``tasks`` tasks;
    ``wall_s`` [s] of the tasks, ``compute_s`` [s] the sum of their own wall times, ``cpu_s`` [s] their CPU;
    ``complete``: every sample is there."""

    directory: Path
    ran: int
    total: int
    tasks: int
    wall_s: float
    compute_s: float
    cpu_s: float
    slots: int
    complete: bool


def run_study(directory, backend, *, plan: StudyPlan | None = None, config_path=None, resume: bool = False,
              batch_size: int | None = None, progress: bool = True, plots: bool = True) -> StudyRun:
    """Run (or ``resume``) the study in ``directory`` on ``backend``, then write its outputs. ``plan`` and
    ``config_path`` (default: the package's) start a new study; ``batch_size``: samples per task (default: at
    least 4 tasks per slot, at most :data:`MAX_AUTO_BATCH`). StudyError for bad input before any work; Ctrl-C
    keeps the finished samples."""
    from pantograph_control.tools.progress import progress_bar

    store = SampleStore(directory)
    if resume:
        if plan is not None or config_path is not None:
            raise StudyError("resume takes the plan and config of the study directory; give no plan or config_path "
                             "with it")
        plan = store.plan()
        spec = load_spec(store.config_path, plan)
    elif plan is None:
        raise StudyError("a new study needs a plan (--samples and --seed)")
    else:
        source = Path(config_path) if config_path else find_share_file(DEFAULT_CONFIG)
        spec = load_spec(source, plan)
        store.create(plan, source)  # refuses a directory that already holds a study
    done = store.finished()
    indices = plan.indices()
    missing = [k for k in indices if k not in done]
    slots = backend.slots()
    auto = max(1, min(MAX_AUTO_BATCH, len(missing) // (4 * max(1, slots))))  # load balance, progress
    batches = batches_of(missing, batch_size if batch_size is not None else auto)
    compute = [0.0, 0.0]
    bar = progress_bar(len(indices), initial=len(indices) - len(missing), unit="sample",
                       desc=f"robustness ({backend.name})", disable=not progress, smoothing=0.1)

    def finish(sample: int, records: list) -> None:
        store.append(sample, records)
        done[sample] = records

    def on_result(batch, result) -> None:
        for sample, records in result.samples:
            finish(sample, records)
        compute[0] += result.compute_s
        compute[1] += result.cpu_s
        bar.update(len(batch))

    def on_failure(batch, reason: str) -> None:
        for sample in batch:
            world = draw_world(spec.robustness, spec.seed, sample)
            finish(sample, [failed_record(world, name, "error", reason) for name in spec.controllers])
        bar.update(len(batch))

    start = time.perf_counter()
    try:
        execute(backend, run_batch, (spec,), batches, on_result, on_failure)
    finally:
        bar.close()
    wall = time.perf_counter() - start
    complete = all(k in done for k in indices)
    if complete:
        write_outputs(store.directory, spec, plan, done, plots=plots)
    return StudyRun(store.directory, len(missing), len(indices), len(batches), wall, compute[0], compute[1],
                    slots, complete)


def write_outputs(directory: Path, spec: StudySpec, plan: StudyPlan, done: dict, plots: bool = True) -> None:
    """robustness.json, robustness.md and (``plots``) plots/ from the finished samples; the ``meta`` of
    robustness.json says what the study is, nothing about where it ran."""
    import pantograph_control

    directory = Path(directory)
    meta = {
        "seed": spec.seed,
        "samples": len(plan.indices()),
        "only": list(plan.only) if plan.only is not None else None,
        "controllers": list(spec.controllers),
        "distributions": spec.robustness.distributions(),
        "velocity_source": spec.robustness.velocity_source,
        "duration_scale": spec.duration_scale,
        "control_hz": spec.settings.rates.control_hz,
        "model_payload_kg": spec.settings.payload_kg,
        "gains": {name: spec.settings.controller.gains(name).to_mapping() for name in spec.controllers},
        "package_version": pantograph_control.__version__,
        "config_sha256": hashlib.sha256((directory / CONFIG_FILE).read_bytes()).hexdigest(),
    }
    records = [record for k in plan.indices() for record in done[k]]
    write_json(directory / RESULT_FILE, meta, records)
    if plots:
        write_plots(records, spec.controllers, directory / "plots")
    (directory / REPORT_FILE).write_text(markdown(meta, records, directory, plots=plots), encoding="utf-8")
