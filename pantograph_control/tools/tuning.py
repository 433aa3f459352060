"""One documented tuning procedure for every registered controller (docs/tuning.md).

The controllers share the IPID term ``u = Kd (edot + Kp e + Ki int e)`` (``Kd = K + 1/gamma^2``)
and differ in a feed-forward that does not depend on the measured state, so they share one
perturbation loop: the coupled 3x3 nominal mass matrix, the force held over each period, the
velocity estimator and the discrete IPID law (:func:`coupled_loop`). :func:`tune` places the
fastest coupled mode of the whole region at ``(s + p)(s + w)^2`` through effective masses
(:func:`effective_masses`), takes ``w = p * error_to_sliding_ratio`` and the largest ``p`` that
meets three bounds: (b) sampling (gain margin of the discrete loop), (c) force limit (feed-forward
peak with the largest payload plus noise peaks) and (d) sensor noise (RMS force from position noise,
exact H2 norm). Each registered gains class then derives its gains from ``p, w``
(``IPIDGains.from_poles``; NRIC adds its internal loop at ``w``).

``python -m pantograph_control.tools.tuning`` prints the report, ``--write-yaml`` the
``controller:`` section it implies (the shipped defaults: the noisy design, bound (d) through the
disturbance observer), ``--noise-free`` the design for exact positions (bounds (c), (d) void) and
``--write-noise-free-overlay`` its ``config/noise_free.yaml``, ``--loop-delay-periods d`` the gains
for a loop delay of ``d`` periods, ``--delay-from`` a bench result takes ``d`` from the measured
latency and ``--write-overlay`` writes the whole ``config/realtime.yaml`` (docs/tuning.md, real time);
``--write-delay-schedule`` writes ``config/delay_schedule.yaml``, the designs for ``d = 1..8`` the
controller node switches between when it measures a longer loop delay (docs/reliability.md, "Overload").
"""


from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from pantograph_control.core.settings import MAX_PAYLOAD_KG
from pantograph_control.core.controllers import CONTROLLERS, ControllerSettings, IPIDGains, choi_gains

__all__ = [
    "HINT_MODES",
    "TuningOptions",
    "TuningReport",
    "mode_loop_matrix",
    "coupled_loop",
    "spectral_radius",
    "gain_margin",
    "noise_force_rms",
    "effective_masses",
    "tune",
    "controller_section_yaml",
    "overlay_parameters",
    "DESIGN_LATENCY_STATISTIC",
    "delay_periods_from_latency",
    "measured_latency_s",
    "delay_margin_periods",
    "report_delay_margin",
    "OVERLAYS",
    "overlay_path",
    "realtime_overlay_yaml",
    "NOISE_FREE_COMMAND",
    "noise_free_overlay_yaml",
    "DELAY_SCHEDULE_COMMAND",
    "delay_schedule_yaml",
    "main",
]

#: Estimator hint modes of the linear loop: ``'measured'`` (exact velocity, raw
#: position), ``'desired'`` (Kalman, prediction with an exogenous acceleration:
#: none in the perturbation loop), ``'model'`` (Kalman, prediction with the
#: nominal model's acceleration for the applied force).
HINT_MODES = ("measured", "desired", "model")


# ------------------------------------------------------------ linear loops
def coupled_loop(M, Kd, Kp, Ki, period_s, estimator_gain=None, hint="desired", M_model=None,
                 delay_periods=1):
    """Discrete perturbation loop of the three axes: ``x+ = A x + B n``, ``u = C x + D n``.

    State ``x_k = (q_k, v_k, qh_{k-1}, vh_{k-1}, I_{k-1})`` (3 each: plant position and
    velocity after the previous force, the estimator's previous output, the
    controller's integral of ``q_hat``); ``n_k`` is the position noise at sample ``k``.
    At each sample: the estimator corrects with ``z_k = q_k + n_k``, the
    controller outputs ``u_k = -Kd (vh_k + Kp qh_k + Ki I_k)`` with
    ``I_k = I_{k-1} + T (qh_k + qh_{k-1}) / 2``, and the plant ``M qdd = u_k``
    is integrated exactly over the period.

    Parameters
    ----------
    M : (3, 3) array
        Plant mass matrix [kg].
    Kd : 3 floats
        ``K + 1/gamma^2`` [N s/m].
    Kp, Ki : float or 3 floats
        [1/s], [1/s^2].
    period_s : float
        ``T`` [s].
    estimator_gain : (alpha, beta/T) or (L_q, L_qd, L_d, L_dd), optional
        Steady-state gain ``L`` of the velocity estimator: 2 entries [-, 1/s], the Kalman
        filter (``kalman``); 4 entries [-, 1/s, 1/s^2, 1/s^3], the disturbance observer
        (``kalman_disturbance``, :class:`~pantograph_control.core.estimation.DisturbanceObserver`),
        whose disturbance acceleration ``dh`` and its rate ``ddh`` are the last 6 states and
        enter its prediction. None: measured velocity (``hint='measured'``).
    hint : {'measured', 'desired', 'model'}
        See :data:`HINT_MODES`.
    M_model : (3, 3) array, optional
        The estimator's model mass matrix for ``hint='model'`` (default ``M``).
    delay_periods : int
        Loop delay ``d >= 1`` [control periods]: the force computed from sample ``k`` is
        applied over ``[t_{k+d-1}, t_{k+d}]``. ``d = 1`` is the lockstep loop (the force acts
        over the period that follows its sample: the zero-order hold only); each further
        period of transport/scheduling latency adds one. The extra ``d - 1`` forces in
        flight are states (3 each, newest first) after the 15 above. The observer
        (``hint='model'``) still predicts with the controller's own previous output, as
        :class:`~pantograph_control.core.control_step.TrackingStep` does: with ``d > 1`` that is
        not the force the plant received over the last period.

    Returns
    -------
    A (n, n), B (n, 3), C (3, n), D (3, 3) : ndarray
        ``n = 15 + 3 (d - 1)``, plus 6 with the disturbance observer.
    """
    if hint not in HINT_MODES:
        raise ValueError(f"hint must be one of {HINT_MODES}, got {hint!r}")
    T = float(period_s)
    M = np.asarray(M, dtype=float)
    Minv = np.linalg.inv(M)
    Mm_inv = Minv if M_model is None else np.linalg.inv(np.asarray(M_model, dtype=float))
    Kd = np.broadcast_to(np.asarray(Kd, dtype=float), (3,))
    Kp = np.broadcast_to(np.asarray(Kp, dtype=float), (3,))
    Ki = np.broadcast_to(np.asarray(Ki, dtype=float), (3,))
    if hint != "measured" and estimator_gain is None:
        raise ValueError("a Kalman hint mode needs estimator_gain")
    d = int(delay_periods)
    if d != delay_periods or d < 1:
        raise ValueError(f"delay_periods must be an integer >= 1, got {delay_periods!r}")
    gain = np.zeros(4) if estimator_gain is None else np.asarray(estimator_gain, dtype=float)
    if gain.shape not in ((2,), (4,)):
        raise ValueError(f"estimator_gain needs 2 entries (kalman) or 4 (kalman_disturbance), got {estimator_gain!r}")
    n_disturbance = 6 if gain.shape == (4,) and hint != "measured" else 0
    n_state = 15 + 3 * (d - 1) + n_disturbance
    n_delay_end = n_state - n_disturbance

    Kd, Kp, Ki = Kd[:, None], Kp[:, None], Ki[:, None]

    def step(x, n):
        """One sample of the loop for each column of ``x`` (states) and ``n`` (noise): the columns of A, B, C, D."""
        q, v, qh, vh, I = x[0:3], x[3:6], x[6:9], x[9:12], x[12:15]
        z = q + n
        disturbance = []
        if hint == "measured":
            qn, vn = z, v
        else:
            acc = Mm_inv @ (-Kd * (vh + Kp * qh + Ki * I)) if hint == "model" else 0.0
            qp = qh + T * vh + 0.5 * T * T * acc
            vp = vh + T * acc
            if n_disturbance:  # DisturbanceObserver: x- = F (q, qd, d, dd) + G a
                dh, ddh = x[n_delay_end:n_delay_end + 3], x[n_delay_end + 3:]
                qp = qp + 0.5 * T * T * dh + T**3 / 6.0 * ddh
                vp = vp + T * dh + 0.5 * T * T * ddh
            innovation = z - qp
            qn, vn = qp + gain[0] * innovation, vp + gain[1] * innovation
            if n_disturbance:
                disturbance = [dh + T * ddh + gain[2] * innovation, ddh + gain[3] * innovation]
        In = I + 0.5 * T * (qn + qh)
        u = -Kd * (vn + Kp * qn + Ki * In)
        if d == 1:
            acc = Minv @ u
            return np.concatenate([q + T * v + 0.5 * T * T * acc, v + T * acc, qn, vn, In, *disturbance]), u
        in_flight = x[15:n_delay_end]  # u_{k-1}, ..., u_{k-d+1}
        acc = Minv @ in_flight[-3:]  # the oldest force reaches the plant now
        return np.concatenate([q + T * v + 0.5 * T * T * acc, v + T * acc, qn, vn, In, u,
                               in_flight[:-3], *disturbance]), u

    A, C = step(np.eye(n_state), np.zeros((3, n_state)))
    B, D = step(np.zeros((n_state, 3)), np.eye(3))
    return A, B, C, D


def mode_loop_matrix(mu_rad_s, Kp, Ki, period_s, estimator_gain=None, hint="desired", delay_periods=1):
    """Discrete loop of one mode ``dqdd = -mu (vh + Kp qh + Ki I)``, 5x5 (``4 + d`` square with a delay ``d``).

    ``mu`` [rad/s] is an eigenvalue of ``M^-1 Kd`` (for one axis, ``Kd/m``);
    the continuous loop of the mode is ``s^3 + mu (s^2 + Kp s + Ki)``. State as in
    :func:`coupled_loop` for one axis. With a plant model in the estimator
    (``hint='model'``) the model is taken exact.
    """
    A, _, _, _ = coupled_loop(np.eye(3), (mu_rad_s,) * 3, Kp, Ki, period_s, estimator_gain, hint,
                              delay_periods=delay_periods)
    idx = list(range(0, A.shape[0], 3))
    return A[np.ix_(idx, idx)]


def spectral_radius(A) -> float:
    """``max |eig(A)|`` (``< 1``: the discrete loop is asymptotically stable)."""
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def gain_margin(mu_rad_s, Kp, Ki, period_s, estimator_gain=None, hint="desired", *, k_max=1e3, rtol=1e-6,
                delay_periods=1):
    """Largest factor ``k`` on ``Kd`` (i.e. on ``mu``) before the discrete mode loop goes unstable.

    Found by bisection on ``spectral_radius(mode_loop_matrix(k mu, ...)) = 1`` over
    ``0 < k <= k_max``, assuming a single stability boundary. Returns ``k_max`` if the loop is
    still stable there; a result below 1 means the loop is unstable as designed.
    """
    def stable(k):
        return spectral_radius(mode_loop_matrix(k * mu_rad_s, Kp, Ki, period_s, estimator_gain, hint,
                                                delay_periods)) < 1.0

    if stable(k_max):
        return float(k_max)
    lo, hi = 0.0, k_max
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return 0.5 * (lo + hi)


def noise_force_rms(A, B, C, D, noise_std_m) -> np.ndarray:
    """RMS force per axis [N] for white position noise of std ``noise_std_m`` on every axis.

    Exact steady-state H2 computation: ``P = sum_k A^k B B^T A^kT`` (doubling),
    ``cov(u) = sigma^2 (C P C^T + D D^T)``. Requires a stable ``A``.
    """
    if spectral_radius(A) >= 1.0:
        return np.full(C.shape[0], np.inf)
    P = B @ B.T
    Ak = A.copy()
    for _ in range(60):  # P_{2n} = P_n + A^n P_n A^nT
        P_new = P + Ak @ P @ Ak.T
        Ak = Ak @ Ak
        if np.max(np.abs(Ak)) < 1e-18:
            P = P_new
            break
        P = P_new
    cov = C @ P @ C.T + D @ D.T
    return noise_std_m * np.sqrt(np.diag(cov))


# -------------------------------------------------------------- procedure
@dataclass(frozen=True)
class TuningOptions:
    """Design choices of the procedure (docs/tuning.md).

    Parameters
    ----------
    error_to_sliding_ratio : float
        ``w / p`` [-] (Choi's separation of the error dynamics from the sliding variable).
    gamma : float
        L2 gain [sqrt(m/(N s))]; ``1/gamma^2`` is part of ``Kd``.
    min_gain_margin : float
        Bound (b): required factor on ``Kd`` before the discrete loop goes unstable.
    noise_force_fraction : float
        Bound (d): RMS noise force <= this fraction of the force limit.
    peak_factor : float
        Bound (c): noise peaks counted as ``peak_factor`` RMS.
    max_payload_kg : float
        Payload of the force budget of bound (c) [kg].
    pose_step_s : float
        Sampling of the trajectories for poses and forces [s].
    integral_limit_N : float
        Copied into the gains [N].
    p_max_rad_s : float
        Upper end of the search [rad/s].
    estimator_hint : {'desired', 'model'}
        How the Kalman filter in the loop predicts: with the exogenous desired
        acceleration, or with the nominal model's acceleration for the applied force
        (the model-based observer of the shipped loop; its lag then leaves the control loop).
    observer_type : {'kalman_disturbance', 'kalman'}
        The velocity estimator of the noisy case in bounds (b)-(d), built by ``make_estimator``
        from the ``estimator:`` settings: the disturbance observer the study's noise case runs
        (``tools/study/plan.OBSERVER_TYPE``), or the plain Kalman filter.
    position_noise : bool
        True: the noisy design (the position noise of ``estimator.position_noise_variance_m2``
        through the observer loop sets ``sigma_f``; ``config/noise.yaml``). False: the noise-free
        design (exact positions, the plant's velocity: the paper's Table 3 cases): ``sigma_f = 0``,
        so bound (c) is the feed-forward peak alone and bound (d) is void; ``config/pantograph.yaml``.
    loop_delay_periods : int
        Loop delay ``d`` of bounds (b)-(d) [control periods], see :func:`coupled_loop`:
        1 = lockstep / low latency (the shipped ``config/pantograph.yaml``); real time on a
        loaded machine adds the state-to-command latency (``config/realtime.yaml``).
    round_pole_rad_s, round_mass_kg : float
        The design ``p`` is the active bound rounded *down* to a multiple of
        ``round_pole_rad_s``, ``w = ratio p`` rounded down to a tenth of it, and
        ``m_eff`` rounded down to ``round_mass_kg`` (0: no rounding), so that the
        shipped numbers are short and every bound still holds.
    """

    error_to_sliding_ratio: float = 1.0 / 6.0
    gamma: float = 0.05
    min_gain_margin: float = 2.0
    noise_force_fraction: float = 0.10
    peak_factor: float = 3.0
    max_payload_kg: float = MAX_PAYLOAD_KG
    pose_step_s: float = 0.01
    integral_limit_N: float = 1500.0
    p_max_rad_s: float = 1000.0
    estimator_hint: str = "model"
    observer_type: str = "kalman_disturbance"
    position_noise: bool = True
    loop_delay_periods: int = 1
    round_pole_rad_s: float = 1.0
    round_mass_kg: float = 0.1


@dataclass(frozen=True)
class TuningReport:
    """Result of :func:`tune`: the gains, the bounds on ``p`` and which one is active.

    Attributes
    ----------
    settings : ControllerSettings
        Gains of the three controllers (same IPID part, NRIC ``wN = w``).
    sliding_pole_rad_s, error_pole_rad_s : float
        Design ``p`` and ``w`` [rad/s] (rounded down from the active bound).
    effective_mass_kg : 3-tuple
        ``m_eff`` [kg] given to ``choi_gains`` (rounded down).
    exact_effective_mass_kg : 3-tuple
        ``m / lam`` before rounding [kg].
    mass_shape_kg : 3-tuple
        ``max M_ii`` over the poses [kg].
    mode_scale : float
        ``lam = max lambda_max(M^-1 diag(m))`` [-].
    worst_pose_m : 3-tuple
        Pose of the fastest mode [m].
    bounds_rad_s : dict
        ``{'sampling': p_b, 'force': p_c, 'noise': p_d}`` [rad/s].
    active : str
        Name of the smallest bound.
    gain_margin : float
        Achieved gain margin of the fastest mode (bound b).
    noise_force_rms_N : 3-tuple
        RMS force per axis from position noise at the chosen ``p`` [N].
    feedforward_peak_N : 3-tuple
        ``max |f_ff|`` with ``max_payload_kg`` along the trajectories [N].
    estimator_gain : tuple
        Steady-state gain of the observer used for the bounds: ``(alpha, beta/T)`` of
        ``kalman``, ``(L_q, L_qd, L_d, L_dd)`` of ``kalman_disturbance``.
    payload_mismatch_radius : float
        A check, not a bound: the largest spectral radius of the loop at the design gains over
        the trajectories' poses (every 0.25 s, and the fastest mode's) with ``max_payload_kg`` on
        the plant and none in the observer's model (``coupled_loop(..., M_model=M_0kg)``; the measured-velocity loop for the
        noise-free design). Below 1: the unknown payload does not destabilise the loop, which
        the separation of bound (b) does not show (it assumes an exact model).
    """

    settings: ControllerSettings
    sliding_pole_rad_s: float
    error_pole_rad_s: float
    effective_mass_kg: tuple
    exact_effective_mass_kg: tuple
    mass_shape_kg: tuple
    mode_scale: float
    worst_pose_m: tuple
    bounds_rad_s: dict
    active: str
    gain_margin: float
    noise_force_rms_N: tuple
    feedforward_peak_N: tuple
    estimator_gain: tuple
    payload_mismatch_radius: float = math.nan
    options: TuningOptions = field(default_factory=TuningOptions)

    def summary(self) -> str:
        """Human-readable report."""
        b = self.bounds_rad_s
        g = next(iter(self.settings.sections.values()))  # the IPID part is the same for every controller
        lines = [
            f"mass shape max M_ii       {np.round(self.mass_shape_kg, 1)} kg, mode scale lam = {self.mode_scale:.4f}",
            f"effective masses m_eff    {np.round(self.effective_mass_kg, 2)} kg (fastest mode at p = {np.round(self.worst_pose_m, 4)} m)",
            f"bound (b) sampling        p <= {b['sampling']:.2f} rad/s (gain margin >= {self.options.min_gain_margin:g}"
            f" with a loop delay of {self.options.loop_delay_periods} period(s))",
            f"bound (c) force limit     p <= {b['force']:.2f} rad/s (max|ff| {np.round(self.feedforward_peak_N, 0)} N"
            f" + {self.options.peak_factor:g} sigma_f <= limit)",
            f"bound (d) sensor noise    p <= {b['noise']:.2f} rad/s (sigma_f <= {self.options.noise_force_fraction:g} limit)",
            f"design                    {self._design()}",
            f"active                    {self.active}: p = {self.sliding_pole_rad_s:.3f} rad/s, w = {self.error_pole_rad_s:.3f} rad/s",
            f"gain margin achieved      {self.gain_margin:.3f}",
            f"payload unknown to model  spectral radius {self.payload_mismatch_radius:.4f} (max over the poses, "
            f"{self.options.max_payload_kg:g} kg on the plant, none in the model; < 1: stable)",
            f"noise force RMS           {np.round(self.noise_force_rms_N, 1)} N",
            f"observer gain             {self.options.observer_type} L = {np.array2string(np.asarray(self.estimator_gain), precision=4)}",
            f"gains K {np.round(g.K, 1)} N s/m, Kp {g.Kp[0]:.4f} 1/s, Ki {g.Ki[0]:.4f} 1/s^2, gamma {g.gamma:g}",
        ]
        shared = set(IPIDGains.gain_names())
        for name, gains in self.settings.sections.items():
            extra = [k for k in gains.gain_names() if k not in shared]
            if extra:  # e.g. NRIC's internal loop
                lines.append(f"{name.upper()} " + ", ".join(f"{k} {np.round(getattr(gains, k), 4)}" for k in extra))
        return "\n".join(lines)

    def _design(self) -> str:
        """Which case the bounds were computed for (a bound at ``p_max_rad_s`` does not limit ``p``)."""
        if not self.options.position_noise:
            return (f"noise-free (exact positions, the plant's velocity: sigma_f = 0; bounds (c) and (d) "
                    f"do not limit p up to {self.options.p_max_rad_s:g} rad/s)")
        return f"noisy positions through the {self.options.observer_type} observer"


def _poses_and_forces(settings, step_s, payload_kg):
    from pantograph_control.core.dynamics import NominalPlant
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.trajectories import TRAJECTORIES, make_trajectory

    kin = PantographKinematics(settings.geometry)
    plant = NominalPlant.from_settings(settings)
    plant.payload = payload_kg
    poses, ff = [], []
    for name in TRAJECTORIES:
        traj = make_trajectory(name, settings.trajectories, kin)
        t = np.arange(0.0, traj.end_time_s + 1e-12, step_s)
        q, qd, qdd = traj.sample_many(t)
        poses.append(q)
        ff.append(np.array([plant.inverse_dynamics(q[k], qd[k], qdd[k]) for k in range(len(t))]))
    return np.concatenate(poses), np.abs(np.concatenate(ff)).max(axis=0)


def effective_masses(mass_matrices) -> tuple[np.ndarray, float, int]:
    """Step 2 of the procedure: ``(m_eff, lam, index of the worst matrix)``.

    ``m = max_i M_ii`` over the matrices, ``lam = max lambda_max(M^-1 diag(m))``,
    ``m_eff = m / lam``: with ``Kd = c m_eff``, ``max lambda(M^-1 Kd) = c`` exactly.
    """
    Ms = np.asarray(mass_matrices, dtype=float)
    m = np.max(np.diagonal(Ms, axis1=1, axis2=2), axis=0)
    lams = [np.max(np.linalg.eigvals(np.linalg.solve(M, np.diag(m))).real) for M in Ms]
    i = int(np.argmax(lams))
    return m / lams[i], float(lams[i]), i


#: Every how many poses of step 1 the payload-mismatch check looks (every 0.25 s of each trajectory), and the
#: fastest mode's pose.
_MISMATCH_POSE_STRIDE = 25


def _bisect(ok, lo, hi, rtol=1e-7):
    """Largest x in [lo, hi] with ok(x), assuming ok is monotone (True below, False above)."""
    if ok(hi):
        return hi
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def tune(settings=None, options: TuningOptions | None = None, estimator_settings=None) -> TuningReport:
    """Run the procedure of the module docstring on ``settings`` (default: the YAML).

    Parameters
    ----------
    settings : Settings, optional
        From :func:`pantograph_control.core.settings.load_settings` (masses, geometry,
        trajectories, rate, force limits, estimator).
    options : TuningOptions, optional
    estimator_settings : EstimatorSettings, optional
        The velocity estimator in the loop for bounds (b)-(d); default
        ``settings.estimator`` with ``type='kalman'`` (the noisy case is the one
        whose velocity is estimated; bound (b) also checks measured velocity).

    Returns
    -------
    TuningReport
    """
    from dataclasses import replace

    from pantograph_control.core.dynamics import NominalPlant
    from pantograph_control.core.estimation import make_estimator
    from pantograph_control.core.settings import load_settings

    settings = load_settings() if settings is None else settings
    opt = TuningOptions() if options is None else options
    if opt.observer_type not in ("kalman", "kalman_disturbance"):
        raise ValueError(f"observer_type must be 'kalman' or 'kalman_disturbance', got {opt.observer_type!r}")
    est = settings.estimator if estimator_settings is None else estimator_settings
    est = replace(est, type=opt.observer_type)
    T = 1.0 / settings.rates.control_hz
    L = make_estimator(est, settings.rates.control_hz).gain
    sigma = math.sqrt(est.position_noise_variance_m2) if opt.position_noise else 0.0
    limit = np.broadcast_to(np.asarray(settings.actuators.force_limit_N, dtype=float), (3,))

    poses, ff_peak = _poses_and_forces(settings, opt.pose_step_s, opt.max_payload_kg)
    plant = NominalPlant.from_settings(settings)
    plant.payload = 0.0
    Ms = np.array([plant.mass_matrix(q) for q in poses])
    m_eff, lam, worst = effective_masses(Ms)
    M_worst = Ms[worst]
    ratio = opt.error_to_sliding_ratio
    exact_m_eff = m_eff
    if opt.round_mass_kg > 0.0:
        m_eff = np.floor(m_eff / opt.round_mass_kg + 1e-9) * opt.round_mass_kg
        m_eff = np.round(m_eff, 10)

    def gains_for(p, w=None):
        w = ratio * p if w is None else w
        return choi_gains(tuple(m_eff), p, w, opt.gamma, integral_limit_N=opt.integral_limit_N)

    def margin(p, w=None):
        g = gains_for(p, w)
        mu = float(np.max(np.linalg.eigvals(np.linalg.solve(M_worst, np.diag(g.Kd))).real))
        d = opt.loop_delay_periods
        return min(
            gain_margin(mu, g.Kp[0], g.Ki[0], T, L, opt.estimator_hint, delay_periods=d),
            gain_margin(mu, g.Kp[0], g.Ki[0], T, None, "measured", delay_periods=d),
        )

    def sigma_f(p, w=None):
        g = gains_for(p, w)
        return noise_force_rms(*coupled_loop(M_worst, g.Kd, g.Kp, g.Ki, T, L, opt.estimator_hint,
                                             delay_periods=opt.loop_delay_periods), sigma)

    p_lo = 1.0
    p_b = _bisect(lambda p: margin(p) >= opt.min_gain_margin, p_lo, opt.p_max_rad_s)
    p_c = _bisect(lambda p: bool(np.all(ff_peak + opt.peak_factor * sigma_f(p) <= limit)), p_lo, opt.p_max_rad_s)
    p_d = _bisect(lambda p: bool(np.all(sigma_f(p) <= opt.noise_force_fraction * limit)), p_lo, opt.p_max_rad_s)
    bounds = {"sampling": p_b, "force": p_c, "noise": p_d}
    active = min(bounds, key=bounds.get)
    p = bounds[active]
    w = ratio * p
    if opt.round_pole_rad_s > 0.0:
        r = opt.round_pole_rad_s
        p = math.floor(p / r + 1e-9) * r
        w = math.floor(10.0 * ratio * p / r + 1e-9) * r / 10.0
    # Every registered controller's gains class derives its gains from the same poles.
    sections = {name: entry.gains_class.from_poles(tuple(m_eff), p, w, opt.gamma,
                                                   integral_limit_N=opt.integral_limit_N, key=f"controller.{name}")
                for name, entry in CONTROLLERS.items()}
    for gains in sections.values():
        gains.check_rate(settings.rates.control_hz)
    cs = ControllerSettings(settings.controller.type, **sections)
    loaded = NominalPlant.from_settings(settings)
    loaded.payload = opt.max_payload_kg
    g = sections[settings.controller.type]
    hint = opt.estimator_hint if opt.position_noise else "measured"
    checked = sorted(set(range(0, len(poses), _MISMATCH_POSE_STRIDE)) | {worst})
    mismatch = max(spectral_radius(coupled_loop(loaded.mass_matrix(poses[i]), g.Kd, g.Kp, g.Ki, T, L, hint,
                                                M_model=Ms[i], delay_periods=opt.loop_delay_periods)[0])
                   for i in checked)
    return TuningReport(
        settings=cs,
        sliding_pole_rad_s=p,
        error_pole_rad_s=w,
        effective_mass_kg=tuple(float(x) for x in m_eff),
        exact_effective_mass_kg=tuple(float(x) for x in exact_m_eff),
        mass_shape_kg=tuple(float(x) for x in np.max(np.diagonal(Ms, axis1=1, axis2=2), axis=0)),
        mode_scale=lam,
        worst_pose_m=tuple(float(x) for x in poses[worst]),
        bounds_rad_s=bounds,
        active=active,
        gain_margin=margin(p, w),
        noise_force_rms_N=tuple(float(x) for x in sigma_f(p, w)),
        feedforward_peak_N=tuple(float(x) for x in ff_peak),
        estimator_gain=tuple(float(x) for x in L),
        payload_mismatch_radius=float(mismatch),
        options=opt,
    )


def _fmt(x: float) -> str:
    text = repr(float(x))  # full precision: the YAML reproduces choi_gains() bit for bit
    return text if ("." in text or "e" in text) else text + ".0"


def controller_section_yaml(report: TuningReport, indent: int = 4) -> str:
    """The ``controller:`` section of config/pantograph.yaml for ``report`` (full float precision)."""
    pad = " " * indent
    cs = report.settings
    vec = lambda v: "[" + ", ".join(_fmt(x) for x in v) + "]"  # noqa: E731
    quoted = [f'"{name}"' for name in cs.sections]
    names = " or ".join(filter(None, (", ".join(quoted[:-1]), quoted[-1])))
    lines = [f"{pad}controller:", f'{pad}  type: "{cs.type}"            # active controller: {names}']
    for name, gains in cs.sections.items():
        lines.append(f"{pad}  {name}:")
        for key, value in gains.to_mapping().items():
            lines.append(f"{pad}    {key}: {vec(value) if isinstance(value, list) else _fmt(value)}")
    return "\n".join(lines)


def overlay_parameters(path) -> dict:
    """The parameters of a ROS parameter overlay (e.g. ``config/realtime.yaml``) as flat ``-p`` overrides.

    ``{dotted name: value}``; lists are written ``[a, b, c]`` (ROS parses ``-p name:=[...]`` as YAML).
    """
    from pantograph_control.core.settings import read_parameter_file

    flat: dict = {}

    def walk(prefix, node):
        for key, value in node.items():
            name = f"{prefix}.{key}" if prefix else str(key)
            if isinstance(value, dict):
                walk(name, value)
            elif isinstance(value, (list, tuple)):
                flat[name] = "[" + ", ".join(_fmt(x) if isinstance(x, float) else str(x) for x in value) + "]"
            else:
                flat[name] = _fmt(value) if isinstance(value, float) else value
    walk("", read_parameter_file(path))
    return flat


# ------------------------------------------------------- real time: the measured delay
#: Statistic of the bench's state-to-command latency the design delay is taken from: the
#: median (p50), the delay the loop runs with on most ticks. Gains designed for ``d`` keep a
#: gain margin of 2 at ``d`` and stay stable to a longer delay (:func:`delay_margin_periods`:
#: 4 periods for ``d = 2``), which covers the ticks above the median. The p99 is not a delay
#: the loop runs with but scheduler stalls (8-700 ms on the loaded 2-core machine), during which
#: states go unanswered and the brake holds; gains for it track worse on every tick and still
#: do not cover the stalls (docs/tuning.md, "Which d for real time").
DESIGN_LATENCY_STATISTIC = "median_ms"


def delay_periods_from_latency(latency_s: float, period_s: float) -> int:
    """Loop delay ``d`` [control periods] of a state-to-command latency [s]: ``max(1, ceil(latency / T))``.

    The real-time plant (pantograph_sim.plant_loop) steps ``[t_k, t_{k+1}]`` at its tick at
    ``t_{k+1}`` with the newest command that arrived by then, and stamps the state ``t_{k+1}``.
    A command answering the state stamped ``t_k`` that arrives ``latency`` after the stamp is
    therefore applied over ``[t_{k+d-1}, t_{k+d}]`` with ``d = ceil(latency / T)``: a latency
    below one period is the lockstep loop (``d = 1``, the zero-order hold only).
    """
    latency_s, period_s = float(latency_s), float(period_s)
    if not (math.isfinite(latency_s) and latency_s >= 0.0) or not period_s > 0.0:
        raise ValueError(f"expected a latency >= 0 s and a period > 0 s, got {latency_s!r} s, {period_s!r} s")
    return max(1, math.ceil(latency_s / period_s - 1e-9))


def measured_latency_s(bench_path, variant: str = "composed", statistic: str = DESIGN_LATENCY_STATISTIC) -> float:
    """State-to-command latency [s] of ``variant`` in a bench_realtime.py result (``bench/results/realtime.json``).

    Reads ``runs[variant].state_to_command_latency_here[statistic]`` (state stamp -> the command's
    arrival at a subscriber beside the plant, i.e. at the plant; ``median_ms``, ``p99_ms`` or ``max_ms``).
    """
    import json

    try:
        with open(bench_path, encoding="utf-8") as stream:
            runs = json.load(stream)["runs"]
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{bench_path}: expected a bench/bench_realtime.py result with 'runs' ({exc})") from exc
    if variant not in runs:
        raise ValueError(f"{bench_path} has no run {variant!r}; it has {sorted(runs)}")
    latency = runs[variant].get("state_to_command_latency_here", {})
    if statistic not in latency:
        raise ValueError(f"{bench_path}: run {variant!r} has no state_to_command_latency_here.{statistic} "
                         f"(has {sorted(latency)}; the run answered no state?)")
    return float(latency[statistic]) * 1e-3


def delay_margin_periods(mu_rad_s, Kp, Ki, period_s, estimator_gain=None, hint="desired", *, d_max: int = 200) -> int:
    """Largest constant loop delay ``d`` [control periods] at which the mode loop is still stable.

    ``spectral_radius(mode_loop_matrix(..., delay_periods=d)) < 1`` for ``d = 1 .. result``
    (0: unstable already in lockstep; ``d_max`` if stable up to it). For gains placed at
    ``(s + p)(s + w)^2`` the fastest mode is ``mu = p + 2 w`` (``Kd = m_eff (p + 2w)``).
    """
    for d in range(1, int(d_max) + 1):
        if spectral_radius(mode_loop_matrix(mu_rad_s, Kp, Ki, period_s, estimator_gain, hint, d)) >= 1.0:
            return d - 1
    return int(d_max)


def report_delay_margin(report: TuningReport, period_s: float) -> int:
    """:func:`delay_margin_periods` of the fastest mode of ``report``'s gains, with the observer and without."""
    g = next(iter(report.settings.sections.values()))
    mu = report.sliding_pole_rad_s + 2.0 * report.error_pole_rad_s
    return min(delay_margin_periods(mu, g.Kp[0], g.Ki[0], period_s, report.estimator_gain, report.options.estimator_hint),
               delay_margin_periods(mu, g.Kp[0], g.Ki[0], period_s, None, "measured"))


#: Real-time overlays by layout: ``--layout`` -> (the file, what it says of the loop's delay, a module it is for).
OVERLAYS = {
    "processes": ("config/realtime.yaml",
                  "three processes: a command acts from the first plant tick after it arrived over DDS",
                  "pantograph_control.nodes.controller_node"),
    "composed": ("config/realtime_composed.yaml",
                 "pantograph_composed: the loop closed in the process, each period integrated after the "
                 "controller answered its state (one period, as lockstep)", "pantograph_control.nodes.composed"),
}


def overlay_path(layout: str, control_hz: float | None = None) -> str:
    """The shipped overlay of ``layout`` at ``control_hz`` (None or 1000 Hz: :data:`OVERLAYS`; else ``_<rate>hz``)."""
    path = OVERLAYS[layout][0]
    if control_hz is None or control_hz == 1000.0:
        return path
    return path.replace(".yaml", f"_{control_hz:g}hz.yaml")


def realtime_overlay_yaml(report: TuningReport, source: str, layout: str = "processes",
                          control_hz: float | None = None) -> str:
    """The whole real-time overlay of ``layout`` (:data:`OVERLAYS`) for ``report`` (tuned with ``d``).

    ``source`` says where ``d`` came from (a comment line: the measurement and the command).
    ``control_hz``: the control rate ``report`` was tuned for, written into the overlay (None: the
    file's rate, 1 kHz, not written); the physics stays at 1 kHz, the cheapest converged rate.
    """
    _, delay, module = OVERLAYS[layout]
    path = overlay_path(layout, control_hz)
    d = report.options.loop_delay_periods
    if control_hz is None:
        rates = ["      # Real time: one physics step per 1 ms control period, the cheapest converged rate (errors within",
                 "      # 0.5 % of 2 kHz with the staggered correction; docs/real_plant.md). Lockstep keeps 2 kHz."]
    else:
        rates = [f"      control_hz: {control_hz!r}       # a lower rate for a machine that cannot hold 1 kHz "
                 "(pantograph_launch --check)",
                 f"      # Physics at 1 kHz, the cheapest converged rate ({1000.0 / control_hz:g} steps per control "
                 "period; docs/real_plant.md)."]
    section = controller_section_yaml(report).splitlines()
    section = [line for line in section if not line.lstrip().startswith("type:")]  # the type stays the user's
    write = f" --layout {layout} --write-overlay {path}"
    import textwrap

    return "\n".join([
        *textwrap.wrap(f"Real-time overlay for {delay}. It holds the gains of the tuning procedure for that "
                       "loop delay, and the controller's real-time options. Use after config/pantograph.yaml "
                       "(a second --params-file; later files win), e.g.", 104,
                       initial_indent="# ", subsequent_indent="# "),
        f"#   python -m {module} --ros-args --params-file config/pantograph.yaml \\",
        f"#       --params-file {path}",
        "# Generated, do not edit by hand (docs/tuning.md, \"Real time: a loop with delay\"), by",
        "#   " + (source.replace("  #", write + "  #", 1) if "  #" in source else source + write),
        "# The lockstep gains (loop delay 1) and the active controller type stay in config/pantograph.yaml.",
        "/**:",
        "  ros__parameters:",
        "    rates:",
        *rates,
        "      physics_hz: 1000.0",
        "    plant:",
        "      # Real time: the solver stops at a residual of 1e-7 (1e-9 in lockstep and the study): 16 % less",
        "      # physics per period, loop gap < 1e-6 m, errors within 0.1 % at 1 kHz (docs/real_plant.md).",
        "      solver_residual_threshold: 1.0e-7",
        "    realtime:",
        "      trigger: \"state\"           # answer each joint state at its arrival",
        f"      design_delay_periods: {d}   # the loop delay these gains were designed for [periods]",
        f"    monitor_decimation: 10       # desired/actual end effector and tracking error at {(control_hz or 1000.0) / 10:g} Hz",
        *(["    clock_spin_s: 0.00015        # the plant clock's hybrid sleep: one process, a core to spare"]
          if layout == "composed" else []),
        *section,
        "",
    ])


#: The command that writes ``config/noise_free.yaml`` (its header names it).
NOISE_FREE_COMMAND = "python -m pantograph_control.tools.tuning --noise-free --write-noise-free-overlay config/noise_free.yaml"


def noise_free_overlay_yaml(report: TuningReport) -> str:
    """The whole of ``config/noise_free.yaml``: the gains of the noise-free design (``position_noise=False``).

    Exact positions and the plant's velocity (the paper's Table 3 cases): no noise force, so bound (c) is
    the feed-forward peak alone, bound (d) is void and the sampling bound (b) sets ``p``. The study runs
    its noise-free rows with it; the noisy design stays in ``config/pantograph.yaml``.
    """
    if report.options.position_noise:
        raise ValueError("noise_free_overlay_yaml needs the noise-free design: tune(..., TuningOptions(position_noise=False))")
    b = report.bounds_rad_s
    section = [line for line in controller_section_yaml(report).splitlines()
               if not line.lstrip().startswith("type:")]  # the active controller stays the user's
    return "\n".join([
        "# Noise-free overlay: the gains of the tuning procedure for exact positions and the plant's velocity",
        "# (the paper's Table 3 cases; the study's noise-free rows). Use after config/pantograph.yaml (a second",
        "# --params-file; later files win). With position noise these gains saturate the actuators: the noisy",
        "# design (bound (d) through the disturbance observer) stays in config/pantograph.yaml.",
        f"# Bounds: (b) sampling p <= {b['sampling']:.1f} rad/s (active), (c) force and (d) noise void up to "
        f"{report.options.p_max_rad_s:g} rad/s;",
        f"# p = {report.sliding_pole_rad_s:g}, w = {report.error_pole_rad_s:g} rad/s. Generated, do not edit by hand "
        "(docs/tuning.md), by",
        "#   " + NOISE_FREE_COMMAND,
        "/**:",
        "  ros__parameters:",
        *section,
        "",
    ])


#: The command that writes ``config/delay_schedule.yaml`` (its header names it).
DELAY_SCHEDULE_COMMAND = "python -m pantograph_control.tools.tuning --write-delay-schedule config/delay_schedule.yaml"


def delay_schedule_yaml(reports: Sequence[TuningReport], control_hz: float) -> str:
    """The whole of ``config/delay_schedule.yaml``: one entry per design delay of ``reports``.

    Each entry holds the delay, the poles and the ``controller:`` gains of every controller (not
    the active type, the user's); the controller node builds a control stack per entry at start-up.
    Not a ROS parameter file: read by :func:`pantograph_control.core.gain_schedule.load_delay_schedule`.
    """
    lines = [
        "# Gain schedule over the loop delay: for each d, the gains of the tuning procedure designed for a",
        "# loop delay of d control periods (docs/tuning.md, \"Real time: a loop with delay\"), default",
        "# options (the design of config/pantograph.yaml at d = 1). In real time the controller node switches",
        "# bumplessly to the entry of the delay it measures (realtime.gain_schedule, docs/reliability.md,",
        "# \"Overload\"). Not a ROS parameter file. Generated, do not edit by hand, by",
        "#   " + DELAY_SCHEDULE_COMMAND,
        f"control_hz: {_fmt(control_hz)}  # the rate the delays count periods of",
        "schedule:",
    ]
    for report in reports:
        section = [line for line in controller_section_yaml(report, indent=4).splitlines()
                   if not line.lstrip().startswith("type:")]
        lines += [f"  - loop_delay_periods: {report.options.loop_delay_periods}",
                  f"    poles_rad_s: [{_fmt(report.sliding_pole_rad_s)}, {_fmt(report.error_pole_rad_s)}]"
                  f"  # (s + p)(s + w)^2, bound {report.active}", *section]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pantograph_control.tools.tuning [--config PATH] [--write-yaml] [--estimator-hint model]``."""
    from dataclasses import replace

    from pantograph_control.core.settings import load_settings

    parser = argparse.ArgumentParser(prog="python -m pantograph_control.tools.tuning", description=__doc__.split("\n")[0])
    parser.add_argument("--config", default=None, help="parameter YAML (default: config/pantograph.yaml)")
    parser.add_argument("--write-yaml", action="store_true", help="print the controller: section instead of the report")
    parser.add_argument(
        "--estimator-hint",
        default="model",
        choices=["desired", "model"],
        help="Kalman prediction in the loop: model-based observer (what control_step.TrackingStep "
        "feeds it: the force applied last) or the desired acceleration",
    )
    parser.add_argument("--noise-force-fraction", type=float, default=None, help="bound (d) fraction of the force limit")
    parser.add_argument("--observer", default="kalman_disturbance", choices=["kalman_disturbance", "kalman"],
                        help="velocity estimator of bounds (b)-(d) (default: the disturbance observer of the noise case)")
    parser.add_argument("--noise-free", action="store_true",
                        help="the design for exact positions and the plant's velocity: bounds (c), (d) without noise")
    parser.add_argument("--write-noise-free-overlay", default=None, metavar="PATH",
                        help="write config/noise_free.yaml (implies --noise-free)")
    parser.add_argument(
        "--loop-delay-periods", type=int, default=1,
        help="loop delay d [control periods] of bounds (b)-(d): 1 = lockstep/low latency (the shipped "
        "config/pantograph.yaml); real time: ceil(state-to-command latency / T) (config/realtime.yaml)",
    )
    _add_realtime_arguments(parser)
    parser.add_argument("--write-delay-schedule", default=None, metavar="PATH",
                        help="write the gain schedule over the loop delay (config/delay_schedule.yaml)")
    parser.add_argument("--schedule-delays", default="1-8", metavar="A-B",
                        help="design delays of --write-delay-schedule [periods] (default 1-8)")
    args = parser.parse_args(argv)
    settings = load_settings(args.config)
    if args.control_hz is not None:
        from pantograph_control.core.schema import ConfigError
        from pantograph_control.core.settings import Rates

        try:  # the physics rate must stay an integer multiple of the new control rate
            settings = replace(settings, rates=Rates(control_hz=args.control_hz, physics_hz=settings.rates.physics_hz))
        except ConfigError as exc:
            parser.error(f"--control-hz {args.control_hz:g}: {exc}")
    if args.write_delay_schedule is not None:
        low, _, high = args.schedule_delays.partition("-")
        try:
            delays = range(int(low), int(high or low) + 1)
        except ValueError:
            parser.error(f"--schedule-delays must be A-B (integers), got {args.schedule_delays!r}")
        if not delays or delays[0] < 1:
            parser.error(f"--schedule-delays must be 1 <= A <= B, got {args.schedule_delays!r}")
        reports = [tune(settings, TuningOptions(loop_delay_periods=d)) for d in delays]
        with open(args.write_delay_schedule, "w", encoding="utf-8") as stream:
            stream.write(delay_schedule_yaml(reports, settings.rates.control_hz))
        print(f"written {args.write_delay_schedule} (design delays {delays[0]}..{delays[-1]})")
        return 0
    delay, source = _loop_delay(args, parser, settings.rates.control_period_s)
    noise_free = args.noise_free or args.write_noise_free_overlay is not None
    options = TuningOptions(estimator_hint=args.estimator_hint, loop_delay_periods=delay,
                            observer_type=args.observer, position_noise=not noise_free)
    if args.noise_force_fraction is not None:
        options = replace(options, noise_force_fraction=args.noise_force_fraction)
    report = tune(settings, options)
    if args.write_noise_free_overlay is not None:
        with open(args.write_noise_free_overlay, "w", encoding="utf-8") as stream:
            stream.write(noise_free_overlay_yaml(report))
        print(f"written {args.write_noise_free_overlay} (noise-free design: p = {report.sliding_pole_rad_s:g} rad/s)")
        return 0
    if args.delay_from is not None:
        _warn_about_the_tail(args, report, settings.rates.control_period_s)
    if args.write_overlay is not None:
        with open(args.write_overlay, "w", encoding="utf-8") as stream:
            stream.write(realtime_overlay_yaml(report, source, args.layout, args.control_hz))
        print(f"written {args.write_overlay} (design delay {delay} period(s): {source})")
        return 0
    print(controller_section_yaml(report) if args.write_yaml else report.summary())
    if not args.write_yaml:
        print(f"delay margin              stable up to a loop delay of "
              f"{report_delay_margin(report, settings.rates.control_period_s)} period(s) ({source})")
    return 0


def _add_realtime_arguments(parser: argparse.ArgumentParser) -> None:
    """The command line's real-time options: the design delay from a bench result, the overlay."""
    parser.add_argument("--delay-from", default=None, metavar="REALTIME_JSON",
                        help="take the loop delay from a bench/bench_realtime.py result: "
                        "d = max(1, ceil(latency / T)) of the run --delay-variant's --delay-statistic")
    parser.add_argument("--delay-variant", default="composed", help="bench run to read (default: composed)")
    parser.add_argument("--delay-statistic", default=DESIGN_LATENCY_STATISTIC,
                        choices=["median_ms", "p99_ms", "max_ms"],
                        help=f"state-to-command latency statistic (default {DESIGN_LATENCY_STATISTIC}: "
                        "the delay of most ticks)")
    parser.add_argument("--write-overlay", default=None, metavar="PATH",
                        help="write the whole real-time overlay of --layout for the delay")
    parser.add_argument("--control-hz", type=float, default=None, metavar="HZ",
                        help="design for this control rate instead of --config's rates.control_hz; with "
                        "--write-overlay the overlay sets it (the lower-rate overlays of pantograph_launch --check)")
    parser.add_argument("--layout", default="processes", choices=sorted(OVERLAYS),
                        help="which deployment the overlay is for: " + "; ".join(
                            f"{name}: {entry[0]}" for name, entry in OVERLAYS.items()))


def _warn_about_the_tail(args, report: TuningReport, period_s: float) -> None:
    """Warn (stderr) when the run's p99 latency is a longer delay than the gains' delay margin.

    The median sets the design delay of a loop near its limit; on a loaded machine the tail (stalls
    shorter than ``command_timeout_s``, during which the plant holds the command) decides whether the
    loop stays in the workspace (docs/tuning.md, "Which d for real time").
    """
    try:
        tail = delay_periods_from_latency(measured_latency_s(args.delay_from, args.delay_variant, "p99_ms"), period_s)
    except ValueError:
        return
    margin = report_delay_margin(report, period_s)
    if tail > margin:
        print(f"warning: the p99 state-to-command latency of {args.delay_from} [{args.delay_variant}] is a loop "
              f"delay of {tail} periods, beyond these gains' delay margin of {margin}: under that load the loop "
              f"can leave the workspace; choose a larger --loop-delay-periods", file=sys.stderr)


def _loop_delay(args, parser, period_s: float) -> tuple[int, str]:
    """``(d, the command that reproduces it)``: ``--delay-from`` or ``--loop-delay-periods``, and a
    non-default ``--observer`` (the overlay's header must give every option its gains depend on)."""
    comment = ""
    if args.delay_from is None:
        if args.loop_delay_periods < 1:
            parser.error(f"--loop-delay-periods must be >= 1 (1 = lockstep), got {args.loop_delay_periods}")
        d, options = args.loop_delay_periods, f"--loop-delay-periods {args.loop_delay_periods}"
    else:
        try:
            latency = measured_latency_s(args.delay_from, args.delay_variant, args.delay_statistic)
        except ValueError as exc:
            parser.error(str(exc))
        d = delay_periods_from_latency(latency, period_s)
        options = (f"--delay-from {args.delay_from} --delay-variant {args.delay_variant} "
                   f"--delay-statistic {args.delay_statistic}")
        comment = f"  # state -> command {args.delay_statistic[:-3]} {latency * 1e3:.3f} ms"
    if args.observer != parser.get_default("observer"):
        options += f" --observer {args.observer}"
    if args.control_hz is not None:
        options += f" --control-hz {args.control_hz:g}"
    return d, f"python -m pantograph_control.tools.tuning {options}{comment}"


if __name__ == "__main__":
    sys.exit(main())
