"""One control tick, ``measurement -> velocity estimator -> controller -> force``: the in-process loop and the
controller node both call :meth:`TrackingStep.step`, so lockstep runs compute its forces bit for bit."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["StepResult", "TrackingStep"]


class StepResult(NamedTuple):
    """One tick's saturated ``force_N`` [N] and the state the controller used, estimated if an estimator runs."""

    force_N: np.ndarray
    q_used_m: np.ndarray
    qd_used_m_s: np.ndarray


class TrackingStep:
    """A controller with its optional velocity and payload estimators, advanced one tick at a time. ``estimator``
    None passes the measured velocity through; it is told the last force [N] (``last_force_N``, None before the first
    tick) and desired acceleration. ``payload_estimator`` updates the model's payload."""

    def __init__(self, controller, estimator=None, payload_estimator=None):
        self.controller = controller
        self.estimator = estimator
        self.payload_estimator = payload_estimator
        self.last_force_N = None
        self._last_desired_qdd = None

    def reset(self, q_m, qd_m=None) -> None:
        """Start cold from the measured state: estimator and controller reset, no force history."""
        if self.estimator is not None:
            self.estimator.reset(q_m, qd_m)
        if self.payload_estimator is not None:
            self.payload_estimator.reset()
        self.controller.reset(q_m, qd_m)
        self.last_force_N = None
        self._last_desired_qdd = None

    def step(self, t_s: float, q_m, qd_m, desired, on_estimate=None) -> StepResult:
        """Advance one tick at time ``t_s`` [s] toward ``desired`` (a Setpoint). ``on_estimate(q_used, qd_used)``, if
        given, runs between the estimate and the controller update: the controller node swaps a new configuration in
        there, handed over at this estimate."""
        if self.estimator is None:
            q_used, qd_used = np.asarray(q_m, dtype=float), np.asarray(qd_m, dtype=float)
        else:
            q_used, qd_used = self.estimator.update(q_m, acceleration_hint=self._last_desired_qdd, qd_measured=qd_m,
                                                    applied_force_N=self.last_force_N)
        if on_estimate is not None:
            on_estimate(q_used, qd_used)
        if self.payload_estimator is not None:
            self.payload_estimator.update(q_used, qd_used, self.last_force_N)
        force = np.asarray(self.controller.update(t_s, q_used, qd_used, desired), dtype=float)
        self.last_force_N = np.array(force, dtype=float)
        self._last_desired_qdd = np.array(desired.qdd_m_s2, dtype=float)
        # tuple.__new__ skips the NamedTuple's Python-level __new__ (every tick); the estimators return arrays.
        return tuple.__new__(StepResult, (force, q_used, qd_used))
