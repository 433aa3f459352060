"""Slider velocity estimation from noisy position measurements (the ``estimator:`` section).

The paper's noise case (section 7) puts Gaussian noise of variance 1e-9 m^2
(sigma = 3.2e-5 m) on the measured slider positions and leaves filtering as
future work. Differencing such positions at 1 kHz gives velocity noise of
``sqrt(2) sigma / T = 0.045 m/s`` RMS, which the IPID's ``Kd`` of about
1.4e4-1.9e4 N s/m turns into 600-900 N RMS of force noise, against a 1500 N
actuator limit (docs/controllers.md). This module provides:

* ``measured``: pass the plant's measured velocity through (no filtering);
* ``difference``: backward differencing (the naive baseline, for comparison);
* ``kalman``: a per-axis steady-state Kalman filter on the discrete
  white-noise-acceleration model, optionally driven by a known acceleration:
  the desired acceleration ``qdd_D`` (removes its lag on the trajectory and
  leaves only the tracking-error dynamics to be filtered) or, with a model and
  the applied force, the model's acceleration (removes the lag from the loop).

Kalman model (per axis, period ``T``)
------------------------------------
State ``x = (q, qd)``, measurement ``z = q + v``, ``v ~ N(0, r)``::

    x_{k+1} = F x_k + G (a_k + w_k),  F = [[1, T], [0, 1]],  G = [T^2/2, T]
    w_k ~ N(0, s_a^2)   (acceleration not explained by the hint a_k)

The steady-state gain ``L = (alpha, beta/T)`` solves the discrete Riccati
equation (iterated at construction, no scipy); for this model it equals
Kalata's closed form (tracking index ``lam = s_a T^2 / sqrt(r)``)::

    rho = (4 + lam - sqrt(8 lam + lam^2)) / 4,  alpha = 1 - rho^2,
    beta = 2 (2 - alpha) - 4 sqrt(1 - alpha).

Update: predict ``x- = F x + G a``, correct ``x = x- + L (z - q-)``. The
filter is of type 2: a constant velocity is tracked without steady error, and
a constant acceleration too when it is given as the hint.

In the closed loop (docs/tuning.md)
-----------------------------------
The desired acceleration is exogenous: in the perturbation loop it predicts
nothing, so the filter's lag sits inside the IPID velocity loop. With the old
per-axis gains (fastest coupled mode of ``M^-1 Kd`` at 371 rad/s) the discrete
loop had a spectral radius of 1.0116 (a 48 Hz oscillation growing at 11 1/s);
:mod:`pantograph_control.tools.tuning` now bounds the gains by the gain margin of the
discrete loop *with* this filter. Alternatively, given a ``model``
(:class:`~pantograph_control.core.dynamics.NominalPlant`) and the force applied over
the last period (``update(..., applied_force_N=f)``), the prediction uses the
model's acceleration ``forward_dynamics(q_hat, qd_hat, f)``: a model-based
observer whose error dynamics, with an exact model, do not depend on the
controller (separation principle), which removes the lag from the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pantograph_control.core.config import ConfigError, finite_vector3, mapping_to_dataclass, require_positive
from pantograph_control.core.schema import check_fields, param

__all__ = [
    "ESTIMATOR_TYPES",
    "EstimatorSettings",
    "MeasuredVelocity",
    "FiniteDifference",
    "KalmanVelocityEstimator",
    "steady_state_gain",
    "kalata_gains",
    "make_estimator",
]

ESTIMATOR_TYPES = ("measured", "difference", "kalman")


@dataclass(frozen=True)
class EstimatorSettings:
    """The ``estimator:`` YAML section.

    Parameters
    ----------
    type : str
        ``'measured'`` (use the plant's velocity), ``'difference'`` or ``'kalman'``.
    position_noise_variance_m2 : float
        Variance ``r`` of the position measurement noise [m^2], > 0 (paper: 1e-9).
    acceleration_noise_variance_m2_s4 : float
        Variance ``s_a^2`` of the unmodelled acceleration per sample [m^2/s^4], > 0.
        Larger: faster, noisier filter.
    use_acceleration_hint : bool
        Feed the acceleration given to :meth:`update` (the desired acceleration)
        into the prediction.
    """

    type: str = param(
        "measured", choices=ESTIMATOR_TYPES,
        description="Velocity source of the controller: the plant's measured velocity, a backward "
                    "difference of the measured positions, or the model-based Kalman observer.",
    )
    position_noise_variance_m2: float = param(
        1e-9, unit="m^2", gt=0.0, le=1.0,
        description="Variance r of the position measurement noise (the paper's noisy case: 1e-9).",
    )
    acceleration_noise_variance_m2_s4: float = param(
        10.0, unit="m^2/s^4", gt=0.0, le=1.0e12,
        description="Variance of the unmodelled acceleration per sample; larger: faster, noisier filter.",
    )
    use_acceleration_hint: bool = param(
        True, description="Predict with the desired acceleration qdd_D (removes the lag on the trajectory).",
    )

    def __post_init__(self):
        check_fields(self, "estimator")

    @classmethod
    def from_mapping(cls, mapping) -> "EstimatorSettings":
        """Build from the ``estimator:`` mapping; unknown keys raise ConfigError."""
        return mapping_to_dataclass(cls, mapping, "estimator")


def kalata_gains(period_s: float, acceleration_noise_variance: float, position_noise_variance: float):
    """Closed-form steady-state ``(alpha, beta)`` of the white-noise-acceleration Kalman filter.

    Parameters
    ----------
    period_s : float
        Sample period ``T`` [s].
    acceleration_noise_variance : float
        ``s_a^2`` [m^2/s^4].
    position_noise_variance : float
        ``r`` [m^2].

    Returns
    -------
    (alpha, beta) : tuple of float
        Position gain [-] and velocity gain times ``T`` [-].
    """
    lam = math.sqrt(acceleration_noise_variance) * period_s**2 / math.sqrt(position_noise_variance)
    rho = (4.0 + lam - math.sqrt(8.0 * lam + lam * lam)) / 4.0
    alpha = 1.0 - rho * rho
    beta = 2.0 * (2.0 - alpha) - 4.0 * math.sqrt(1.0 - alpha)
    return alpha, beta


def steady_state_gain(
    period_s: float,
    acceleration_noise_variance: float,
    position_noise_variance: float,
    *,
    tol: float = 1e-13,
    max_iter: int = 200000,
):
    """Steady-state Kalman gain ``L = (L_q [-], L_qd [1/s])`` by iterating the Riccati recursion.

    Returns
    -------
    L : ndarray, shape (2,)
    P : ndarray, shape (2, 2)
        Steady-state *a posteriori* covariance [m^2, m^2/s, m^2/s^2].
    """
    T = period_s
    F = np.array([[1.0, T], [0.0, 1.0]])
    G = np.array([[0.5 * T * T], [T]])
    Q = acceleration_noise_variance * (G @ G.T)
    r = position_noise_variance
    P = np.diag([r, r / T**2])  # start: the differencing estimate's covariance
    L = np.zeros(2)
    for _ in range(max_iter):
        Pm = F @ P @ F.T + Q
        L_new = Pm[:, 0] / (Pm[0, 0] + r)
        P = Pm - np.outer(L_new, Pm[0, :])
        if np.max(np.abs(L_new - L) / np.maximum(np.abs(L_new), 1e-300)) < tol:
            return L_new, P
        L = L_new
    raise RuntimeError("Riccati iteration did not converge")  # pragma: no cover


class MeasuredVelocity:
    """Pass-through: positions as measured, velocity as measured by the plant."""

    name = "measured"

    def reset(self, q, qd=None) -> None:
        """Nothing to forget."""

    def update(self, q_measured, acceleration_hint=None, qd_measured=None, applied_force_N=None):
        """Return ``(q_measured, qd_measured)``; ``qd_measured`` [m/s] is required."""
        if qd_measured is None:
            raise ValueError("estimator type 'measured' needs qd_measured (the plant's velocity)")
        return finite_vector3(q_measured, "q_measured").copy(), finite_vector3(qd_measured, "qd_measured").copy()


class FiniteDifference:
    """Backward differencing ``qd_k = (q_k - q_{k-1}) / T`` (the naive baseline)."""

    name = "difference"

    def __init__(self, rate_hz: float):
        self.period_s = 1.0 / require_positive("rate_hz", rate_hz)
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
    """Per-axis steady-state Kalman filter on the white-noise-acceleration model.

    Parameters
    ----------
    rate_hz : float
        Update rate [Hz] (the control rate).
    position_noise_variance_m2 : float
        ``r`` [m^2].
    acceleration_noise_variance_m2_s4 : float
        ``s_a^2`` [m^2/s^4].
    use_acceleration_hint : bool
        Predict with an acceleration: the model's for the applied force if
        ``model`` is set and :meth:`update` gets ``applied_force_N``, otherwise the
        ``acceleration_hint`` given to :meth:`update`.
    model : NominalPlant, optional
        ``forward_dynamics(q, qd, f) -> qdd``, for the model-based prediction.

    Attributes
    ----------
    gain : ndarray, shape (2,)
        ``(alpha, beta/T)`` [-, 1/s], the same for the three axes.
    """

    name = "kalman"

    def __init__(
        self,
        rate_hz: float,
        position_noise_variance_m2: float = 1e-9,
        acceleration_noise_variance_m2_s4: float = 10.0,
        use_acceleration_hint: bool = True,
        model=None,
    ):
        self.period_s = 1.0 / require_positive("rate_hz", rate_hz)
        self.gain, self.covariance = steady_state_gain(
            self.period_s, acceleration_noise_variance_m2_s4, position_noise_variance_m2
        )
        self.use_acceleration_hint = bool(use_acceleration_hint)
        if model is not None and not hasattr(model, "forward_dynamics"):
            raise ConfigError(f"the estimator's model needs forward_dynamics(q, qd, f), got {model!r}")
        self.model = model
        self.reset(np.zeros(3))

    def reset(self, q, qd=None) -> None:
        """Restart the filter at position ``q`` [m] and velocity ``qd`` [m/s] (default 0)."""
        self._q = finite_vector3(q, "q").copy()
        self._qd = np.zeros(3) if qd is None else finite_vector3(qd, "qd").copy()

    def update(self, q_measured, acceleration_hint=None, qd_measured=None, applied_force_N=None):
        """One predict-correct step.

        Parameters
        ----------
        q_measured : 3 floats
            Measured slider positions [m].
        acceleration_hint : 3 floats, optional
            Known acceleration over the last period [m/s^2] (e.g. ``qdd_D``).
            Ignored when the acceleration comes from the model (below).
        qd_measured : ignored
            Accepted for a uniform interface.
        applied_force_N : 3 floats, optional
            Slider force held over the last period [N]. With a ``model`` (and
            ``use_acceleration_hint``), the prediction uses the model's acceleration
            ``model.forward_dynamics(q_hat, qd_hat, applied_force_N)`` from the
            previous estimate: a model-based observer, whose error dynamics are
            independent of the controller (separation; docs/tuning.md).

        Returns
        -------
        (q_filtered [m], qd_estimate [m/s]) : tuple of ndarray (3,)
        """
        z = finite_vector3(q_measured, "q_measured")
        T = self.period_s
        q_pred = self._q + T * self._qd
        qd_pred = self._qd
        a = None
        if self.use_acceleration_hint:
            if self.model is not None and applied_force_N is not None:
                f = finite_vector3(applied_force_N, "applied_force_N")
                a = np.asarray(self.model.forward_dynamics(self._q, self._qd, f), dtype=float)
            elif acceleration_hint is not None:
                a = finite_vector3(acceleration_hint, "acceleration_hint")
        if a is not None:
            q_pred = q_pred + (0.5 * T * T) * a
            qd_pred = qd_pred + T * a
        innovation = z - q_pred
        self._q = q_pred + self.gain[0] * innovation
        self._qd = qd_pred + self.gain[1] * innovation
        return self._q.copy(), self._qd.copy()


def make_estimator(settings: EstimatorSettings, rate_hz: float, model=None):
    """Build the estimator named by ``settings.type`` at ``rate_hz`` [Hz].

    ``model`` (a :class:`~pantograph_control.core.dynamics.NominalPlant`, optional) turns
    the Kalman filter into a model-based observer when :meth:`KalmanVelocityEstimator.update`
    is given ``applied_force_N``; the other types ignore it.
    """
    if settings.type == "measured":
        return MeasuredVelocity()
    if settings.type == "difference":
        return FiniteDifference(rate_hz)
    if settings.type == "kalman":
        return KalmanVelocityEstimator(
            rate_hz,
            settings.position_noise_variance_m2,
            settings.acceleration_noise_variance_m2_s4,
            settings.use_acceleration_hint,
            model=model,
        )
    raise ConfigError(f"estimator.type must be one of {list(ESTIMATOR_TYPES)}, got {settings.type!r}")  # pragma: no cover
