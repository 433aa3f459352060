"""The composition root: every closed loop gets its nominal model, controller and estimators from
:func:`build_control_stack`, so they share one model (eqs. 41, 45). A parameter change builds a new stack."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["ControlStack", "build_control_stack"]


@dataclass(frozen=True)
class ControlStack:
    """The nominal ``model`` (paper section 5), a ``controller`` using it, the velocity ``estimator`` predicting
    with it and the ``payload_estimator`` setting its payload on line (either None: none)."""

    model: Any
    controller: Any
    estimator: Any = None
    payload_estimator: Any = None

    def models(self) -> list:
        """Every nominal model the stack's parts hold (the controller's and the estimator's included)."""
        parts = (self.controller, self.estimator, self.payload_estimator)
        return [self.model] + [part.model for part in parts if getattr(part, "model", None) is not None]


def build_control_stack(settings, *, controller_type: str | None = None, use_estimator: bool = True,
                        estimator_type: str | None = None, model_payload_kg: float | None = None,
                        payload_estimation=None) -> ControlStack:
    """The :class:`ControlStack` of ``settings``; a bad name or value raises ``ConfigError``. ``controller_type``,
    ``estimator_type`` and ``model_payload_kg`` [kg] override the settings'; ``use_estimator`` False passes the
    measured velocity through; ``payload_estimation`` with ``enabled`` makes the model a ``CorrectedModel`` that a
    ``PayloadEstimator`` updates."""
    from dataclasses import replace

    from pantograph_control.core.controllers import make_controller
    from pantograph_control.core.dynamics import NominalModel
    from pantograph_control.core.estimation import EstimatorSettings, make_estimator

    model = NominalModel.from_settings(settings)
    if model_payload_kg is not None:
        model.payload = model_payload_kg
    estimating = payload_estimation is not None and payload_estimation.enabled
    if estimating:
        from pantograph_control.core.payload_estimation import CorrectedModel, PayloadEstimator

        model = CorrectedModel(model)
    rate_hz = settings.rates.control_hz
    controller = make_controller(controller_type, settings.controller, model, rate_hz,
                                 settings.actuators.force_limit_N)
    estimator = None
    if use_estimator:
        estimator_settings = settings.estimator or EstimatorSettings()
        if estimator_type is not None:
            estimator_settings = replace(estimator_settings, type=estimator_type)
        estimator = make_estimator(estimator_settings, rate_hz, model=model)
    # The payload estimator's residual noise includes that of the estimated velocity the controller uses.
    payload_estimator = PayloadEstimator(model, rate_hz, payload_estimation, getattr(
        estimator, "velocity_increment_std_m_s", 0.0)) if estimating else None
    return ControlStack(model, controller, estimator, payload_estimator)
