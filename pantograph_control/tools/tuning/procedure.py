"""The tuning procedure for every registered controller (docs/tuning.md): :func:`tune` places the fastest
coupled mode at ``(s + p)(s + w)^2`` through effective masses, ``w = p * error_to_sliding_ratio``, with the
largest ``p`` that meets bounds (b) sampling, (c) force limit and (d) sensor noise."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from pantograph_control.core.controllers import CONTROLLERS, ControllerSettings, IPIDGains, choi_gains
from pantograph_control.core.dynamics import NominalModel
from pantograph_control.core.estimation import make_estimator
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.settings import MAX_PAYLOAD_KG
from pantograph_control.core.trajectories import TRAJECTORIES, make_trajectory
from pantograph_control.tools.tuning.loops import (
    bisect,
    coupled_loop,
    delay_margin_periods,
    gain_margin,
    noise_force_rms,
    spectral_radius,
)


@dataclass(frozen=True)
class TuningOptions:
    """Design choices of the procedure (docs/tuning.md explains each); ``position_noise=False``: the noise-free
    design (``sigma_f = 0``). ``p`` is rounded down to a multiple of ``round_pole_rad_s``, ``w`` to a tenth of
    it, ``m_eff`` to ``round_mass_kg`` (0: none)."""

    error_to_sliding_ratio: float = 1.0 / 6.0  # w / p [-]
    gamma: float = 0.05  # L2 gain [sqrt(m/(N s))]; 1/gamma^2 is part of Kd
    min_gain_margin: float = 2.0  # bound (b): factor on Kd before the discrete loop goes unstable
    noise_force_fraction: float = 0.10  # bound (d): RMS noise force <= this fraction of the limit
    peak_factor: float = 3.0  # bound (c): noise peaks counted as this many RMS
    max_payload_kg: float = MAX_PAYLOAD_KG  # payload of bound (c)'s force budget [kg]
    pose_step_s: float = 0.01  # sampling of the trajectories for poses and forces [s]
    integral_limit_N: float = 1500.0
    p_max_rad_s: float = 1000.0  # upper end of the search [rad/s]
    estimator_hint: str = "model"  # or "desired"
    observer_type: str = "kalman_disturbance"  # or "kalman"
    position_noise: bool = True
    loop_delay_periods: int = 1  # loop delay d of bounds (b)-(d) [control periods]
    round_pole_rad_s: float = 1.0
    round_mass_kg: float = 0.1


@dataclass(frozen=True)
class TuningReport:
    """Result of :func:`tune`: the gains, the bounds on ``p`` and which one is active."""

    settings: ControllerSettings  # gains of every registered controller (same IPID part)
    sliding_pole_rad_s: float  # design p [rad/s], rounded down from the active bound
    error_pole_rad_s: float  # design w [rad/s]
    effective_mass_kg: tuple  # m_eff given to choi_gains (rounded down) [kg]
    mass_shape_kg: tuple  # max M_ii [kg]
    mode_scale: float  # lam = max lambda_max(M^-1 diag(m)) [-]
    worst_pose_m: tuple  # pose of the fastest mode [m]
    bounds_rad_s: dict  # {'sampling': p_b, 'force': p_c, 'noise': p_d} [rad/s]
    active: str  # the smallest bound
    gain_margin: float  # achieved at the fastest mode (bound b)
    noise_force_rms_N: tuple  # RMS force from position noise at the design [N]
    feedforward_peak_N: tuple  # max |f_ff| with max_payload_kg [N]
    estimator_gain: tuple  # steady-state observer gain of the bounds
    # A check, not a bound: the largest spectral radius over the poses with max_payload_kg on the plant and none
    # in the observer's model (below 1: stable).
    payload_mismatch_radius: float = math.nan
    options: TuningOptions = field(default_factory=TuningOptions)

    def summary(self) -> str:
        """Human-readable report."""
        b, opt = self.bounds_rad_s, self.options
        g = next(iter(self.settings.sections.values()))  # the IPID part is the same for every controller
        design = (f"noise-free (exact positions, the plant's velocity: sigma_f = 0; bounds (c) and (d) do not "
                  f"limit p up to {opt.p_max_rad_s:g} rad/s)" if not opt.position_noise
                  else f"noisy positions through the {opt.observer_type} observer")
        lines = [
            f"mass shape max M_ii       {np.round(self.mass_shape_kg, 1)} kg, mode scale lam = {self.mode_scale:.4f}",
            f"effective masses m_eff    {np.round(self.effective_mass_kg, 2)} kg (fastest mode at p = "
            f"{np.round(self.worst_pose_m, 4)} m)",
            f"bound (b) sampling        p <= {b['sampling']:.2f} rad/s (gain margin >= {opt.min_gain_margin:g}"
            f" with a loop delay of {opt.loop_delay_periods} period(s))",
            f"bound (c) force limit     p <= {b['force']:.2f} rad/s (max|ff| {np.round(self.feedforward_peak_N, 0)} N"
            f" + {opt.peak_factor:g} sigma_f <= limit)",
            f"bound (d) sensor noise    p <= {b['noise']:.2f} rad/s (sigma_f <= {opt.noise_force_fraction:g} limit)",
            f"design                    {design}",
            f"active                    {self.active}: p = {self.sliding_pole_rad_s:.3f} rad/s, "
            f"w = {self.error_pole_rad_s:.3f} rad/s",
            f"gain margin achieved      {self.gain_margin:.3f}",
            f"payload unknown to model  spectral radius {self.payload_mismatch_radius:.4f} (max over the poses, "
            f"{opt.max_payload_kg:g} kg on the plant, none in the model; < 1: stable)",
            f"noise force RMS           {np.round(self.noise_force_rms_N, 1)} N",
            f"observer gain             {opt.observer_type} L = "
            f"{np.array2string(np.asarray(self.estimator_gain), precision=4)}",
            f"gains K {np.round(g.K, 1)} N s/m, Kp {g.Kp[0]:.4f} 1/s, Ki {g.Ki[0]:.4f} 1/s^2, gamma {g.gamma:g}",
        ]
        shared = set(IPIDGains.gain_names())
        for name, gains in self.settings.sections.items():
            extra = [k for k in gains.gain_names() if k not in shared]
            if extra:  # e.g. NRIC's internal loop
                lines.append(f"{name.upper()} " + ", ".join(f"{k} {np.round(getattr(gains, k), 4)}" for k in extra))
        return "\n".join(lines)


def _model(settings, payload_kg):
    """The nominal model of ``settings`` carrying ``payload_kg`` [kg]."""
    model = NominalModel.from_settings(settings)
    model.payload = payload_kg
    return model


def effective_masses(mass_matrices) -> tuple[np.ndarray, float, int]:
    """``(m_eff, lam, index of the worst matrix)``: ``m_eff = m / lam``, ``m = max M_ii``,
    ``lam = max lambda_max(M^-1 diag(m))``, so that ``Kd = c m_eff`` gives ``max lambda(M^-1 Kd) = c``."""
    Ms = np.asarray(mass_matrices, dtype=float)
    m = np.max(np.diagonal(Ms, axis1=1, axis2=2), axis=0)
    lams = [np.max(np.linalg.eigvals(np.linalg.solve(M, np.diag(m))).real) for M in Ms]
    i = int(np.argmax(lams))
    return m / lams[i], float(lams[i]), i


#: Every how many poses of step 1 the payload-mismatch check looks (every 0.25 s), besides the fastest mode's.
_MISMATCH_POSE_STRIDE = 25


class _Loop:
    """The loop of bounds (b)-(d) at the worst pose: gains from the poles, their margin and noise force."""

    def __init__(self, m_eff, M_worst, period_s, estimator_gain, opt: TuningOptions):
        self.m_eff, self.M, self.T, self.L, self.opt = tuple(m_eff), M_worst, period_s, estimator_gain, opt

    def gains(self, p, w=None):
        w = self.opt.error_to_sliding_ratio * p if w is None else w
        return choi_gains(self.m_eff, p, w, self.opt.gamma, integral_limit_N=self.opt.integral_limit_N)

    def margin(self, p, w=None):
        """Gain margin of the fastest mode, with the observer and with measured velocity."""
        g, opt = self.gains(p, w), self.opt
        mu = float(np.max(np.linalg.eigvals(np.linalg.solve(self.M, np.diag(g.Kd))).real))
        d = opt.loop_delay_periods
        return min(gain_margin(mu, g.Kp[0], g.Ki[0], self.T, self.L, opt.estimator_hint, delay_periods=d),
                   gain_margin(mu, g.Kp[0], g.Ki[0], self.T, None, "measured", delay_periods=d))

    def sigma_f(self, p, sigma, w=None):
        """RMS force per axis [N] from position noise of std ``sigma`` [m]."""
        g = self.gains(p, w)
        return noise_force_rms(*coupled_loop(self.M, g.Kd, g.Kp, g.Ki, self.T, self.L, self.opt.estimator_hint,
                                             delay_periods=self.opt.loop_delay_periods), sigma)

    def bounds(self, ff_peak, limit, sigma) -> dict:
        """``{'sampling': p_b, 'force': p_c, 'noise': p_d}`` [rad/s]: the largest ``p`` each bound allows."""
        opt, p_max = self.opt, self.opt.p_max_rad_s
        return {
            "sampling": bisect(lambda p: self.margin(p) >= opt.min_gain_margin, 1.0, p_max),
            "force": bisect(lambda p: bool(np.all(ff_peak + opt.peak_factor * self.sigma_f(p, sigma) <= limit)),
                            1.0, p_max),
            "noise": bisect(lambda p: bool(np.all(self.sigma_f(p, sigma) <= opt.noise_force_fraction * limit)),
                            1.0, p_max),
        }


def _rounded(value, step):
    """``value`` rounded down to a multiple of ``step`` (0: unchanged)."""
    return np.round(np.floor(np.asarray(value) / step + 1e-9) * step, 10) if step > 0.0 else np.asarray(value)


def tune(settings, options: TuningOptions | None = None, estimator_settings=None) -> TuningReport:
    """Run the procedure on ``settings`` (the caller's loaded settings); ``estimator_settings`` (default
    ``settings.estimator``, of type ``options.observer_type``) is the velocity estimator of bounds (b)-(d)."""
    opt = TuningOptions() if options is None else options
    if opt.observer_type not in ("kalman", "kalman_disturbance"):
        raise ValueError(f"observer_type must be 'kalman' or 'kalman_disturbance', got {opt.observer_type!r}")
    est = replace(settings.estimator if estimator_settings is None else estimator_settings, type=opt.observer_type)
    L = make_estimator(est, settings.rates.control_hz).gain
    sigma = math.sqrt(est.position_noise_variance_m2) if opt.position_noise else 0.0
    limit = np.broadcast_to(np.asarray(settings.actuators.force_limit_N, dtype=float), (3,))

    kin, loaded = PantographKinematics(settings.geometry), _model(settings, opt.max_payload_kg)
    poses, ff = [], []  # every trajectory's poses and feedforward forces with max_payload_kg
    for name in TRAJECTORIES:
        traj = make_trajectory(name, settings.trajectories, kin)
        q, qd, qdd = traj.sample_many(np.arange(0.0, traj.end_time_s + 1e-12, opt.pose_step_s))
        poses.append(q)
        ff.append(np.array([loaded.inverse_dynamics(q[k], qd[k], qdd[k]) for k in range(len(q))]))
    poses, ff_peak = np.concatenate(poses), np.abs(np.concatenate(ff)).max(axis=0)
    model = _model(settings, 0.0)
    Ms = np.array([model.mass_matrix(q) for q in poses])
    exact_m_eff, lam, worst = effective_masses(Ms)
    m_eff = _rounded(exact_m_eff, opt.round_mass_kg)
    loop = _Loop(m_eff, Ms[worst], 1.0 / settings.rates.control_hz, L, opt)
    bounds = loop.bounds(ff_peak, limit, sigma)
    active = min(bounds, key=bounds.get)
    p = float(_rounded(bounds[active], opt.round_pole_rad_s))  # the active bound, rounded down
    w = float(_rounded(opt.error_to_sliding_ratio * p, opt.round_pole_rad_s / 10.0))
    sections = {name: entry.settings_class.from_poles(tuple(m_eff), p, w, opt.gamma,
                                                   integral_limit_N=opt.integral_limit_N, key=f"controller.{name}")
                for name, entry in CONTROLLERS.items()}
    for gains in sections.values():
        gains.check_rate(settings.rates.control_hz)
    # TuningReport.payload_mismatch_radius: max_payload_kg on the plant, none in the observer's model
    g = sections[settings.controller.type]
    hint = opt.estimator_hint if opt.position_noise else "measured"
    mismatch = max(spectral_radius(coupled_loop(loaded.mass_matrix(poses[i]), g.Kd, g.Kp, g.Ki, loop.T, L, hint,
                                                M_model=Ms[i], delay_periods=opt.loop_delay_periods)[0])
                   for i in sorted(set(range(0, len(poses), _MISMATCH_POSE_STRIDE)) | {worst}))
    floats = lambda values: tuple(float(x) for x in values)  # noqa: E731
    return TuningReport(
        settings=ControllerSettings(settings.controller.type, **sections),
        sliding_pole_rad_s=p, error_pole_rad_s=w,
        effective_mass_kg=floats(m_eff),
        mass_shape_kg=floats(np.max(np.diagonal(Ms, axis1=1, axis2=2), axis=0)),
        mode_scale=lam, worst_pose_m=floats(poses[worst]), bounds_rad_s=bounds, active=active,
        gain_margin=loop.margin(p, w), noise_force_rms_N=floats(loop.sigma_f(p, sigma, w)),
        feedforward_peak_N=floats(ff_peak), estimator_gain=floats(L),
        payload_mismatch_radius=float(mismatch), options=opt,
    )


def report_delay_margin(report: TuningReport, period_s: float) -> int:
    """:func:`.loops.delay_margin_periods` of the fastest mode of ``report``'s gains, with the observer and without."""
    g = next(iter(report.settings.sections.values()))
    mu = report.sliding_pole_rad_s + 2.0 * report.error_pole_rad_s
    hint = report.options.estimator_hint
    return min(delay_margin_periods(mu, g.Kp[0], g.Ki[0], period_s, report.estimator_gain, hint),
               delay_margin_periods(mu, g.Kp[0], g.Ki[0], period_s, None, "measured"))
