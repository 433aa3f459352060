"""The linear perturbation loop of every controller (coupled 3x3 nominal mass matrix, force held over each
period, velocity estimator, discrete IPID law ``u = -Kd (vh + Kp qh + Ki I)``): stability, margins, noise force."""

from __future__ import annotations

import numpy as np

#: Estimator hints of the linear loop: exact velocity and raw position; Kalman predicting with no
#: acceleration (none in the perturbation loop); Kalman predicting with the model's acceleration of the force.
HINT_MODES = ("measured", "desired", "model")


def coupled_loop(M, Kd, Kp, Ki, period_s, estimator_gain=None, hint="desired", M_model=None,
                 delay_periods=1):
    """Discrete perturbation loop of the three axes: ``x+ = A x + B n``, ``u = C x + D n`` (``n``: position noise).

    State ``(q, v, qh_{k-1}, vh_{k-1}, I_{k-1})`` (3 each), the ``d - 1`` forces in flight (newest first), then
    the disturbance observer's ``dh, ddh``. Per sample the estimator corrects with ``q + n``, ``u = -Kd (vh + Kp
    qh + Ki I)`` (trapezoidal integral) and ``M qdd = u`` is integrated exactly; the force of sample ``k`` acts
    over ``[t_{k+d-1}, t_{k+d}]``. ``M`` [kg], ``Kd = K + 1/gamma^2`` [N s/m], ``Kp`` [1/s], ``Ki`` [1/s^2];
    ``estimator_gain``: the Kalman filter's ``(alpha, beta/T)`` or the disturbance observer's ``(L_q, L_qd, L_d,
    L_dd)`` (None: ``hint='measured'``); ``M_model``: the estimator's model of ``hint='model'`` (default ``M``).
    """
    if hint not in HINT_MODES:
        raise ValueError(f"hint must be one of {HINT_MODES}, got {hint!r}")
    if hint != "measured" and estimator_gain is None:
        raise ValueError("a Kalman hint mode needs estimator_gain")
    d = int(delay_periods)
    if d != delay_periods or d < 1:
        raise ValueError(f"delay_periods must be an integer >= 1, got {delay_periods!r}")
    gain = np.zeros(4) if estimator_gain is None else np.asarray(estimator_gain, dtype=float)
    if gain.shape not in ((2,), (4,)):
        raise ValueError(f"estimator_gain needs 2 entries (kalman) or 4 (kalman_disturbance), got {estimator_gain!r}")
    T = float(period_s)
    Minv = np.linalg.inv(np.asarray(M, dtype=float))
    Mm_inv = Minv if M_model is None else np.linalg.inv(np.asarray(M_model, dtype=float))
    Kd, Kp, Ki = (np.broadcast_to(np.asarray(k, dtype=float), (3,))[:, None] for k in (Kd, Kp, Ki))
    n_disturbance = 6 if gain.shape == (4,) and hint != "measured" else 0
    n_delay_end = 15 + 3 * (d - 1)
    n_state = n_delay_end + n_disturbance

    def step(x, n):
        """One sample for each column of ``x`` (states) and ``n`` (noise): the columns of A, B, C, D."""
        q, v, qh, vh, I = x[0:3], x[3:6], x[6:9], x[9:12], x[12:15]
        z = q + n
        disturbance = []
        if hint == "measured":
            qn, vn = z, v
        else:
            acc = Mm_inv @ (-Kd * (vh + Kp * qh + Ki * I)) if hint == "model" else 0.0
            qp, vp = qh + T * vh + 0.5 * T * T * acc, vh + T * acc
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
        in_flight = x[15:n_delay_end]  # u_{k-1}, ..., u_{k-d+1}
        acc = Minv @ (u if d == 1 else in_flight[-3:])  # the oldest force reaches the plant now
        queue = [] if d == 1 else [u, in_flight[:-3]]
        return np.concatenate([q + T * v + 0.5 * T * T * acc, v + T * acc, qn, vn, In, *queue, *disturbance]), u

    A, C = step(np.eye(n_state), np.zeros((3, n_state)))
    B, D = step(np.zeros((n_state, 3)), np.eye(3))
    return A, B, C, D


def mode_loop_matrix(mu_rad_s, Kp, Ki, period_s, estimator_gain=None, hint="desired", delay_periods=1):
    """Discrete loop of one mode ``dqdd = -mu (vh + Kp qh + Ki I)``, ``mu`` [rad/s] an eigenvalue of ``M^-1 Kd``
    (continuous: ``s^3 + mu (s^2 + Kp s + Ki)``; ``hint='model'``: an exact model)."""
    A, _, _, _ = coupled_loop(np.eye(3), (mu_rad_s,) * 3, Kp, Ki, period_s, estimator_gain, hint,
                              delay_periods=delay_periods)
    idx = list(range(0, A.shape[0], 3))
    return A[np.ix_(idx, idx)]


def spectral_radius(A) -> float:
    """``max |eig(A)|`` (``< 1``: the discrete loop is asymptotically stable)."""
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def _boundary(ok, lo, hi, rtol):
    """``(lo, hi)`` bracketing the boundary of ``ok`` (True below it, False above) to ``rtol``."""
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo, hi


def bisect(ok, lo, hi, rtol=1e-7):
    """Largest x in [lo, hi] with ok(x), for ok True below a boundary and False above."""
    return hi if ok(hi) else _boundary(ok, lo, hi, rtol)[0]


def gain_margin(mu_rad_s, Kp, Ki, period_s, estimator_gain=None, hint="desired", *, k_max=1e3, rtol=1e-6,
                delay_periods=1):
    """Largest factor ``k <= k_max`` on ``Kd`` before the mode loop goes unstable (bisection; one boundary
    assumed; below 1: unstable as designed)."""
    def stable(k):
        return spectral_radius(mode_loop_matrix(k * mu_rad_s, Kp, Ki, period_s, estimator_gain, hint,
                                                delay_periods)) < 1.0

    if stable(k_max):
        return float(k_max)
    return 0.5 * sum(_boundary(stable, 0.0, k_max, rtol))


def noise_force_rms(A, B, C, D, noise_std_m) -> np.ndarray:
    """RMS force per axis [N] for white position noise of std ``noise_std_m``: the exact H2 norm,
    ``P = sum_k A^k B B^T A^kT`` (doubling), ``cov(u) = sigma^2 (C P C^T + D D^T)``; inf if unstable."""
    if spectral_radius(A) >= 1.0:
        return np.full(C.shape[0], np.inf)
    P = B @ B.T
    Ak = A.copy()
    for _ in range(60):  # P_{2n} = P_n + A^n P_n A^nT
        P = P + Ak @ P @ Ak.T
        Ak = Ak @ Ak
        if np.max(np.abs(Ak)) < 1e-18:
            break
    cov = C @ P @ C.T + D @ D.T
    return noise_std_m * np.sqrt(np.diag(cov))


def delay_margin_periods(mu_rad_s, Kp, Ki, period_s, estimator_gain=None, hint="desired", *, d_max: int = 200) -> int:
    """Largest loop delay ``d <= d_max`` [control periods] with the mode loop stable (0: unstable in
    lockstep); for gains at ``(s + p)(s + w)^2`` the fastest mode is ``mu = p + 2 w``."""
    for d in range(1, int(d_max) + 1):
        if spectral_radius(mode_loop_matrix(mu_rad_s, Kp, Ki, period_s, estimator_gain, hint, d)) >= 1.0:
            return d - 1
    return int(d_max)
