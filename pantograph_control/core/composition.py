"""The composition root: the nominal model, the controller and the velocity estimator, built together.

Every closed loop (the in-process loop of ``tools/simulate.py``, the study's
``simulate_case`` and the controller node's :class:`~pantograph_control.core.control_loop.ControlLoop`)
gets its model, controller and estimator from :func:`build_control_stack`, so the three
always share one nominal model: the controller's feed-forward or internal model (eqs. 41, 45)
and the model-based observer predict with the same masses and payload. With payload
estimation, that one model is a :class:`~pantograph_control.core.payload_estimation.CorrectedModel`
whose payload and inertia error the stack's payload estimator updates. On a parameter
change the whole stack is built again (off the control tick) and swapped in as a whole.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["ControlStack", "build_control_stack"]


@dataclass(frozen=True)
class ControlStack:
    """What one control loop runs, built from one settings object.

    Attributes
    ----------
    model : NominalPlant
        The nominal lumped-mass model (paper section 5) with the assumed payload [kg].
    controller : TrackingController
        A fresh controller (not yet running) that uses ``model``.
    estimator : velocity estimator or None
        From :func:`pantograph_control.core.estimation.make_estimator`, predicting with
        ``model``; None passes the measured velocity through.
    payload_estimator : PayloadEstimator or None
        Sets ``model``'s payload on line (:mod:`pantograph_control.core.payload_estimation`);
        None keeps the assumed payload.
    """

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
    """Build the nominal model, the controller and the estimator from ``settings``.

    Parameters
    ----------
    settings : Settings
        Reads ``geometry``, ``nominal_masses``, ``payload_kg``, ``rates.control_hz``,
        ``actuators.force_limit_N``, ``controller`` and ``estimator``
        (:class:`pantograph_control.core.settings.Settings`).
    controller_type : str, optional
        Controller to build (default: ``settings.controller.type``).
    use_estimator : bool
        False: no estimator (the measured velocity is used as it is).
    estimator_type : str, optional
        Estimator type instead of ``settings.estimator.type``.
    model_payload_kg : float, optional
        Payload the model assumes [kg] instead of ``settings.payload_kg``.
    payload_estimation : PayloadEstimationSettings, optional
        With ``enabled``: the model is wrapped in a ``CorrectedModel`` (before the controller
        and the estimator get it) and a ``PayloadEstimator`` of these settings updates it.

    Raises
    ------
    ConfigError
        With the core's reason (unknown controller or estimator, gains that do not suit the rate, ...).
    """
    from dataclasses import replace

    from pantograph_control.core.controllers import make_controller
    from pantograph_control.core.dynamics import NominalPlant
    from pantograph_control.core.estimation import EstimatorSettings, make_estimator

    model = NominalPlant.from_settings(settings)
    if model_payload_kg is not None:
        model.payload = model_payload_kg
    estimating = payload_estimation is not None and payload_estimation.enabled
    if estimating:
        from pantograph_control.core.payload_estimation import CorrectedModel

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
    payload_estimator = None
    if estimating:
        from pantograph_control.core.payload_estimation import PayloadEstimator

        # Its residual's noise includes that of the estimated velocity the controller uses.
        payload_estimator = PayloadEstimator(model, rate_hz, payload_estimation,
                                             getattr(estimator, "velocity_increment_std_m_s", 0.0))
    return ControlStack(model, controller, estimator, payload_estimator)
