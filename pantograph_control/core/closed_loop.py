"""In-process closed loop (paper section 7): at every ``t_k = k T`` the plant is measured, the tick
(``control_step.TrackingStep``) computes the force, the plant advances one period with it held (zero-order hold)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Protocol, Sequence, runtime_checkable

import numpy as np

from pantograph_control.core.schema import ConfigError, require_int, require_positive
from pantograph_control.core.control_step import TrackingStep
from pantograph_control.core.kinematics import PantographKinematics, WorkspaceError
from pantograph_control.core.trajectories import Setpoint

__all__ = ["Plant", "NominalSimulatedPlant", "RunMetrics", "RunResult", "compute_metrics", "run_closed_loop",
           "DEFAULT_START_WINDOW_S"]

#: Default length of the start window whose errors are reported separately [s].
DEFAULT_START_WINDOW_S = 0.1


@runtime_checkable
class Plant(Protocol):
    """What a loop needs from a simulated robot (this module's nominal one, ``pantograph_sim.plant.Plant``)."""

    def reset(self, q, qd=None) -> None:
        """Put the plant at slider positions ``q`` [m] with velocities ``qd`` [m/s] (default rest)."""

    def step(self, force) -> None:
        """Advance one control period with the slider forces ``force`` [N] held."""

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """What the controller sees: slider positions [m] (noisy if so configured) and velocities [m/s]."""

    def true_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free slider positions [m] and velocities [m/s], for evaluation only."""

    def end_effector(self) -> np.ndarray:
        """True end-effector position ``E`` [m]."""


class NominalSimulatedPlant:
    """The nominal model (paper section 5) as a simulated robot: ``M_N(q) qdd + C_N qd + g_N = f`` by RK4,
    ``substeps`` steps per period ``1 / rate_hz``, the force held; ``model.payload`` is the robot's. Measured
    positions get Gaussian noise ``position_noise_std_m`` [m] (the paper: variance 1e-9 m^2) from ``seed``."""

    def __init__(self, model, rate_hz: float, substeps: int = 8, position_noise_std_m: float = 0.0, seed=None):
        self.model = model
        self.rate_hz = require_positive("rate_hz", rate_hz)
        self.period_s = 1.0 / self.rate_hz
        whole = isinstance(substeps, float) and substeps.is_integer()  # 2.0 is 2 (a YAML or computed count)
        self.substeps = require_int("substeps", int(substeps) if whole else substeps, 1)
        self.position_noise_std_m = require_positive("position_noise_std_m", position_noise_std_m, allow_zero=True)
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self._q, self._qd, self.time_s = np.zeros(3), np.zeros(3), 0.0

    def reset(self, q, qd=None) -> None:
        """Set the state (rest by default), restart the clock and the noise sequence."""
        q = np.array(q, dtype=float)
        self.model.kinematics.check_workspace(q, "initial slider position")
        self._q = q
        self._qd = np.zeros(3) if qd is None else np.array(qd, dtype=float)
        self._rng = np.random.default_rng(self._seed)
        self.time_s = 0.0

    def step(self, force) -> None:
        """Advance one control period with ``force`` [N] held (RK4, ``substeps`` steps)."""
        f = np.asarray(force, dtype=float)
        accel = self.model.forward_dynamics
        h = self.period_s / self.substeps
        q, qd = self._q, self._qd
        for _ in range(self.substeps):
            a1 = accel(q, qd, f)
            q2, qd2 = q + 0.5 * h * qd, qd + 0.5 * h * a1
            a2 = accel(q2, qd2, f)
            q3, qd3 = q + 0.5 * h * qd2, qd + 0.5 * h * a2
            a3 = accel(q3, qd3, f)
            q4, qd4 = q + h * qd3, qd + h * a3
            a4 = accel(q4, qd4, f)
            q = q + (h / 6.0) * (qd + 2.0 * qd2 + 2.0 * qd3 + qd4)
            qd = qd + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        self._q, self._qd = q, qd
        self.time_s += self.period_s

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """Slider positions with Gaussian noise [m] and exact velocities [m/s]."""
        q = self._q.copy()
        if self.position_noise_std_m > 0.0:
            q += self._rng.normal(0.0, self.position_noise_std_m, 3)
        return q, self._qd.copy()

    def true_state(self) -> tuple[np.ndarray, np.ndarray]:
        """True slider positions [m] and velocities [m/s]."""
        return self._q.copy(), self._qd.copy()

    def end_effector(self) -> np.ndarray:
        """True end-effector position [m] (eq. 9-10 from the true slider positions)."""
        return np.asarray(self.model.kinematics.forward(self._q), dtype=float)


@dataclass(frozen=True)
class RunMetrics:
    """Figures of merit of one run over ``t >= 0``, from ``e_E = E_des - E`` [m] at the samples. ``max |e_E|``,
    ``sqrt(mean |e_E|^2)`` [m], ``max |e_E,i|`` per axis (the paper's Table 3), the same over ``t < start_window_s``
    and after it (NaN if empty); per slider ``max |f_i|`` [N] and the RMS of ``(f_i[k] - f_i[k-1]) / T`` [N/s]; the
    share of samples with a force at its limit [-]."""

    max_error_m: float
    rms_error_m: float
    max_error_axis_m: np.ndarray
    start_max_error_m: float
    start_rms_error_m: float
    steady_max_error_m: float
    steady_rms_error_m: float
    peak_force_N: np.ndarray
    rms_force_rate_N_s: np.ndarray
    saturation_fraction: float
    start_window_s: float
    wall_time_s: float

    def summary(self) -> str:
        """Multi-line human-readable summary (mm, N)."""
        fmt = lambda v: np.array2string(np.asarray(v), precision=3, floatmode="fixed")  # noqa: E731
        return "\n".join([
            f"max |e_E|            {1e3 * self.max_error_m:.4f} mm (per axis {fmt(1e3 * self.max_error_axis_m)} mm)",
            f"rms |e_E|            {1e3 * self.rms_error_m:.4f} mm",
            f"start  [0, {self.start_window_s:g}) s   max {1e3 * self.start_max_error_m:.4f} mm, "
            f"rms {1e3 * self.start_rms_error_m:.4f} mm",
            f"steady               max {1e3 * self.steady_max_error_m:.4f} mm, "
            f"rms {1e3 * self.steady_rms_error_m:.4f} mm",
            f"peak |f|             {fmt(self.peak_force_N)} N",
            f"rms df/dt            {fmt(self.rms_force_rate_N_s)} N/s",
            f"in saturation        {100 * self.saturation_fraction:.2f} % of samples",
            f"wall time            {self.wall_time_s:.3f} s"])


def _max_rms(norms: np.ndarray) -> tuple[float, float]:
    if norms.size == 0:
        return math.nan, math.nan
    return float(norms.max()), float(np.sqrt(np.mean(norms**2)))


def compute_metrics(t, E, E_des, f, period_s: float, force_limit_N, start_window_s: float = DEFAULT_START_WINDOW_S,
                    wall_time_s: float = math.nan) -> RunMetrics:
    """:class:`RunMetrics` of ``E``, ``E_des`` [m], ``f`` [N] (n, 3) at times ``t`` [s] (a pre-roll, ``t < 0``,
    ignored); ``period_s`` [s] steps the force rate; ``|f_i| >= force_limit_N[i]`` [N] is saturated."""
    t = np.asarray(t, dtype=float)
    keep = t >= 0.0
    t = t[keep]
    err = (np.asarray(E_des, dtype=float) - np.asarray(E, dtype=float))[keep]
    f = np.asarray(f, dtype=float)[keep]
    norms = np.linalg.norm(err, axis=1)
    start = t < start_window_s
    max_e, rms_e = _max_rms(norms)
    s_max, s_rms = _max_rms(norms[start])
    st_max, st_rms = _max_rms(norms[~start])
    limit = np.broadcast_to(np.asarray(force_limit_N, dtype=float), (3,))
    rate = np.diff(f, axis=0) / period_s
    return RunMetrics(
        max_error_m=max_e, rms_error_m=rms_e,
        max_error_axis_m=np.abs(err).max(axis=0) if err.size else np.full(3, math.nan),
        start_max_error_m=s_max, start_rms_error_m=s_rms, steady_max_error_m=st_max, steady_rms_error_m=st_rms,
        peak_force_N=np.abs(f).max(axis=0) if f.size else np.full(3, math.nan),
        rms_force_rate_N_s=np.sqrt(np.mean(rate**2, axis=0)) if rate.size else np.full(3, math.nan),
        # A tiny relative tolerance: a clipped force equals its limit to the last bit.
        saturation_fraction=float(np.mean(np.any(np.abs(f) >= limit * (1.0 - 1e-12), axis=1))) if f.size else math.nan,
        start_window_s=float(start_window_s), wall_time_s=float(wall_time_s))


@dataclass(frozen=True, eq=False)
class RunResult:
    """Time series (n, 3) at the sample times ``t`` [s] (negative in a pre-roll) and metrics of one run. ``q, qd``
    true, ``q_meas`` the controller's, ``q_des, qd_des`` desired [m, m/s]; ``f`` [N] over ``[t_k, t_k + T)``;
    ``E, E_des`` [m]; ``failure``: why the run stopped early (the series end at the last good sample) or None;
    ``payload_estimate_kg`` (n, 2): the estimate and the model's payload [kg], or None."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_meas: np.ndarray
    q_des: np.ndarray
    qd_des: np.ndarray
    f: np.ndarray
    E: np.ndarray
    E_des: np.ndarray
    metrics: RunMetrics
    controller: str
    trajectory: str
    rate_hz: float
    failure: str | None = None
    payload_estimate_kg: np.ndarray | None = None

    @property
    def error_ee_m(self) -> np.ndarray:
        """``E_des - E`` [m], shape (n, 3)."""
        return self.E_des - self.E


def run_closed_loop(controller, trajectory, plant: Plant, rate_hz: float, duration_s: float | None = None,
                    estimator=None, kinematics: PantographKinematics | None = None, settle_s: float = 0.0,
                    progress: Callable[[int, int], None] | None = None,
                    start_window_s: float = DEFAULT_START_WINDOW_S,
                    force_limit_N: float | Sequence[float] | None = None, payload_estimator=None) -> RunResult:
    """Run ``controller`` (with ``estimator``, ``payload_estimator``) on ``plant`` along ``trajectory``, from rest on
    its first point. ``rate_hz`` [Hz]: the plant's own, if it has one; ``duration_s`` [s] defaults to the
    trajectory's end, ``kinematics`` to its own; ``settle_s`` [s]: a pre-roll (``t < 0``) on the start point, not in
    the metrics; ``progress(k, n)`` every 100 samples; ``force_limit_N`` [N] (default the controller's) counts
    saturation."""
    rate_hz = require_positive("rate_hz", rate_hz)
    plant_rate = getattr(plant, "rate_hz", None)
    if plant_rate is None and getattr(plant, "control_period_s", None):
        plant_rate = 1.0 / plant.control_period_s
    if plant_rate is not None and abs(float(plant_rate) - rate_hz) > 1e-9 * rate_hz:
        raise ConfigError(f"rate_hz = {rate_hz} Hz differs from the plant's control rate {plant_rate} Hz")
    kinematics = kinematics if kinematics is not None else trajectory.kinematics
    duration_s = require_positive("duration_s", trajectory.end_time_s if duration_s is None else duration_s)
    settle_s = require_positive("settle_s", settle_s, allow_zero=True)
    if force_limit_N is None:
        force_limit_N = getattr(controller, "force_limit_N", np.inf)
    n_settle = int(round(settle_s * rate_hz))
    n = n_settle + int(round(duration_s * rate_hz)) + 1  # samples t_0 = -settle_s ... t = duration_s
    period = 1.0 / rate_hz
    times = (np.arange(n) - n_settle) * period
    q_des, qd_des, qdd_des = trajectory.sample_many(times)
    kinematics.check_workspace(q_des[0], f"start of trajectory '{trajectory.name}'")
    tick = TrackingStep(controller, estimator, payload_estimator)
    wall0 = time.perf_counter()
    names = ("q", "qd", "q_c", "f") + (() if payload_estimator is None else ("payload",))
    logs = {name: np.full((n, 2 if name == "payload" else 3), np.nan) for name in names}
    plant.reset(q_des[0], np.zeros(3))
    q_m, qd_m = plant.measure()
    tick.reset(q_m, qd_m)
    failure, last = None, n
    for k in range(n):
        if k > 0:
            q_m, qd_m = plant.measure()
        force, q_used, _ = tick.step(times[k], q_m, qd_m, Setpoint(q_des[k], qd_des[k], qdd_des[k]))
        logs["q"][k], logs["qd"][k] = plant.true_state()
        logs["q_c"][k], logs["f"][k] = q_used, force
        if payload_estimator is not None:
            logs["payload"][k] = payload_estimator.estimate_kg, payload_estimator.applied_kg
        if k == n - 1:
            break
        try:
            plant.step(force)
        except (WorkspaceError, ValueError) as exc:  # the robot ran away: a result, not a crash
            failure = f"plant failed at t = {times[k] + period:.4f} s: {exc}"
            last = k + 1
            break
        if progress is not None and k % 100 == 0:
            progress(k, n)
    if progress is not None:
        progress(n, n)
    wall = time.perf_counter() - wall0
    logs = {name: log[:last] for name, log in logs.items()}
    E = logs["q"] * np.asarray(kinematics.magnification)
    E_des = q_des[:last] * np.asarray(kinematics.magnification)
    metrics = compute_metrics(times[:last], E, E_des, logs["f"], period, force_limit_N,
                              start_window_s=start_window_s, wall_time_s=wall)
    return RunResult(
        t=times[:last], q=logs["q"], qd=logs["qd"], q_meas=logs["q_c"], q_des=q_des[:last], qd_des=qd_des[:last],
        f=logs["f"], E=E, E_des=E_des, metrics=metrics,
        controller=str(getattr(controller, "name", type(controller).__name__)),
        trajectory=str(getattr(trajectory, "name", type(trajectory).__name__)),
        rate_hz=rate_hz, failure=failure, payload_estimate_kg=logs.get("payload"),
    )
