"""Slider velocity estimation from noisy positions (the ``estimator:`` section; docs/controllers.md, docs/tuning.md):
the plant's velocity, backward differencing, or a per-axis steady-state Kalman filter predicting with ``qdd_D`` or
the model's ``forward_dynamics``, without or with a disturbance state. Kalman model per axis, period ``T``,
``z = q + v``, ``v ~ N(0, r)``, gain ``L`` of :mod:`.kalman_gains`::

    x = (q, qd),  x_{k+1} = F x_k + G (a_k + w_k),  F = [[1, T], [0, 1]],  G = [T^2/2, T],  w_k ~ N(0, s_a^2)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pantograph_control.core.kalman_gains import (disturbance_gain, disturbance_process_noise, disturbance_transition,
                                                   riccati_step, steady_state_gain)
from pantograph_control.core.schema import ConfigError, Section, finite_floats3, finite_vector3, param, require_positive

__all__ = ["ESTIMATOR_TYPES", "EstimatorSettings", "MeasuredVelocity", "FiniteDifference", "KalmanVelocityEstimator",
           "DisturbanceObserver", "make_estimator"]

ESTIMATOR_TYPES = ("measured", "difference", "kalman", "kalman_disturbance")


@dataclass(frozen=True)
class EstimatorSettings(Section):
    """The ``estimator:`` YAML section (symbols of the module docstring; units in each ``param``)."""

    key = "estimator"

    type: str = param(
        "measured", choices=ESTIMATOR_TYPES,
        description="Velocity source of the controller: the plant's measured velocity, a backward "
                    "difference of the measured positions, or the model-based Kalman observer.")
    position_noise_variance_m2: float = param(
        1e-9, unit="m^2", gt=0.0, le=1.0,
        description="Variance r of the position measurement noise (the paper's noisy case: 1e-9).")
    acceleration_noise_variance_m2_s4: float = param(
        2.0, unit="m^2/s^4", gt=0.0, le=1.0e12,
        description="Variance of the unmodelled acceleration per sample; larger: faster, noisier filter.")
    use_acceleration_hint: bool = param(
        True, description="Predict with the desired acceleration qdd_D (removes the lag on the trajectory).")
    disturbance_rate_noise_variance_m2_s6: float = param(
        30.0, unit="m^2/s^6", gt=0.0, le=1.0e15,
        description="kalman_disturbance only: variance of the change per sample of the disturbance "
                    "acceleration's rate; larger: the bias state follows faster.")
    cold_start_disturbance_std_m_s2: float = param(
        1.5, unit="m/s^2", ge=0.0, le=1.0e6,
        description="kalman_disturbance only: prior std of the disturbance acceleration at a reset, on top "
                    "of its steady-state one (the gain then follows the Riccati recursion from the reset "
                    "until it is the steady-state gain); 1.5: a 4 kg payload's weight on y.")


class MeasuredVelocity:
    """Pass-through: positions and velocity as the plant measures them."""

    name = "measured"
    #: Standard deviation of the noise on ``qd_k - qd_{k-1}`` [m/s]: the plant's velocity is exact.
    velocity_increment_std_m_s = 0.0

    def reset(self, q, qd=None) -> None:
        """Nothing to forget."""

    def update(self, q_measured, acceleration_hint=None, qd_measured=None, applied_force_N=None):
        """``(q_measured, qd_measured)``; ``qd_measured`` [m/s] is required."""
        if qd_measured is None:
            raise ValueError("estimator type 'measured' needs qd_measured (the plant's velocity)")
        return np.array(finite_floats3(q_measured, "q_measured")), np.array(finite_floats3(qd_measured, "qd_measured"))


class FiniteDifference:
    """Backward differencing ``qd_k = (q_k - q_{k-1}) / T`` (the naive baseline)."""

    name = "difference"

    def __init__(self, rate_hz: float, position_noise_variance_m2: float = 1e-9):
        self.period_s = 1.0 / require_positive("rate_hz", rate_hz)
        # qd_k - qd_{k-1} = (n_k - 2 n_{k-1} + n_{k-2}) / T for position noise n: variance 6 r / T^2.
        self.velocity_increment_std_m_s = math.sqrt(6.0 * position_noise_variance_m2) / self.period_s
        self.reset(np.zeros(3))

    def reset(self, q, qd=None) -> None:
        """Restart at position ``q`` [m] (velocity ``qd`` or zero until the next sample)."""
        self._q = finite_vector3(q, "q").copy()
        self._qd = np.zeros(3) if qd is None else finite_vector3(qd, "qd").copy()
        self._fresh = True

    def update(self, q_measured, acceleration_hint=None, qd_measured=None, applied_force_N=None):
        """Return ``(q_measured, (q_measured - q_previous) / T)`` [m], [m/s]."""
        q = finite_vector3(q_measured, "q_measured")
        if self._fresh:  # the first sample after reset has no previous one
            self._fresh = False
            qd = self._qd.copy()
        else:
            qd = (q - self._q) / self.period_s
        self._q = q.copy()
        return q.copy(), qd


class KalmanVelocityEstimator:
    """Per-axis steady-state Kalman filter of the module docstring, ``gain`` ``(L_q [-], L_qd [1/s])`` on every axis.
    ``use_acceleration_hint`` predicts with ``model.forward_dynamics`` of the applied force, or else with the hint."""

    name = "kalman"

    def __init__(self, rate_hz: float, position_noise_variance_m2: float = 1e-9,
                 acceleration_noise_variance_m2_s4: float = 10.0, use_acceleration_hint: bool = True, model=None):
        self.period_s = 1.0 / require_positive("rate_hz", rate_hz)
        self.gain, self.covariance = steady_state_gain(self.period_s, acceleration_noise_variance_m2_s4,
                                                       position_noise_variance_m2)
        self.use_acceleration_hint = bool(use_acceleration_hint)
        if model is not None and not hasattr(model, "forward_dynamics"):
            raise ConfigError(f"the estimator's model needs forward_dynamics(q, qd, f), got {model!r}")
        self.model = model
        self._position_noise_variance_m2 = position_noise_variance_m2
        self._acceleration_noise_variance_m2_s4 = acceleration_noise_variance_m2_s4
        self.reset(np.zeros(3))

    @property
    def velocity_increment_std_m_s(self) -> float:
        """Noise share of ``qd_k - qd_{k-1}`` [m/s]: ``L_qd sqrt(S)``, ``S = P-_00 + r`` the innovation variance."""
        # P = (I - L H) P-, so P-_00 = P_00 / (1 - L_q).
        innovation_variance = self.covariance[0, 0] / (1.0 - self.gain[0]) + self._position_noise_variance_m2
        return float(self.gain[1] * math.sqrt(innovation_variance))

    def reset(self, q, qd=None) -> None:
        """Restart the filter at position ``q`` [m] and velocity ``qd`` [m/s] (default 0)."""
        self._q = finite_vector3(q, "q").copy()
        self._qd = np.zeros(3) if qd is None else finite_vector3(qd, "qd").copy()

    def update(self, q_measured, acceleration_hint=None, qd_measured=None, applied_force_N=None):
        """One predict-correct step: ``(q [m], qd [m/s])``, predicted with the model of ``applied_force_N`` [N]
        (held over the last period), else ``acceleration_hint`` [m/s^2]; ``qd_measured`` is ignored."""
        z = finite_vector3(q_measured, "q_measured")
        T = self.period_s
        q_pred = self._q + T * self._qd
        qd_pred = self._qd
        a = self._prediction_acceleration(acceleration_hint, applied_force_N)
        if a is not None:
            q_pred = q_pred + (0.5 * T * T) * a
            qd_pred = qd_pred + T * a
        innovation = z - q_pred
        self._q = q_pred + self.gain[0] * innovation
        self._qd = qd_pred + self.gain[1] * innovation
        return self._q.copy(), self._qd.copy()

    def _prediction_acceleration(self, acceleration_hint, applied_force_N):
        """Acceleration to predict with over the last period [m/s^2], or None (see :meth:`update`)."""
        if not self.use_acceleration_hint:
            return None
        if self.model is not None and applied_force_N is not None:
            f = finite_vector3(applied_force_N, "applied_force_N")
            return np.asarray(self.model.forward_dynamics(self._q, self._qd, f), dtype=float)
        return None if acceleration_hint is None else finite_vector3(acceleration_hint, "acceleration_hint")


#: A cold start's gain is the steady-state one once every entry is within this relative difference.
COLD_START_GAIN_RTOL = 1e-3


class DisturbanceObserver(KalmanVelocityEstimator):
    """Model-based Kalman observer with a disturbance acceleration ``d`` [m/s^2] and its rate ``dd`` per axis. ``d``
    (model error, payload), an integrated random walk, follows a ramp with no steady bias in ``qd``:
    ``x_{k+1} = F x_k + G (a_k + w_k) + (0, 0, 0, v_k)``, ``x = (q, qd, d, dd)``, ``G = (T^2/2, T, 0, 0)``,
    ``v_k ~ N(0, s_dd^2)``. After a reset with ``cold_start_disturbance_std_m_s2`` [m/s^2] the gain follows the
    Riccati recursion (position: one raw sample; this much more disturbance std) until within
    :data:`COLD_START_GAIN_RTOL` of the steady gain."""

    name = "kalman_disturbance"

    def __init__(self, rate_hz: float, *args, disturbance_rate_noise_variance_m2_s6: float = 300.0,
                 cold_start_disturbance_std_m_s2: float | None = None, **kwargs):
        super().__init__(rate_hz, *args, **kwargs)
        T, s_a2, r = self.period_s, self._acceleration_noise_variance_m2_s4, self._position_noise_variance_m2
        self.steady_gain, self.covariance = disturbance_gain(T, s_a2, disturbance_rate_noise_variance_m2_s6, r)
        self.gain = self.steady_gain
        self._F = disturbance_transition(T)
        self._G = np.array([0.5 * T**2, T, 0.0, 0.0])
        self._Q = disturbance_process_noise(T, s_a2, disturbance_rate_noise_variance_m2_s6)
        self._cold_start_P = None
        if cold_start_disturbance_std_m_s2 is not None:
            P = self.covariance.copy()
            P[0, :] = P[:, 0] = 0.0
            P[0, 0] = r
            P[2, 2] += cold_start_disturbance_std_m_s2**2
            self._cold_start_P = P
        self.reset(np.zeros(3))

    def reset(self, q, qd=None) -> None:
        """Restart at ``q`` [m], ``qd`` [m/s] (default 0), with no disturbance; a cold start if one is set."""
        super().reset(q, qd)
        self._x = np.zeros((4, 3))  # rows q, qd, d, dd; columns the axes
        self._x[0], self._x[1] = self._q, self._qd
        if hasattr(self, "steady_gain"):  # not during the base class's constructor
            self.gain = self.steady_gain
            self._P = None if self._cold_start_P is None else self._cold_start_P.copy()

    def _next_gain(self) -> np.ndarray:
        """This sample's gain: the Riccati recursion while a cold start lasts, else the steady-state gain."""
        if self._P is None:
            return self.steady_gain
        L, self._P = riccati_step(self._F, self._Q, self._position_noise_variance_m2, self._P)
        if np.max(np.abs(L - self.steady_gain) / np.abs(self.steady_gain)) < COLD_START_GAIN_RTOL:
            self._P = None
            return self.steady_gain
        return L

    @property
    def disturbance_m_s2(self) -> np.ndarray:
        """Estimated unexplained acceleration per slider [m/s^2] (a copy)."""
        return self._x[2].copy()

    def update(self, q_measured, acceleration_hint=None, qd_measured=None, applied_force_N=None):
        """One predict-correct step; arguments and result as in :meth:`KalmanVelocityEstimator.update`."""
        z = finite_vector3(q_measured, "q_measured")
        a = self._prediction_acceleration(acceleration_hint, applied_force_N)
        x = self._F @ self._x
        if a is not None:
            x += np.outer(self._G, a)
        self.gain = self._next_gain()
        x += np.outer(self.gain, z - x[0])
        self._x = x
        self._q, self._qd = x[0].copy(), x[1].copy()  # the model's acceleration is taken at these
        return self._q.copy(), self._qd.copy()


def make_estimator(settings: EstimatorSettings, rate_hz: float, model=None):
    """The estimator ``settings.type`` at ``rate_hz`` [Hz]; a ``model`` makes the Kalman types model-based."""
    s = settings
    if s.type == "measured":
        return MeasuredVelocity()
    if s.type == "difference":
        return FiniteDifference(rate_hz, s.position_noise_variance_m2)
    args = (rate_hz, s.position_noise_variance_m2, s.acceleration_noise_variance_m2_s4, s.use_acceleration_hint)
    if s.type == "kalman":
        return KalmanVelocityEstimator(*args, model=model)
    if s.type == "kalman_disturbance":
        return DisturbanceObserver(*args, model=model,
                                   cold_start_disturbance_std_m_s2=s.cold_start_disturbance_std_m_s2,
                                   disturbance_rate_noise_variance_m2_s6=s.disturbance_rate_noise_variance_m2_s6)
    raise ConfigError(f"estimator.type must be one of {list(ESTIMATOR_TYPES)}, got {s.type!r}")
