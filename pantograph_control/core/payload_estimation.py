"""Online payload estimation for the model-based controllers (the ``controller.payload_estimation`` section).

The payload at E enters the nominal model linearly, ``ID_N(q, qd, qdd; m_p) = ID_N(q, qd, qdd; 0) + m_p Y(qdd)``
(paper eq. 16-20), and gravity makes ``m_p`` observable at every sample. Per sample ``k``::

    a_k = (qd_k - qd_{k-1}) / T,   r_k = f_{k-1} - ID_N(q_{k-1}, qd_{k-1}, a_k; 0)       [N]
    Phi_k = [ Y(a_k) | diag(a_k) ],   r_k = Phi_k theta + v_k,   theta = (m_p, dM_x, dM_y, dM_z)

``r`` and ``Phi`` are low-passed (bandwidth ``lambda``) and ``theta``, a random walk, is estimated by a
Kalman filter. The symbols, the bounds, the fallback and the figures: docs/controllers.md, "Online
payload estimation".
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np

from pantograph_control.core.settings import GRAVITY_M_S2, MAX_PAYLOAD_KG
from pantograph_control.core.schema import ConfigError, Section, finite_vector3, param, require_positive

__all__ = ["PayloadEstimationSettings", "PayloadEstimate", "PayloadEstimator", "CorrectedModel", "payload_regressor"]

@dataclass(frozen=True)
class PayloadEstimationSettings(Section):
    """The ``controller.payload_estimation`` section (off by default; symbols of the module docstring)."""

    key = "controller.payload_estimation"

    enabled: bool = param(
        False, description="Estimate the payload at E on line and give it to the controller's nominal model "
                           "(FFOPID's feed-forward, NRIC's internal model, the model-based observer).")
    filter_bandwidth_rad_s: float = param(
        100.0, unit="rad/s", gt=0.0, le=1.0e5,
        description="Bandwidth lambda of the low-pass on the residual and the regressor.")
    residual_std_N: float = param(
        20.0, unit="N", gt=0.0, le=1.0e5,
        description="sigma_r: standard deviation of the filtered residual the regression does not explain "
                    "(smaller: faster, noisier estimate).")
    payload_process_noise_kg2_s: float = param(10.0, unit="kg^2/s", gt=0.0, le=1.0e6,
                                               description="q_m: how fast the payload may change, as a random walk.")
    payload_prior_std_kg: float = param(
        MAX_PAYLOAD_KG, unit="kg", gt=0.0, le=1.0e3,
        description="Prior standard deviation of the payload around the nominal one (also its covariance bound).")
    inertia_correction: bool = param(True, description="Also estimate the nuisance diagonal masses dM (otherwise the "
                                                       "inertia error biases the payload estimate).")
    inertia_prior_std_kg: float = param(
        20.0, unit="kg", gt=0.0, le=1.0e3,
        description="Prior standard deviation of each dM_i (also its covariance bound).")
    inertia_process_noise_kg2_s: float = param(
        1.0, unit="kg^2/s", gt=0.0, le=1.0e6, description="q_dM: random-walk rate of each dM_i.")
    inertia_feedforward: bool = param(
        True, description="Also give dM to the controller's model, bounded by max_inertia_fraction.")
    max_inertia_fraction: float = param(
        0.5, unit="-", gt=0.0, lt=1.0,
        description="Bound on |dM_i| / M_N,ii (nominal diagonal mass at the run's first pose).")
    excitation_acceleration_m_s2: float = param(
        0.05, unit="m/s^2", ge=0.0, le=1.0e3,
        description="dM_i is learnt only while the filtered slider acceleration |a_f,i| exceeds this "
                    "(the payload is always excited by gravity).")
    max_rate_kg_s: float = param(
        4000.0, unit="kg/s", gt=0.0, le=1.0e6,
        description="Fastest change of the payload given to the controller's model (bumpless update).")
    convergence_std_kg: float = param(0.3, unit="kg", gt=0.0, le=1.0e3,
                                      description="Status 'converged' below this payload standard deviation.")
    divergence_margin_kg: float = param(
        1.0, unit="kg", gt=0.0, le=1.0e3,
        description="Fallback to the nominal payload when the unprojected estimate stays more than this outside "
                    "[0, max payload] for divergence_time_s.")
    divergence_time_s: float = param(0.2, unit="s", gt=0.0, le=60.0, description="See divergence_margin_kg.")


@dataclass(frozen=True)
class PayloadEstimate:
    """What the estimator knows after a sample [kg]: ``status`` ``off``, ``estimating``, ``converged`` or
    ``fallback`` (``reason`` says why); ``inertia_excited`` (bool, (3,)): the axes whose ``dM_i`` are learnt now."""

    estimate_kg: float
    std_kg: float
    applied_kg: float
    inertia_error_kg: np.ndarray
    status: str
    reason: str = ""
    inertia_excited: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=bool))

    def diagnostic_values(self) -> dict[str, str]:
        """Key-value strings for a diagnostics status (units in the keys)."""
        return {
            "payload_estimate_kg": f"{self.estimate_kg:.4f}",
            "payload_std_kg": f"{self.std_kg:.4f}",
            "payload_applied_kg": f"{self.applied_kg:.4f}",
            "inertia_error_kg": " ".join(f"{v:.3f}" for v in self.inertia_error_kg),
            "payload_estimation_status": self.status,
            "payload_estimation_reason": self.reason,
            "inertia_excited_xyz": "".join("1" if e else "0" for e in self.inertia_excited)}


def payload_regressor(magnification, qdd) -> np.ndarray:
    """``Y(qdd) = J_E^T (J_E qdd - g)`` [N/kg], ``magnification`` the diagonal of ``J_E`` [-], ``qdd`` [m/s^2]."""
    J = np.asarray(magnification, dtype=float)
    gravity = np.array([0.0, -GRAVITY_M_S2, 0.0])
    return J * (J * np.asarray(qdd, dtype=float) - gravity)


class PayloadEstimator:
    """Estimates the payload at E and gives it, bumplessly, to ``model`` (a :class:`CorrectedModel`'s
    ``inertia_error_kg`` too, with ``inertia_feedforward``); a fallback returns to the payload at construction.
    ``velocity_increment_std_m_s`` [m/s]: the noise on ``qd_k - qd_{k-1}`` of the controller's velocity."""

    def __init__(self, model, rate_hz: float, settings: PayloadEstimationSettings | None = None,
                 velocity_increment_std_m_s: float = 0.0):
        self.settings = s = settings if settings is not None else PayloadEstimationSettings()
        if not hasattr(model, "payload") or not hasattr(model, "inverse_dynamics"):
            raise ConfigError("payload estimation needs a NominalModel-like model (payload, inverse_dynamics), "
                              f"got {model!r}")
        self.model = model
        self.nominal_payload_kg = float(model.payload)
        # The residual is taken against the payload-free model, whatever the controller's model carries.
        base = model.model if isinstance(model, CorrectedModel) else model
        self._corrected = model if isinstance(model, CorrectedModel) and self.settings.inertia_feedforward else None
        self._reference = copy.deepcopy(base)
        self._reference.payload = 0.0
        self._magnification = np.asarray(model.kinematics.magnification, dtype=float)
        self.period_s = 1.0 / require_positive("rate_hz", rate_hz)
        self._beta = 1.0 - math.exp(-s.filter_bandwidth_rad_s * self.period_s)
        inertias = 3 if s.inertia_correction else 0
        self._P_max = np.array([s.payload_prior_std_kg**2] + [s.inertia_prior_std_kg**2] * inertias)
        self._Q = self.period_s * np.array([s.payload_process_noise_kg2_s] + [s.inertia_process_noise_kg2_s] * inertias)
        self._velocity_increment_std = require_positive(
            "velocity_increment_std_m_s", velocity_increment_std_m_s, allow_zero=True)
        self.reset()

    def reset(self) -> None:
        """Start over at the nominal payload (clears a fallback); the model gets the nominal payload."""
        self._restart_estimate()
        self._previous = None  # (q, qd, force) of the last sample
        self._r_f = self._phi_f = None
        self._a_f = np.zeros(3)
        self._excited = np.zeros(3, dtype=bool)
        self._outside_s = 0.0
        self._fallback_reason = ""
        self.applied_kg = self.nominal_payload_kg  # the payload now in the controller's model [kg]
        self.model.payload = self.applied_kg
        self._inertia_bound = None  # [kg], set on the first pose
        if self._corrected is not None:
            self._corrected.inertia_error_kg = np.zeros(3)

    def _restart_estimate(self) -> None:
        """Estimate and covariance back to the nominal payload and the prior."""
        self._theta = np.zeros(len(self._P_max))
        self._theta[0] = self.nominal_payload_kg
        self._theta_free = self._theta.copy()
        self._P = np.diag(self._P_max)

    def continue_from(self, other: "PayloadEstimator") -> None:
        """Take over ``other``'s estimate, covariance, filters, applied payload and fallback (a rebuilt stack)."""
        if len(other._theta) != len(self._theta):  # inertia_correction changed: keep the payload only
            self._theta[0] = other._theta[0]
            self._theta_free[0] = other._theta_free[0]
            self._P[0, 0] = min(other._P[0, 0], self._P_max[0])
        else:
            self._theta, self._theta_free, self._P = other._theta.copy(), other._theta_free.copy(), other._P.copy()
            self._r_f, self._phi_f = other._r_f, other._phi_f
        self._previous, self._a_f, self._excited = other._previous, other._a_f, other._excited
        self._outside_s, self._fallback_reason = other._outside_s, other._fallback_reason
        self._inertia_bound = other._inertia_bound
        if self._inertia_bound is not None:
            self._masses = other._masses
        self.applied_kg = other.applied_kg
        self.model.payload = self.applied_kg
        if self._corrected is not None:
            theirs = other._corrected
            self._corrected.inertia_error_kg = np.zeros(3) if theirs is None else theirs.inertia_error_kg.copy()

    @property
    def estimate_kg(self) -> float:
        """Payload estimate, projected onto ``[0, MAX_PAYLOAD_KG]`` [kg] (what the model is given)."""
        return float(self._theta[0])

    @property
    def unprojected_estimate_kg(self) -> float:
        """The same filter's estimate without the projection [kg] (watched for divergence)."""
        return float(self._theta_free[0])

    def state(self) -> PayloadEstimate:
        """Snapshot for topics and diagnostics (:class:`PayloadEstimate`)."""
        std = math.sqrt(self._P[0, 0]) if math.isfinite(self._P[0, 0]) else math.nan
        if self._fallback_reason:
            status = "fallback"
        elif not self.settings.enabled:
            status = "off"
        else:
            status = "converged" if std < self.settings.convergence_std_kg else "estimating"
        inertia = np.zeros(3) if len(self._theta) == 1 else self._theta[1:].copy()
        return PayloadEstimate(self.estimate_kg, std, self.applied_kg, inertia, status, self._fallback_reason,
                               self._excited.copy())

    def update(self, q, qd, applied_force_N) -> float:
        """Learn from the last period (``applied_force_N`` [N] held over it, None at first); the model's payload
        [kg]."""
        q, qd = finite_vector3(q, "q"), finite_vector3(qd, "qd")
        if not self.settings.enabled or self._fallback_reason:  # back to the nominal payload, rate-limited
            self._previous = (q, qd, None)
            self._apply(self.nominal_payload_kg, np.zeros(3))
            return self.applied_kg
        previous, self._previous = self._previous, (q, qd, None if applied_force_N is None
                                                    else finite_vector3(applied_force_N, "applied_force_N"))
        try:
            if self._inertia_bound is None:  # the residual's masses and the bounds at the run's first pose
                self._masses = np.diag(self._reference.mass_matrix(q))
                self._inertia_bound = self.settings.max_inertia_fraction * self._masses
            if previous is not None and self._previous[2] is not None:
                with np.errstate(over="ignore", invalid="ignore"):  # a non-finite result is checked
                    self._learn(previous[0], previous[1], qd, self._previous[2])
        except (ValueError, ArithmeticError) as exc:  # WorkspaceError is a ValueError
            self._fall_back(f"the nominal model failed: {exc}")
            return self.applied_kg
        if not self._fallback_reason:
            self._apply(self.estimate_kg, self._theta[1:] if len(self._theta) > 1 else np.zeros(3))
        return self.applied_kg

    def _learn(self, q0, qd0, qd1, force) -> None:
        """One filtered regression and Kalman update from the period [q0, qd0] -> qd1 under ``force``."""
        T = self.period_s
        a = (qd1 - qd0) / T
        residual = force - np.asarray(self._reference.inverse_dynamics(q0, qd0, a), dtype=float)
        phi = payload_regressor(self._magnification, a)[:, None]
        if len(self._theta) > 1:
            phi = np.hstack([phi, np.diag(a)])
        if self._r_f is None:  # start the filters on the first sample (consistent: theta is constant)
            self._r_f, self._phi_f, self._a_f = residual, phi, a
        else:
            b = self._beta
            self._r_f = self._r_f + b * (residual - self._r_f)
            self._phi_f = self._phi_f + b * (phi - self._phi_f)
            self._a_f = self._a_f + b * (a - self._a_f)
        H = self._phi_f.copy()
        if H.shape[1] > 1:  # not excited: leave dM_i alone
            self._excited = np.abs(self._a_f) >= self.settings.excitation_acceleration_m_s2
            H[:, 1:] *= self._excited
        P = self._P + np.diag(self._Q)
        S = H @ P @ H.T + self._residual_covariance()
        K = np.linalg.solve(S, H @ P).T
        theta = self._theta + K @ (self._r_f - H @ self._theta)
        free = self._theta_free + K @ (self._r_f - H @ self._theta_free)
        P = P - K @ H @ P
        P = 0.5 * (P + P.T)
        if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(free)) and np.all(np.isfinite(P))):
            self._fall_back(f"non-finite estimate {theta[0]!r} kg or covariance")
            return
        # Keep every variance at or below its prior: scale the rows and columns that exceed it.
        scale = np.sqrt(np.minimum(1.0, self._P_max / np.maximum(np.diag(P), 1e-300)))
        self._P = P * np.outer(scale, scale)
        raw = float(free[0])
        margin = self.settings.divergence_margin_kg
        outside = raw < -margin or raw > MAX_PAYLOAD_KG + margin
        self._outside_s = self._outside_s + T if outside else 0.0
        if self._outside_s >= self.settings.divergence_time_s:
            self._fall_back(f"the estimate diverged: {raw:.3g} kg, more than {margin:g} kg outside "
                            f"[0, {MAX_PAYLOAD_KG:g}] kg for {self._outside_s:.3g} s")
            return
        theta[0] = min(max(theta[0], 0.0), MAX_PAYLOAD_KG)  # projection
        self._theta, self._theta_free = theta, free

    def _residual_covariance(self) -> np.ndarray:
        """``R`` [N^2] at the current projected estimate, ``dM_i`` within its bound (module docstring)."""
        sigma_a = self._velocity_increment_std / self.period_s
        mass = self._masses + self._theta[0] * self._magnification**2
        if len(self._theta) > 1:
            mass = mass + np.clip(self._theta[1:], -self._inertia_bound, self._inertia_bound)
        return np.diag(self.settings.residual_std_N**2 + (mass * sigma_a) ** 2)

    def _apply(self, target_kg: float, inertia_kg) -> None:
        """Move the model's payload (and inertia correction) toward the targets at most ``max_rate_kg_s``."""
        step = self.settings.max_rate_kg_s * self.period_s
        self.applied_kg = self.applied_kg + min(max(target_kg - self.applied_kg, -step), step)
        self.model.payload = self.applied_kg
        if self._corrected is not None:
            bound = np.zeros(3) if self._inertia_bound is None else self._inertia_bound
            current = self._corrected.inertia_error_kg
            target = np.clip(inertia_kg, -bound, bound)
            self._corrected.inertia_error_kg = current + np.clip(target - current, -step, step)

    def _fall_back(self, reason: str) -> None:
        """Stop estimating; the model returns to the nominal payload at ``max_rate_kg_s``."""
        self._fallback_reason = reason
        self._restart_estimate()
        self._apply(self.nominal_payload_kg, np.zeros(3))


class CorrectedModel:
    """The nominal ``model`` with the estimated diagonal inertia error, ``M_N(q) + diag(dM)``; all else is
    ``model``'s."""

    def __init__(self, model):
        self.model = model
        self.inertia_error_kg = np.zeros(3)

    def __getattr__(self, name):
        return getattr(self.model, name)

    payload = property(lambda self: self.model.payload, lambda self, value: setattr(self.model, "payload", value),
                       doc="The wrapped model's payload at E [kg] (settable).")

    def inverse_dynamics(self, q, qd, qdd, out=None):
        """``ID_N(q, qd, qdd) + dM qdd`` [N]."""
        f = self.model.inverse_dynamics(q, qd, qdd, out)
        f += self.inertia_error_kg * np.asarray(qdd, dtype=float)
        return f

    def mass_matrix(self, q) -> np.ndarray:
        """``M_N(q) + diag(dM)`` [kg]."""
        return self.model.mass_matrix(q) + np.diag(self.inertia_error_kg)

    def forward_dynamics(self, q, qd, f) -> np.ndarray:
        """``(M_N + diag(dM))^-1 (f - C_N qd - g_N)`` [m/s^2]."""
        if not self.inertia_error_kg.any():
            return self.model.forward_dynamics(q, qd, f)
        return np.linalg.solve(self.mass_matrix(q), finite_vector3(f, "slider force f") - self.model.bias(q, qd))
