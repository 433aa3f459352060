"""The study's plan: which runs (:class:`Case`), and the paper's numbers to compare with."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from pantograph_control.core.settings import MAX_PAYLOAD_KG
from pantograph_control.core.controllers import CONTROLLERS
from pantograph_control.tools.study.commanded import COMMANDS

__all__ = [
    "TABLE3_TRAJECTORIES", "PAYLOADS_KG", "NOISE_VARIANCE_M2", "VELOCITY_SOURCES", "OBSERVER_TYPE", "TRANSIENT_S",
    "DEFAULT_SEEDS", "START_DESCRIPTION", "NOISE_FREE_GAINS", "PAYLOAD_CHANGE", "COMMANDED_TRAJECTORY", "Case",
    "gains_file", "plan_cases", "load_paper_table", "paper_value", "paper_order"
]

#: The paper's Table 3 trajectories; the study adds ``pick_and_place`` (section 7, Fig. 25).
TABLE3_TRAJECTORIES = ("sine_2", "sine_6", "sine_20", "quintic")
PAYLOADS_KG = (0.0, MAX_PAYLOAD_KG)
NOISE_VARIANCE_M2 = 1.0e-9
VELOCITY_SOURCES = ("plant", "kalman")
#: The estimator behind the ``kalman`` velocity source, in-process and through the nodes alike.
OBSERVER_TYPE = "kalman_disturbance"
#: The gains overlay of the noise-free rows (the tuning procedure's noise-free design); the noise rows
#: run with the parameter file's (noisy) design. docs/tuning.md says why two.
NOISE_FREE_GAINS = "config/noise_free.yaml"
#: The run-time payload change of the study: ``(trajectory, time [s], payload after [kg])``; the plant
#: starts with no payload (bench/payload_estimation.py measures the same change).
PAYLOAD_CHANGE = ("sine_2", 2.0, MAX_PAYLOAD_KG)
#: The trajectory of the commanded motions (:mod:`.commanded`).
COMMANDED_TRAJECTORY = "commanded"
#: Noise seeds of each noisy cell (``plant.noise_seed`` 0..N-1; ``--seeds N``).
DEFAULT_SEEDS = 10
#: Start transient reported apart [s] (the simulation's start window).
TRANSIENT_S = 0.1
#: The controller of the paper's single-controller cases (pick-and-place, noise, demo).
PAPER_CONTROLLER = "ffopid"

START_DESCRIPTION = (
    "plant at rest on the trajectory's first point; controller and estimator reset on the first "
    "measurement (cold integrators); start point held until trajectories.start_time_s"
)


@dataclass(frozen=True)
class Case:
    """One run of the study: ``payload_kg`` [kg], the real payload at E (unknown to the model);
    ``noise_variance_m2`` [m^2], the position noise; ``velocity_source``, ``plant`` (the plant's) or ``kalman``
    (:data:`OBSERVER_TYPE`); ``payload_estimation``, the model gets the online estimate (run id ``-pe``);
    ``payload_change_s`` [s], the plant carries ``payload_kg`` only from then on (in-process only);
    ``noise_seed`` (None: the file's); ``command``, with :data:`COMMANDED_TRAJECTORY`, the command of
    :data:`~pantograph_control.tools.study.commanded.COMMANDS` accepted at t = 0.
    """

    controller: str
    trajectory: str
    payload_kg: float
    noise_variance_m2: float = 0.0
    velocity_source: str = "plant"
    payload_estimation: bool = False
    payload_change_s: float | None = None
    noise_seed: int | None = None
    command: str | None = None

    def __post_init__(self):
        if (self.trajectory == COMMANDED_TRAJECTORY) != (self.command is not None):
            raise ValueError(f"a case of trajectory '{COMMANDED_TRAJECTORY}' needs a command of {list(COMMANDS)} and "
                             f"no other trajectory takes one; got trajectory {self.trajectory!r}, "
                             f"command {self.command!r}")
        if self.command is not None and self.command not in COMMANDS:
            raise ValueError(f"unknown command {self.command!r}; expected one of {list(COMMANDS)}")

    @property
    def run_id(self) -> str:
        """File-name-safe unique name, e.g. ``ffopid-sine_20-0kg-noise-kalman-seed3``."""
        return self.cell_id if self.noise_seed is None else f"{self.cell_id}-seed{self.noise_seed}"

    @property
    def cell_id(self) -> str:
        """The run id without the noise seed: the cell whose seeds are one statistic."""
        motion = self.trajectory if self.command is None else f"{self.trajectory}_{self.command}"
        payload = f"{self.payload_kg:g}kg" if self.payload_change_s is None else \
            f"0to{self.payload_kg:g}kg-at{self.payload_change_s:g}s"
        name = f"{self.controller}-{motion}-{payload}"
        if self.noise_variance_m2 > 0:
            name += "-noise"
        if self.noise_variance_m2 > 0 or self.velocity_source != "plant":
            name += f"-{self.velocity_source}"
        if self.payload_estimation:
            name += "-pe"
        return name

    @property
    def plain(self) -> "Case":
        """The same run without the online payload estimate (its paired reference, same seed)."""
        return dataclasses.replace(self, payload_estimation=False)


def gains_file(case: Case) -> str | None:
    """The gains overlay ``case`` runs with (:data:`NOISE_FREE_GAINS` without noise), None: the parameter file's
    (also for a commanded motion: what a client commanding the nodes gets)."""
    return None if case.noise_variance_m2 > 0 or case.command is not None else NOISE_FREE_GAINS


def plan_cases(quick: bool = False, payload_estimation: bool = True, seeds: int = DEFAULT_SEEDS) -> list[Case]:
    """Every run of the study (``quick``: a small subset of the same kinds; docs/reproducing.md): each noisy
    case once per noise seed ``0..seeds-1``; with ``payload_estimation`` every run of a model-based controller
    again with ``-pe`` (the full study adds :data:`PAYLOAD_CHANGE`); then the commanded motions."""
    if quick:  # first the paper's controllers as printed (no payload estimation)
        cases = [Case(c, t, 0.0) for t in ("sine_20", "quintic") for c in CONTROLLERS] + [
            Case(PAPER_CONTROLLER, "pick_and_place", 4.0),
            *(Case(PAPER_CONTROLLER, "sine_20", 0.0, NOISE_VARIANCE_M2, v) for v in VELOCITY_SOURCES)]
    else:
        cases = [Case(c, t, p) for t in TABLE3_TRAJECTORIES + ("pick_and_place",) for p in PAYLOADS_KG
                 for c in CONTROLLERS] + [Case(c, "sine_20", p, NOISE_VARIANCE_M2, v) for v in VELOCITY_SOURCES
                                          for p in PAYLOADS_KG for c in CONTROLLERS]
    if payload_estimation:  # the controllers with a nominal model, which the estimate corrects
        model_based = [name for name in CONTROLLERS if CONTROLLERS.entry(name).controller_class.needs_model]
        cases += [dataclasses.replace(c, payload_estimation=True) for c in cases if c.controller in model_based]
        if not quick:
            trajectory, at_s, payload_kg = PAYLOAD_CHANGE
            cases += [Case(PAPER_CONTROLLER, trajectory, payload_kg, payload_estimation=pe, payload_change_s=at_s)
                      for pe in (False, True)]
    cases += [Case(c, COMMANDED_TRAJECTORY, 0.0, command=command) for command in COMMANDS for c in CONTROLLERS]
    if seeds < 1:
        raise ValueError(f"seeds must be at least 1, got {seeds}")
    return [dataclasses.replace(c, noise_seed=seed) if c.noise_variance_m2 > 0 else c
            for c in cases for seed in (range(seeds) if c.noise_variance_m2 > 0 else (None,))]


def load_paper_table() -> dict:
    """The paper's Table 3 (and pick-and-place) from the package data: ``{traj: {payload: {ctrl: m}}}``."""
    from importlib import resources

    import yaml

    text = resources.files("pantograph_control.data").joinpath("paper_table3.yaml").read_text("utf-8")
    return {trajectory: {float(p): dict(v) for p, v in by_payload.items()}
            for trajectory, by_payload in yaml.safe_load(text)["max_ee_error_m"].items()}


def paper_value(table: dict, case: Case) -> float | None:
    """Table 3's number for ``case`` (noiseless, constant payload only), or None."""
    if case.noise_variance_m2 > 0 or case.payload_change_s is not None:
        return None
    value = table.get(case.trajectory, {}).get(float(case.payload_kg), {}).get(case.controller)
    return None if value is None else float(value)


def paper_order(table: dict) -> list[str]:
    """Registered controllers in the order of the paper's table columns, the others after them."""
    seen = [c for by_payload in table.values() for row in by_payload.values() for c in row]
    ordered = [c for c in dict.fromkeys(seen) if c in CONTROLLERS]
    return ordered + [c for c in CONTROLLERS if c not in ordered]
