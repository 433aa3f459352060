"""A recorded run as arrays (``RunSeries``), its per-topic checks and its tracking metrics."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pantograph_control.core.closed_loop import RunMetrics, compute_metrics
from pantograph_control.core.settings import ActuatorLimits, Geometry, Rates
from pantograph_control.core.kinematics import PantographKinematics


#: Topics a bag must hold, relative to the namespace.
REQUIRED_TOPICS = (
    "joint_states",
    "force_command",
    "desired_end_effector",
    "actual_end_effector",
    "tracking_error",
)


#: Optional: the plant's simulated (true) end-effector. When a bag has it, the error is
#: measured against it, as the in-process runs measure against the true state; otherwise
#: against the controller's ``actual_end_effector`` (from the measured, possibly noisy, sliders).
TRUE_END_EFFECTOR_TOPIC = "end_effector"


AXES = "xyz"


DEFAULT_TRANSIENT_S = 0.1


class ReportError(ValueError):
    """A bag cannot be reported on (missing topics, no samples, gaps in lockstep); the message says why."""


@dataclass
class TopicCheck:
    """A control-rate topic's samples against the control period.

    Attributes
    ----------
    topic : str
        Absolute topic name.
    messages : int
        Messages in the bag (re-sent states included).
    samples : int
        Distinct stamps on the topic's own-period grid (lockstep) or in the span (real time).
    expected : int
        Periods from the run's first to its last checked stamp, both included
        (real time: the samples plus those missing in the gaps).
    gaps_s : list of (float, float)
        ``(start, end)`` [s] of each stretch of missing samples (relative times).
    off_grid : int
        Stamps that are not a whole number of periods from the run's start (lockstep only).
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
    """Time series of one run, in SI units, times relative to the run's first sample.

    Every array is sampled at the stamps present on every topic it joins: a
    sample missing on one topic is left out of all of them (never interpolated)
    and shows as a gap in ``gaps_s``.

    Attributes
    ----------
    label : str
        Name of the run in plots and tables (controller, bag name).
    t_s : ndarray, shape (N,)
        Times of the samples [s].
    ee_desired_m, ee_actual_m, ee_error_m : ndarray, shape (N, 3)
        Desired and actual end-effector position and ``E_des - E`` [m].
    force_t_s : ndarray, shape (N,)
        Times of the force samples [s] (``t_s``).
    force_N : ndarray, shape (N, 3)
        Commanded actuator force [N].
    geometry : Geometry
        The run's link lengths (for the magnification and the animation).
    force_limit_N : tuple of 3 floats
        Actuator limits used for the saturation share [N].
    joint_t_s, joint_q_m : ndarray
        Measured slider positions from ``joint_states`` (may be empty).
    period_s : float
        Period [s] of the joined samples: the control period, or a multiple of it
        when the monitoring topics are decimated (the force rate's step).
    gaps_s : list of (float, float)
        ``(start, end)`` [s] of every stretch with samples missing on some topic.
    checks : list of TopicCheck
        Per-topic count and stamp check.
    info : dict
        Free-form facts about the run (bag path, message counts, parameters).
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
    """The core's :func:`~pantograph_control.core.closed_loop.compute_metrics` of a run.

    The same definitions as the in-process runs: error against the true (or
    measured) end-effector, force rate over the control period, the start
    window ``transient_s`` [s] from the first sample.
    """
    if len(run.t_s) == 0:
        raise ReportError(f"{run.label}: no samples to measure")
    if len(run.force_N) != len(run.t_s):
        raise ReportError(f"{run.label}: {len(run.force_N)} force samples for {len(run.t_s)} end-effector "
                          "samples; the metrics need both at the same instants")
    return compute_metrics(run.t_s - run.t_s[0], run.ee_actual_m, run.ee_desired_m, run.force_N,
                           run.period_s, run.force_limit_N, start_window_s=transient_s)
