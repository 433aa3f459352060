"""Steady-state gains of the velocity estimators' Kalman filters (:mod:`pantograph_control.core.estimation`). Every
filter here measures the first state (``z = x[0] + v``, ``v ~ N(0, r)``); its gain is found by iterating the discrete
Riccati recursion (no scipy)."""

from __future__ import annotations

import numpy as np

__all__ = ["riccati_step", "riccati_gain", "steady_state_gain", "disturbance_gain",
           "disturbance_process_noise", "disturbance_transition"]


def riccati_step(F, Q, position_noise_variance: float, P):
    """One period of the covariance: gain ``L = P-[:, 0] / (P-_00 + r)``, ``P- = F P F^T + Q``, and ``(I - L H) P-``."""
    Pm = F @ P @ F.T + Q
    L = Pm[:, 0] / (Pm[0, 0] + position_noise_variance)
    return L, Pm - np.outer(L, Pm[0, :])


def riccati_gain(F, Q, position_noise_variance: float, P0, *, tol: float = 1e-13, max_iter: int = 200000):
    """Steady-state gain ``L`` (n,) and *a posteriori* covariance ``P`` (n, n) of the correction
    ``x = x- + L (z - x-[0])``, iterated from ``P0``; ``F``, ``Q`` per period, ``r`` [m^2]."""
    P = np.asarray(P0, dtype=float)
    L = np.zeros(P.shape[0])
    for _ in range(max_iter):
        L_new, P = riccati_step(F, Q, position_noise_variance, P)
        if np.max(np.abs(L_new - L) / np.maximum(np.abs(L_new), 1e-300)) < tol:
            return L_new, P
        L = L_new
    raise RuntimeError("Riccati iteration did not converge")  # pragma: no cover


def steady_state_gain(period_s: float, acceleration_noise_variance: float, position_noise_variance: float):
    """Gain ``L = (L_q [-], L_qd [1/s])`` and covariance ``P`` (2, 2) of the white-noise-acceleration model."""
    T = period_s
    F = np.array([[1.0, T], [0.0, 1.0]])
    G = np.array([[0.5 * T * T], [T]])
    Q = acceleration_noise_variance * (G @ G.T)
    r = position_noise_variance
    P0 = np.diag([r, r / T**2])  # start: the differencing estimate's covariance
    return riccati_gain(F, Q, r, P0)


def disturbance_gain(period_s: float, acceleration_noise_variance: float, disturbance_rate_noise_variance: float,
                     position_noise_variance: float):
    """Gain ``L = (L_q [-], L_qd [1/s], L_d [1/s^2], L_dd [1/s^3])`` and covariance (4, 4) of
    ``x = (q, qd, d, dd)`` (:class:`~pantograph_control.core.estimation.DisturbanceObserver`)."""
    T = period_s
    r = position_noise_variance
    P0 = np.diag([r, r / T**2, r / T**4, r / T**6])
    return riccati_gain(disturbance_transition(T),
                        disturbance_process_noise(T, acceleration_noise_variance, disturbance_rate_noise_variance), r, P0)


def disturbance_process_noise(period_s: float, acceleration_noise_variance: float,
                              disturbance_rate_noise_variance: float) -> np.ndarray:
    """Process noise covariance per period of ``x = (q, qd, d, dd)`` (:func:`disturbance_gain`'s model)."""
    T = period_s
    G = np.array([[0.5 * T * T], [T], [0.0], [0.0]])
    return acceleration_noise_variance * (G @ G.T) + np.diag([0.0, 0.0, 0.0, disturbance_rate_noise_variance])


def disturbance_transition(period_s: float) -> np.ndarray:
    """One period of ``x = (q, qd, d, dd)`` with ``d`` the unexplained acceleration and ``dd`` its rate."""
    T = period_s
    return np.array([[1.0, T, 0.5 * T * T, T**3 / 6.0],
                     [0.0, 1.0, T, 0.5 * T * T],
                     [0.0, 0.0, 1.0, T],
                     [0.0, 0.0, 0.0, 1.0]])
