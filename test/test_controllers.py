"""IPID, FFOPID and NRIC (pantograph_control/controllers) against closed-form answers."""

import dataclasses

import numpy as np
import pytest

from pantograph_control.core.settings import TABLE1_MASSES
from pantograph_control.core.controllers import (
    ControllerSettings,
    FFOPIDController,
    IPIDController,
    IPIDGains,
    NRICController,
    TrackingController,
    choi_gains,
    make_controller,
)
from pantograph_control.core.dynamics import NominalModel
from pantograph_control.core.trajectories import Setpoint

RATE = 1000.0
T = 1.0 / RATE
LIMIT = 1500.0
HOME = np.array([0.1487, 0.0031, 0.0])
MODEL = NominalModel(TABLE1_MASSES)
SETTINGS = ControllerSettings()


def rest(q=HOME):
    return Setpoint(q, np.zeros(3), np.zeros(3))


def sine(t, amp=(0.005, 0.004, 0.006), w=20.0):
    """Desired slider motion around the home pose, analytic derivatives."""
    a = np.asarray(amp)
    return Setpoint(HOME + a * np.sin(w * t), a * w * np.cos(w * t), -a * w * w * np.sin(w * t))


class DiagonalPlant:
    """Stand-in plant m qdd + g = f with constant diagonal mass and constant gravity force."""

    def __init__(self, m=(190.6, 125.1, 87.4), g=(-165.0, -199.0, 0.0)):
        self.m = np.asarray(m)
        self.g = np.asarray(g)

    def inverse_dynamics(self, q, qd, qdd, out=None):
        return self.m * np.asarray(qdd) + self.g

    def forward_dynamics(self, q, qd, f):
        return (np.asarray(f) - self.g) / self.m


def step_plant(plant, q, qd, f, period, substeps=4):
    """Advance the 'real' plant over one control period holding f (RK4)."""
    h = period / substeps
    for _ in range(substeps):
        k1q, k1v = qd, plant.forward_dynamics(q, qd, f)
        k2q, k2v = qd + 0.5 * h * k1v, plant.forward_dynamics(q + 0.5 * h * k1q, qd + 0.5 * h * k1v, f)
        k3q, k3v = qd + 0.5 * h * k2v, plant.forward_dynamics(q + 0.5 * h * k2q, qd + 0.5 * h * k2v, f)
        k4q, k4v = qd + h * k3v, plant.forward_dynamics(q + h * k3q, qd + h * k3v, f)
        q = q + h / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q)
        qd = qd + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return q, qd


def run_closed_loop(controller, plant, desired_fn, q0, qd0, n, rate=RATE, switch_at=None, new_controller=None):
    """Closed loop; optionally hand over to new_controller at sample switch_at."""
    q, qd = np.array(q0, float), np.array(qd0, float)
    controller.reset(q, qd)
    qs, fs = [], []
    f_prev = None
    for k in range(n):
        t = k / rate
        d = desired_fn(t)
        if switch_at is not None and k == switch_at:
            new_controller.handover(f_prev, t, q, qd, d)
            controller = new_controller
        f = controller.update(t, q, qd, d)
        qs.append(q.copy())
        fs.append(f)
        f_prev = f
        q, qd = step_plant(plant, q, qd, f, 1.0 / rate)
    return np.array(qs), np.array(fs)


def expm(A):
    """Matrix exponential by scaling and squaring of a Taylor series (no scipy)."""
    s = max(0, int(np.ceil(np.log2(max(np.linalg.norm(A, 1), 1e-16)))) + 1)
    X = A / 2**s
    E, term = np.eye(len(A)), np.eye(len(A))
    for k in range(1, 25):
        term = term @ X / k
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


# ------------------------------------------------------------ the IPID core
def test_first_two_samples_follow_the_trapezoidal_law():
    g = SETTINGS.ipid
    Kd = np.asarray(g.K) + 1.0 / g.gamma**2
    Kp, Ki = np.asarray(g.Kp), np.asarray(g.Ki)
    ctrl = IPIDController(g, RATE, LIMIT)
    ctrl.reset(HOME)
    e0, e1 = np.array([1e-4, -2e-4, 3e-4]), np.array([2e-4, -1e-4, 1e-4])
    v = np.array([1e-3, 2e-3, -1e-3])  # q velocity; edot = 0 - v
    u0 = ctrl.update(0.0, HOME - e0, v, rest())
    np.testing.assert_allclose(u0, Kd * (-v + Kp * e0 + Ki * T * e0), rtol=1e-12)
    u1 = ctrl.update(T, HOME - e1, v, rest())
    I1 = T * e0 + 0.5 * T * (e0 + e1)
    np.testing.assert_allclose(u1, Kd * (-v + Kp * e1 + Ki * I1), rtol=1e-12)
    np.testing.assert_allclose(ctrl._integral, I1, rtol=1e-12)


def test_trapezoidal_integral_of_a_ramp_is_exact():
    """int_0^t c s ds = c t^2 / 2 exactly for the trapezoidal rule (e_0 = 0)."""
    unclamped = dataclasses.replace(SETTINGS.ipid, integral_limit_N=1e12)  # the clamp is tested apart
    ctrl = IPIDController(unclamped, RATE, 1e9)
    c = np.array([1e-3, -2e-3, 5e-4])  # error rate [m/s]
    n = 300
    for k in range(n):
        ctrl.update(k * T, HOME - c * k * T, np.zeros(3), rest())
    np.testing.assert_allclose(ctrl._integral, c * ((n - 1) * T) ** 2 / 2, rtol=1e-10)


def test_ffopid_on_the_trajectory_outputs_the_nominal_inverse_dynamics():
    ctrl = FFOPIDController(SETTINGS.ffopid, MODEL, RATE, LIMIT)
    for k in range(5):
        d = sine(0.01 * k)
        u = ctrl.update(0.01 * k, d.q_m, d.qd_m_s, d)
        np.testing.assert_allclose(u, MODEL.inverse_dynamics(d.q_m, d.qd_m_s, d.qdd_m_s2), rtol=1e-12)


def test_saturation_clips_each_actuator_and_flags_it():
    ctrl = IPIDController(SETTINGS.ipid, RATE, (1500.0, 1000.0, 500.0))
    e = np.array([0.01, -0.01, 1e-6])  # Kd Kp e >> limits on x and y, tiny on z
    u = ctrl.update(0.0, HOME - e, np.zeros(3), rest())
    assert u[0] == 1500.0 and u[1] == -1000.0 and abs(u[2]) < 500.0
    np.testing.assert_array_equal(ctrl._saturated, [True, True, False])


def test_conditional_integration_stops_windup_while_saturated():
    ctrl = IPIDController(SETTINGS.ipid, RATE, LIMIT)
    e = np.array([0.01, 0.0, 0.0])  # saturates x
    for k in range(100):
        u = ctrl.update(k * T, HOME - e, np.zeros(3), rest())
    assert u[0] == LIMIT
    assert ctrl._integral[0] == 0.0 and ctrl._held[0]
    # Reverse the error: the output leaves saturation at once (no wound-up integral to unwind).
    u = ctrl.update(100 * T, HOME + 1e-4 * np.array([1.0, 0, 0]), np.zeros(3), rest())
    Kd = SETTINGS.ipid.Kd[0]
    assert u[0] == pytest.approx(Kd * SETTINGS.ipid.Kp[0] * -1e-4 + Kd * SETTINGS.ipid.Ki[0] * 0.5 * T * (0.01 - 1e-4))


def test_integral_is_clamped_as_a_force():
    gains = IPIDGains(**{**SETTINGS.ipid.to_mapping(), "integral_limit_N": 100.0})
    ctrl = IPIDController(gains, RATE, 1e9)
    e = np.array([1e-3, -1e-3, 0.0])
    for k in range(500):
        ctrl.update(k * T, HOME - e, np.zeros(3), rest())
    np.testing.assert_allclose(ctrl._KdKi * ctrl._integral, [100.0, -100.0, 0.0], rtol=1e-12)
    np.testing.assert_array_equal(ctrl._held, [True, True, False])
    off = IPIDController(IPIDGains(**{**SETTINGS.ipid.to_mapping(), "integral_limit_N": 0.0}), RATE, 1e9)
    off.update(0.0, HOME - e, np.zeros(3), rest())
    np.testing.assert_array_equal(off._integral, np.zeros(3))


def test_update_rejects_bad_measurements():
    ctrl = IPIDController(SETTINGS.ipid, RATE, LIMIT)
    with pytest.raises(ValueError, match="q must be 3 finite numbers"):
        ctrl.update(0.0, [np.nan, 0.0, 0.0], np.zeros(3), rest())



def test_a_controller_without_a_feedforward_is_refused_not_run_as_ipid():
    class Forgetful(TrackingController):
        needs_model = False

    with pytest.raises(NotImplementedError):
        Forgetful(SETTINGS.ipid, RATE, LIMIT).update(0.0, HOME, np.zeros(3), rest())
    assert IPIDController(SETTINGS.ipid, RATE, LIMIT)._feedforward(rest()) == (0.0, 0.0, 0.0)


# ------------------------------------------------------ linear closed loop
@pytest.mark.parametrize("name", ["ffopid", "nric"])
def test_small_error_response_matches_the_continuous_closed_loop(name):
    """With an exact model, e(t) of m edd = -Kd(edot + Kp e + Ki int e) (poles -150, -25, -25).

    NRIC's internal model is placed on the desired state so that it acts as FFOPID.
    """
    plant = DiagonalPlant()
    e0 = np.array([4e-4, -3e-4, 2e-4])
    g = SETTINGS.gains(name)
    n = 400
    deviations = []
    for rate in (1000.0, 4000.0):
        ctrl = make_controller(name, SETTINGS, plant, rate, LIMIT)
        steps = int(n * rate / 1000.0)
        q, qd = HOME - e0, np.zeros(3)
        ctrl.reset(q, qd)
        if name == "nric":
            ctrl.set_internal_state(HOME, np.zeros(3))
        err = []
        for k in range(steps):
            f = ctrl.update(k / rate, q, qd, rest())
            err.append(HOME - q)
            q, qd = step_plant(plant, q, qd, f, 1.0 / rate, substeps=1)
        err = np.array(err)
        dev = 0.0
        for i in range(3):
            Kd, Kp, Ki, m = g.Kd[i], g.Kp[i], g.Ki[i], plant.m[i]
            A = np.array([[0, 1, 0], [0, 0, 1], [-Kd * Ki / m, -Kd * Kp / m, -Kd / m]])
            x0 = np.array([0.0, e0[i], 0.0])
            expected = np.array([(expm(A * k / rate) @ x0)[1] for k in range(0, steps, int(rate / 1000.0))])
            dev = max(dev, np.max(np.abs(err[:: int(rate / 1000.0), i] - expected)) / abs(e0[i]))
        deviations.append(dev)
    assert deviations[0] < 0.05  # 1 kHz: within 5 % of the initial error
    assert deviations[1] < deviations[0] / 3.0  # and it is the O(T) sampling effect


# ------------------------------------------------------------- handover
@pytest.mark.parametrize("name", ["ipid", "ffopid", "nric"])
def test_handover_makes_the_next_output_equal_the_given_force(name):
    ctrl = make_controller(name, SETTINGS, MODEL, RATE, LIMIT)
    d = sine(0.1)
    q, qd = d.q_m + np.array([2e-4, -1e-4, 5e-5]), d.qd_m_s + 0.01
    force = np.array([-300.0, 250.0, 40.0])
    assert np.allclose(ctrl.handover(force, 0.1, q, qd, d), force)
    np.testing.assert_allclose(ctrl.update(0.1, q, qd, d), force, rtol=1e-9, atol=1e-9)


def test_handover_jump_to_the_next_sample_is_the_law_increment():
    """u_{k+1} - force = dff + Kd (d edot + (Kp + Ki T/2) d e), per axis, exactly."""
    ctrl = FFOPIDController(SETTINGS.ffopid, MODEL, RATE, LIMIT)
    g = SETTINGS.ffopid
    d0, d1 = sine(0.2), sine(0.2 + T)
    q0, qd0 = d0.q_m - 1e-4, d0.qd_m_s + 2e-3
    q1, qd1 = d1.q_m - 1.2e-4, d1.qd_m_s + 1e-3
    force = np.array([100.0, -200.0, 30.0])
    ctrl.handover(force, 0.2, q0, qd0, d0)
    u1 = ctrl.update(0.2 + T, q1, qd1, d1)
    dff = MODEL.inverse_dynamics(d1.q_m, d1.qd_m_s, d1.qdd_m_s2) - MODEL.inverse_dynamics(d0.q_m, d0.qd_m_s, d0.qdd_m_s2)
    de = (d1.q_m - q1) - (d0.q_m - q0)
    dedot = (d1.qd_m_s - qd1) - (d0.qd_m_s - qd0)
    expected = force + dff + g.Kd * (dedot + (np.asarray(g.Kp) + np.asarray(g.Ki) * T / 2) * de)
    np.testing.assert_allclose(u1, expected, rtol=1e-9)


def test_switching_controllers_mid_run_is_bumpless():
    """FFOPID -> NRIC at 0.3 s on a 4 kg-payload plant (model mismatch): no force jump."""
    real = NominalModel(TABLE1_MASSES, payload=4.0)
    n, k_switch = 450, 300
    d0 = sine(0.0)
    _, f_ref = run_closed_loop(make_controller("ffopid", SETTINGS, MODEL, RATE, LIMIT), real, sine, d0.q_m, d0.qd_m_s, n)
    _, f_sw = run_closed_loop(
        make_controller("ffopid", SETTINGS, MODEL, RATE, LIMIT), real, sine, d0.q_m, d0.qd_m_s, n,
        switch_at=k_switch, new_controller=make_controller("nric", SETTINGS, MODEL, RATE, LIMIT),
    )
    np.testing.assert_allclose(f_sw[k_switch], f_sw[k_switch - 1], atol=1e-6)  # the switch sample
    step_before = np.max(np.abs(np.diff(f_ref[k_switch - 100:k_switch], axis=0)))
    step_after = np.max(np.abs(np.diff(f_sw[k_switch:], axis=0)))
    assert step_after < 1.5 * step_before
    assert np.max(np.abs(f_sw)) < LIMIT


def test_bumpless_gain_change():
    ctrl = FFOPIDController(SETTINGS.ffopid, MODEL, RATE, LIMIT)
    d = sine(0.05)
    q, qd = d.q_m - 1e-4, d.qd_m_s
    u = ctrl.update(0.05, q, qd, d)
    ctrl.set_gains(choi_gains(sliding_pole_rad_s=100.0, error_pole_rad_s=15.0))
    d1 = sine(0.05 + T)
    ctrl.handover(u, 0.05 + T, q, qd, d1)
    np.testing.assert_allclose(ctrl.update(0.05 + T, q, qd, d1), u, atol=1e-9)


# ------------------------------------------------------ NRIC versus FFOPID
def _open_loop_outputs(rate, offset=np.zeros(3), matched=True, duration=0.3):
    """Feed NRIC and FFOPID the same measured motion (a perturbed trajectory)."""
    nric = NRICController(SETTINGS.nric, MODEL, rate, 1e9)
    ffopid = FFOPIDController(SETTINGS.nric, MODEL, rate, 1e9)  # same IPID gains
    d0 = sine(0.0)
    nric.reset(d0.q_m + offset, np.zeros(3))
    ffopid.reset(d0.q_m + offset)
    if matched:
        nric.set_internal_state(d0.q_m, d0.qd_m_s)
    un, uf, edn = [], [], []
    for k in range(int(duration * rate)):
        t = k / rate
        d = sine(t)
        wobble = 2e-4 * np.sin(7.0 * t + np.array([0.0, 1.0, 2.0]))
        q = d.q_m + wobble + offset * np.exp(-30.0 * t)
        qd = d.qd_m_s + 7.0 * 2e-4 * np.cos(7.0 * t + np.array([0.0, 1.0, 2.0])) - 30.0 * offset * np.exp(-30.0 * t)
        un.append(nric.update(t, q, qd, d))
        edn.append(d.q_m - nric._qN)  # e_DN of this sample (the model steps at the next)
        uf.append(ffopid.update(t, q, qd, d))
    return np.array(un), np.array(uf), np.array(edn)


def test_nric_equals_ffopid_when_its_model_starts_on_the_trajectory():
    un1, uf1, _ = _open_loop_outputs(1000.0)
    un4, uf4, _ = _open_loop_outputs(4000.0)
    d1 = np.max(np.abs(un1 - uf1))
    d4 = np.max(np.abs(un4 - uf4))
    assert d1 < 0.5  # N, against forces of hundreds of N
    assert d4 < d1 / 8.0  # second order in T: the ZOH-exact internal integrator


def test_nric_internal_error_decays_with_the_k1_k2_poles():
    """e_DN(t) = (e0 + (edot0 + w e0) t) exp(-w t) for k1 = 2w, k2 = w^2 (closed form)."""
    offset = np.array([1e-3, -8e-4, 5e-4])
    un, uf, edn = _open_loop_outputs(1000.0, offset=offset, matched=False)
    w = np.sqrt(SETTINGS.nric.k2[0])
    assert SETTINGS.nric.k1[0] == pytest.approx(2 * w)
    t = np.arange(len(edn)) * T
    e0, edot0 = -offset, sine(0.0).qd_m_s  # robot (and model) start at rest, off the trajectory
    expected = (e0 + np.outer(t, edot0 + w * e0)) * np.exp(-w * t)[:, None]
    # Continuous closed form, up to the O(w T) = 2.5 % effect of holding the feedback.
    np.testing.assert_allclose(edn, expected, atol=0.06 * np.max(np.abs(offset)))
    # Exact discrete closed form x_k = A^k x_0, A = F - G [k2 k1] (the trajectory's
    # jerk enters only at O(T^3) per step).
    k1, k2 = SETTINGS.nric.k1[0], SETTINGS.nric.k2[0]
    A = np.array([[1.0 - 0.5 * T * T * k2, T - 0.5 * T * T * k1], [-T * k2, 1.0 - T * k1]])
    for i in range(3):
        x = np.array([e0[i], edot0[i]])
        discrete = []
        for _ in range(len(edn)):
            discrete.append(x[0])
            x = A @ x
        np.testing.assert_allclose(edn[:, i], discrete, atol=2e-3 * np.max(np.abs(offset)))
    # The outputs differ at first, and the part not due to the integral of e_DN dies out.
    assert np.max(np.abs(un[:20] - uf[:20])) > 100.0


def test_nric_starts_gently_from_an_offset_and_both_converge():
    """Exact model, robot at rest 1 mm off the trajectory: NRIC follows its internal model."""
    offset = np.array([1e-3, 1e-3, -1e-3])
    # 80 % of sine()'s amplitude (0.08 m/s at the start): NRIC's first demand then stays under the limit
    # at the tuned gains (at 0.1 m/s it is 1.6 kN on x, and both controllers start saturated).
    traj = lambda t: sine(t, amp=(0.004, 0.0032, 0.0048))  # noqa: E731
    d0 = traj(0.0)
    n = 500
    qn, fn = run_closed_loop(make_controller("nric", SETTINGS, MODEL, RATE, LIMIT), MODEL, traj, d0.q_m + offset, np.zeros(3), n)
    qf, ff = run_closed_loop(make_controller("ffopid", SETTINGS, MODEL, RATE, LIMIT), MODEL, traj, d0.q_m + offset, np.zeros(3), n)
    q_des = np.array([traj(k * T).q_m for k in range(n)])
    f_des = np.array([MODEL.inverse_dynamics(*(lambda s: (s.q_m, s.qd_m_s, s.qdd_m_s2))(traj(k * T))) for k in range(n)])
    # NRIC: real plant = internal model, so e follows the k1, k2 closed form.
    w = np.sqrt(SETTINGS.nric.k2[0])
    t = np.arange(n) * T
    e0, edot0 = -offset, d0.qd_m_s
    expected = (e0 + np.outer(t, edot0 + w * e0)) * np.exp(-w * t)[:, None]
    np.testing.assert_allclose(q_des - qn, expected, atol=0.06 * np.max(np.abs(offset)))
    # Gentler start. The sine starts at full speed (0.08 m/s) and the robot at rest:
    # FFOPID asks Kd (edot + Kp e) at once; NRIC asks only the internal model's
    # M_N(q0) (k1 edot_DN + k2 e_DN), so its peak force is the smaller one and it never saturates.
    assert np.max(np.abs(ff[:50])) > np.max(np.abs(fn))
    assert np.max(np.abs(fn)) < LIMIT
    b0 = SETTINGS.nric.k1[0] * d0.qd_m_s + SETTINGS.nric.k2[0] * e0
    np.testing.assert_allclose(fn[0], MODEL.inverse_dynamics(d0.q_m + offset, np.zeros(3), d0.qdd_m_s2 + b0), rtol=1e-12)
    g = SETTINGS.ffopid
    ffopid_wants = f_des[0] + g.Kd * (d0.qd_m_s + np.asarray(g.Kp) * e0 + np.asarray(g.Ki) * T * e0)
    # (the margin depends on the gains: 0.73 of FFOPID's step with the tuned defaults)
    assert np.linalg.norm(fn[0] - f_des[0]) < 0.9 * np.linalg.norm(ffopid_wants - f_des[0])
    # Both converge onto the trajectory.
    assert np.max(np.abs(q_des[-50:] - qn[-50:])) < 0.02 * np.max(np.abs(offset))
    assert np.max(np.abs(q_des[-50:] - qf[-50:])) < 0.02 * np.max(np.abs(offset))


def test_nric_reset_puts_the_internal_model_on_the_measured_state():
    ctrl = NRICController(SETTINGS.nric, MODEL, RATE, LIMIT)
    q, qd = HOME + 1e-3, np.array([0.01, 0.0, -0.01])
    ctrl.reset(q, qd)
    d = rest()
    u = ctrl.update(0.0, q, qd, d)
    a = SETTINGS.nric.k1[0] * (0 - qd) + SETTINGS.nric.k2[0] * (HOME - q)
    np.testing.assert_allclose(u, MODEL.inverse_dynamics(q, qd, a), rtol=1e-12)
    np.testing.assert_array_equal(ctrl._qN, q)  # e_RN = 0; the step is taken at the next update
    ctrl.update(T, q, qd, d)  # desired at rest: qdd_D = 0 at both ends of the step
    np.testing.assert_allclose(ctrl._qN, q + T * qd + 0.5 * T * T * a, rtol=1e-12)
    np.testing.assert_allclose(ctrl._qdN, qd + T * a, rtol=1e-12)


def test_the_scalar_tick_refuses_what_the_array_check_refused():
    from pantograph_control.core.schema import finite_floats3

    assert finite_floats3(np.array([1.0, 2.0, 3.0]), "q") == (1.0, 2.0, 3.0)
    assert finite_floats3([1, 2, 3], "q") == (1.0, 2.0, 3.0) and isinstance(finite_floats3([1, 2, 3], "q")[0], float)
    for bad in ([1.0, 2.0], [1.0, 2.0, 3.0, 4.0], [1.0, np.nan, 3.0], [np.inf, 0.0, 0.0], np.zeros((3, 1)),
                "abc", None, [[1.0], [2.0], [3.0]]):
        with pytest.raises(ValueError, match="q must be 3 finite numbers"):
            finite_floats3(bad, "q")
