"""A recorded run as arrays (``RunSeries``), its per-topic checks and its tracking metrics."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pantograph_control.core.closed_loop import RunMetrics, compute_metrics
from pantograph_control.core.settings import ActuatorLimits, Geometry, Rates
from pantograph_control.core.kinematics import PantographKinematics


#: Topics a bag must hold, relative to the namespace.
REQUIRED_TOPICS = ("joint_states", "force_command", "desired_end_effector", "actual_end_effector", "tracking_error")
#: Optional: the plant's true end-effector; the error is measured against it when recorded (as in-process
#: runs do), else against the controller's ``actual_end_effector`` (from the measured sliders).
TRUE_END_EFFECTOR_TOPIC = "end_effector"
AXES = "xyz"
DEFAULT_TRANSIENT_S = 0.1


class ReportError(ValueError):
    """A bag cannot be reported on (missing topics, no samples, gaps in lockstep); the message says why."""


@dataclass
class TopicCheck:
    """A control-rate topic's samples against the control period.

    ``messages`` in the bag (re-sent states included); ``samples``: distinct stamps on the own-period grid
    (lockstep) or in the span (real time); ``expected``: grid points over the span (real time: samples
    plus those missing in the gaps); ``gaps_s``: ``(start, end)`` [s] of each stretch of missing samples;
    ``off_grid``: stamps off the grid (lockstep only).
    """

    topic: str
    messages: int
    samples: int
    expected: int
    gaps_s: list = field(default_factory=list)
    off_grid: int = 0

    @property
    def missing(self) -> int:
        """Samples of the grid that are not in the bag."""
        return self.expected - self.samples


@dataclass
class RunSeries:
    """Time series of one run, in SI units, times [s] relative to the run's first sample.

    Every array is sampled at the stamps present on every topic it joins: a sample missing on one topic
    is left out of all (never interpolated) and shows in ``gaps_s`` (``(start, end)`` [s]).

    Attributes
    ----------
    t_s, force_t_s : ndarray, shape (N,)
        Times of the samples and of the forces (the same) [s].
    ee_desired_m, ee_actual_m, ee_error_m : ndarray, shape (N, 3)
        Desired and actual end-effector position and ``E_des - E`` [m].
    force_N : ndarray, shape (N, 3)
        Commanded actuator force [N]; ``force_limit_N`` its limits (the saturation share).
    joint_t_s, joint_q_m : ndarray
        Measured slider positions from ``joint_states`` (may be empty).
    period_s : float
        Period [s] of the joined samples (a multiple of the control period if decimated).
    checks : list of TopicCheck
        Per-topic count and stamp check; ``info``: free-form facts (bag, message counts, parameters).
    """

    label: str
    t_s: np.ndarray
    ee_desired_m: np.ndarray
    ee_actual_m: np.ndarray
    ee_error_m: np.ndarray
    force_t_s: np.ndarray
    force_N: np.ndarray
    geometry: Geometry = field(default_factory=Geometry)
    force_limit_N: tuple = field(default_factory=lambda: tuple(ActuatorLimits().force_limit_N))
    joint_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    joint_q_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    period_s: float = field(default_factory=lambda: Rates().control_period_s)
    gaps_s: list = field(default_factory=list)
    checks: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def magnification(self) -> np.ndarray:
        """``dE/dp`` per axis: the diagonal of the kinematics' constant Jacobian (eqs. 9-10)."""
        return np.diag(PantographKinematics(self.geometry).jacobian).copy()

    @property
    def joint_error_m(self) -> np.ndarray:
        """Slider-space error ``q_des - q`` [m] (exact: the kinematics are linear)."""
        return self.ee_error_m / self.magnification


def series_metrics(run: RunSeries, transient_s: float = DEFAULT_TRANSIENT_S) -> RunMetrics:
    """The core's :func:`~pantograph_control.core.closed_loop.compute_metrics` of a run (as in-process runs);
    the start window is ``transient_s`` [s] from the first sample."""
    if len(run.t_s) == 0:
        raise ReportError(f"{run.label}: no samples to measure")
    if len(run.force_N) != len(run.t_s):
        raise ReportError(f"{run.label}: {len(run.force_N)} force samples for {len(run.t_s)} end-effector "
                          "samples; the metrics need both at the same instants")
    return compute_metrics(run.t_s - run.t_s[0], run.ee_actual_m, run.ee_desired_m, run.force_N,
                           run.period_s, run.force_limit_N, start_window_s=transient_s)
