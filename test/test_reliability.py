"""Reliability: bad input, stale data and crashed nodes never move the robot wrongly (docs/reliability.md).

Every case runs the real nodes as separate processes over real DDS (``ros_harness``:
own ``ROS_DOMAIN_ID``, localhost only, every process stopped and checked gone) and
asserts what the robot did, from the plant's ``joint_states`` (slider positions,
velocities, applied effort: exactly zero while the holding brake is engaged, since the
drives are then off) and the nodes' ``/diagnostics``, not only what was logged.

* lockstep (deterministic): the plant refuses bad force commands and advances only on a
  valid answer; a flood of commands moves it one period per state; a diverging simulation
  is stopped, reported, and nothing more is published; invalid ``SetParameters`` calls
  are refused with a reason and change nothing (the forces stay bit-identical to the
  in-process run); a controller switch mid-motion is bumpless within a bound.
* real time (wall-clock watchdogs): with no commands the brake holds the sliders; stale
  or future commands are refused; when commands stop the brake engages within the
  watchdog time; a stalled plant stops the controller (no wind-up); SIGKILL of the
  controller or the trajectory node mid-motion and a restart: brake, then resume without
  a jump.

Timing assertions have margins for a loaded 2-core machine; the measured figures are
printed (``pytest -s``) and quoted in docs/reliability.md.
"""

from __future__ import annotations

import copy
import math
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from ros_harness import *  # noqa: F401,F403
from ros_harness import in_process_reference, spin_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]

PERIOD_NS = 1_000_000
#: The real-time rule tests run at the lowest rate the package ships gains for (config/realtime_250hz.yaml):
#: what they assert (the brake, stale and future stamps, the restarts without a jump) does not depend on the
#: rate, and 250 Hz holds on every machine of this kind, a 3.3x slower one or one beside four busy loops
#: included, where 1 kHz across three processes does not (the loop then reports itself degraded and the plant
#: holds braked: test_system.py asserts that). Figures at 1 kHz come from bench/bench_realtime.py.
RT_OVERLAY = "realtime_250hz.yaml"
RT_PERIOD_NS = 4_000_000
#: After a release or a restart the robot moves less than 2 mm over this many states (20 ms).
FIRST_STATES = 5
COMMAND_TIMEOUT_S = 0.05
DIAG = {"diagnostics_period_s": 0.1}
#: Documented bound (docs/reliability.md): a controller switch changes the force of its tick by at
#: most this much more than the old law would have [N] (measured: < 6 N on sine_20).
SWITCH_JUMP_BOUND_N = 20.0


# --------------------------------------------------------------------------- helpers
class Probe:
    """A test-side node: records joint states, commands, errors and diagnostics; can command the plant."""

    def __init__(self, context, clock_mode, record_commands=False, record_errors=False):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState

        from pantograph_control.nodes import conversions as cv
        from pantograph_control.nodes.qos import topic_qos

        self.cv = cv
        qos = topic_qos(clock_mode)
        self.node = node = rclpy.create_node("probe", namespace="pantograph", context=context)
        self.states = []  # (arrival system ns, stamp ns, q, qd, effort)
        self.commands = {}  # stamp -> effort (controller's commands)
        self.errors = []  # (stamp ns, E_des - E)
        self.diagnostics = {}  # name -> latest values (+ "_message", "_level")
        self.diag_log = []  # (arrival system ns, name, values)
        self.on_state = None  # callable(stamp_ns, q, qd) run at each state (to play the controller)
        deep_state = copy.copy(qos.joint_states)
        deep_state.depth = 5000
        self.sub_state = node.create_subscription(JointState, "joint_states", self._state, deep_state)
        if record_commands:
            deep = copy.copy(qos.force_command)
            deep.depth = 5000
            self.sub_cmd = node.create_subscription(
                JointState, "force_command",
                lambda m: self.commands.setdefault(cv.time_to_ns(m.header.stamp), np.array(m.effort)), deep)
        if record_errors:
            self.sub_err = node.create_subscription(
                Vector3Stamped, "tracking_error",
                lambda m: self.errors.append((cv.time_to_ns(m.header.stamp),
                                              np.array([m.vector.x, m.vector.y, m.vector.z]))), qos.monitor)
        self.pub_cmd = node.create_publisher(JointState, "force_command", qos.force_command)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._diag, qos.diagnostics)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(node)

    def _state(self, msg):
        stamp = self.cv.time_to_ns(msg.header.stamp)
        q, qd, f = np.array(msg.position), np.array(msg.velocity), np.array(msg.effort)
        self.states.append((time.time_ns(), stamp, q, qd, f))
        if self.on_state is not None:
            self.on_state(stamp, q, qd)

    def _diag(self, msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            values["_message"], values["_level"] = status.message, int.from_bytes(status.level, "little") \
                if isinstance(status.level, bytes) else int(status.level)
            self.diagnostics[status.name] = values
            self.diag_log.append((time.time_ns(), status.name, values))

    def diag(self, node):
        return self.diagnostics.get(f"pantograph/{node}", {})

    def spin_until(self, predicate, timeout_s):
        return spin_until(self.executor, predicate, timeout_s)

    def spin_for(self, seconds):
        spin_until(self.executor, lambda: False, seconds)

    def command(self, stamp_ns, effort, names=("slider_x", "slider_y", "slider_z")):
        from sensor_msgs.msg import JointState

        msg = JointState()
        msg.header.stamp = self.cv.ns_to_time(stamp_ns)
        msg.name = list(names)
        msg.effort = [float(v) for v in effort]
        self.pub_cmd.publish(msg)

    def last_stamp(self):
        return self.states[-1][1] if self.states else None

    def close(self):
        self.node.destroy_node()


@pytest.fixture
def quiet_collector():
    """No garbage-collector pass in this (test) process during the test: the observer must not compete with the loop.

    Late in a full suite this process holds millions of objects, and a full collection costs it a core for a
    noticeable time on a 2-core machine the node processes share. Start-up objects are frozen out, automatic
    collection is off for the test (its allocations are freed by reference counting), then both are restored.
    """
    import gc

    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()
        gc.unfreeze()


@pytest.fixture
def probe_factory(ros_context):
    probes = []

    def make(clock_mode, **kwargs):
        probe = Probe(ros_context, clock_mode, **kwargs)
        probes.append(probe)
        return probe

    yield make
    for probe in probes:
        if os.environ.get("PANTOGRAPH_RELIABILITY_DUMP"):  # debugging aid: what the probe saw
            import pickle

            with open(os.environ["PANTOGRAPH_RELIABILITY_DUMP"], "wb") as stream:
                pickle.dump({"states": probe.states, "commands": probe.commands, "errors": probe.errors,
                             "diag_log": probe.diag_log}, stream)
        probe.close()


def _gravity(q):
    """The real plant's holding force (the lumped model of its own links: exact, test_plant.py)."""
    from pantograph_control.core.settings import Geometry
    from pantograph_control.core.dynamics import NominalModel
    from pantograph_control.core.mechanism import MechanismSettings, lump_masses

    return NominalModel(lump_masses(MechanismSettings(), Geometry())).gravity(np.asarray(q, dtype=float))


def _wait_diag(probe, node, predicate, timeout_s):
    return probe.spin_until(lambda: predicate(probe.diag(node)), timeout_s)


def _clean_exit(node_processes, realtime=False):
    """Every node exited 0; in real time DEGRADED_EXIT_CODE too (a loop that said it was overloaded)."""
    from pantograph_control.core.loop_health import DEGRADED_EXIT_CODE

    codes = node_processes.stop()
    for name, code in codes.items():
        if code:
            print(f"----- {name} exited {code}:\n{node_processes.output(name)}")
    allowed = (0, DEGRADED_EXIT_CODE) if realtime else (0,)
    assert all(code in allowed for code in codes.values()), codes
    assert not node_processes.leftovers()


# ------------------------------------------------------------------- in-process loop
def test_control_loop_comes_to_rest_smoothly_when_its_setpoints_run_out_mid_motion():
    """No ROS: a trajectory node that dies mid-motion leaves the loop at the end of its last window, moving.
    The held setpoint is reached along a blend from the last one: the setpoint's velocity is continuous (no
    step to zero, which would be a force spike of the damping gain times the speed), and it comes to rest."""
    from pantograph_control.core.control_loop import ControlLoop, build_controller_config
    from pantograph_control.core.settings import Settings
    from pantograph_control.core.setpoints import SetpointWindow
    from pantograph_control.nodes.parameters import load_defaults

    loop = ControlLoop(build_controller_config(Settings.from_document(load_defaults())), hold_when_uncovered=True)
    q0, v = np.array([0.1487, 0.0031, 0.0]), np.array([0.0, 0.05, 0.0])  # 0.05 m/s: sine_2's speed
    n = 200
    t = np.arange(n) * PERIOD_NS
    loop.add_window(SetpointWindow(t, q0 + np.outer(t * 1e-9, v), np.tile(v, (n, 1)), np.zeros((n, 3))))
    desired = []
    for k in range(n + 600):
        q = q0 + v * min(k, n - 1) * 1e-3
        out = loop.step(k * PERIOD_NS, q, v)
        desired.append((out.holding, out.desired.qd_m_s[1], out.desired.q_m[1]))
    held = [k for k, (holding, _, _) in enumerate(desired) if holding]
    assert held and held[0] == n
    speeds = np.array([d[1] for d in desired])
    assert np.abs(np.diff(speeds)).max() < 0.05 * 0.05, np.abs(np.diff(speeds)).max()  # no step of the speed
    assert abs(speeds[-1]) < 1e-9  # at rest at the end of the blend
    overshoot = max(d[2] for d in desired) - desired[n - 1][2]
    assert 0.0 <= overshoot < 2e-3, overshoot  # stops within 2 mm past the last setpoint


def test_control_loop_refuses_setpoints_outside_the_workspace_and_rejoins_without_a_jump():
    """No ROS: the loop's guards, fed windows a faulty trajectory node could send."""
    from pantograph_control.core.control_loop import ControlLoop, build_controller_config
    from pantograph_control.core.settings import Settings
    from pantograph_control.core.setpoints import REJOIN_TIME_S, SetpointRefused
    from pantograph_control.nodes.parameters import load_defaults
    from pantograph_control.core.setpoints import SetpointWindow

    document = load_defaults()
    loop = ControlLoop(build_controller_config(Settings.from_document(document)), hold_when_uncovered=True)
    q0 = np.array([0.1487, 0.0031, 0.0])
    n = 600
    times = np.arange(n) * PERIOD_NS
    still = SetpointWindow(times, np.tile(q0, (n, 1)), np.zeros((n, 3)), np.zeros((n, 3)))
    # Past the stretched singularity (|AB| > 0.95 * 2a): the whole window is refused, with the reason.
    bad = np.tile(q0, (n, 1))
    bad[300] = [0.195, 0.0031, 0.0]
    with pytest.raises(SetpointRefused, match="stretched-singularity"):
        loop.add_window(SetpointWindow(times, bad, np.zeros((n, 3)), np.zeros((n, 3))))
    assert len(loop.setpoints) == 0 and loop.refused_windows == 1
    loop.add_window(still)
    # Cold start 5 mm away from the setpoint (a restarted controller): the setpoint starts at the
    # robot and blends onto the trajectory; the first force is the holding force, no jump.
    q = q0 + np.array([0.005, -0.005, 0.002])
    out = loop.step(0, q, np.zeros(3))
    assert loop.rejoin.count == 1
    np.testing.assert_allclose(out.desired.q_m, q, rtol=0, atol=1e-12)
    gravity = loop.config.stack.model.gravity(q)
    assert np.abs(out.force_N - gravity).max() < 1.0, (out.force_N, gravity)
    desired = [loop.step(k * PERIOD_NS, q, np.zeros(3)).desired.q_m for k in range(1, n)]
    steps = np.abs(np.diff(np.array(desired), axis=0)).max()
    assert steps < 0.005 / (REJOIN_TIME_S * 1000) * 2.0  # smooth: at most ~2x the mean step
    np.testing.assert_array_equal(desired[int(REJOIN_TIME_S * 1000) + 1], q0)  # onto the trajectory
    # A restarted trajectory whose window does not continue the old one: rejoin from the last setpoint.
    jumped = SetpointWindow(times[n - 100:] + 100 * PERIOD_NS, np.tile(q0 + 0.01, (100, 1)),
                            np.zeros((100, 3)), np.zeros((100, 3)))
    loop.add_window(jumped)
    first = loop.step((n + 1) * PERIOD_NS, q0, np.zeros(3))
    assert loop.rejoin.count == 2 and np.abs(first.desired.q_m - q0).max() < 1e-6


# -------------------------------------------------------------- plant: bad commands
def test_lockstep_plant_refuses_bad_commands_and_stops_a_diverging_simulation(node_processes, probe_factory,
                                                                             config_file):
    probe = probe_factory("lockstep")
    node_processes.start("plant", config_file, {"clock_mode": "lockstep", "trajectory.name": "sine_20",
                                                "lockstep_resend_s": 0.1} | DIAG)
    assert probe.spin_until(lambda: probe.states and probe.diag("plant_node"), 30.0), node_processes.output("plant")
    q0 = probe.states[0][2]
    hold = _gravity(q0)

    def advance(force):
        stamp = probe.last_stamp()
        probe.command(stamp, force)
        assert probe.spin_until(lambda: probe.last_stamp() > stamp, 10.0), node_processes.output("plant")
        return probe.states[-1]

    stamp = probe.last_stamp()
    cases = [
        ("NaN", dict(effort=[math.nan, 0.0, 0.0]), "refused_nonfinite", "finite"),
        ("infinite", dict(effort=[0.0, math.inf, 0.0]), "refused_nonfinite", "finite"),
        ("wrong length", dict(effort=[1.0, 2.0]), "refused_size", "3 entries"),
        ("unknown names", dict(effort=hold, names=("x", "y", "z")), "refused_names", "names"),
        ("reordered names", dict(effort=hold, names=("slider_y", "slider_x", "slider_z")), "refused_names", "names"),
        ("future stamp", dict(effort=hold, stamp=stamp + 5 * PERIOD_NS), "refused_future", "ahead"),
    ]
    for label, case, counter, reason in cases:
        before = int(probe.diag("plant_node").get(counter, "0"))
        probe.command(case.get("stamp", stamp), case["effort"], case.get("names", ("slider_x", "slider_y", "slider_z")))
        assert _wait_diag(probe, "plant_node", lambda d: int(d.get(counter, "0")) > before, 10.0), (label, probe.diag("plant_node"))
        assert reason in probe.diag("plant_node")["last_refusal"], (label, probe.diag("plant_node")["last_refusal"])
        assert reason in probe.diag("plant_node")[f"reason_{counter}"], label
        # The robot did not move: no state beyond the current one (re-sends repeat it unchanged).
        assert probe.last_stamp() == stamp, label
        np.testing.assert_array_equal(probe.states[-1][2], q0)
    # A valid answer advances exactly one period, applying exactly the force sent.
    state = advance(hold)
    assert state[1] == stamp + PERIOD_NS
    np.testing.assert_array_equal(state[4], hold)
    # Stamps from the past: a repeat of an answered state is ignored (does not step again).
    repeats = int(probe.diag("plant_node").get("ignored_repeats", "0"))
    probe.command(stamp, hold * 2.0)
    assert _wait_diag(probe, "plant_node", lambda d: int(d.get("ignored_repeats", "0")) > repeats, 10.0)
    assert probe.last_stamp() == stamp + PERIOD_NS
    # A flood at 10x the rate (10 commands per state, the valid one among garbage): one period per
    # state, with exactly the valid force.
    rng = np.random.default_rng(3)
    sent = {}
    for _ in range(20):
        s = probe.last_stamp()
        valid = hold + rng.normal(0.0, 5.0, 3)
        flood = [(s, [math.nan, 1.0, 1.0]), (s + PERIOD_NS, hold), (s, [1.0]), (s - PERIOD_NS, hold * 3)]
        flood += [(s, valid)] + [(s, hold * 5.0)] * 5  # after the valid one: repeats of an answered state
        for st, f in flood:
            probe.command(st, f)
        sent[s + PERIOD_NS] = valid
        assert probe.spin_until(lambda: probe.last_stamp() > s, 10.0)
    probe.spin_for(0.3)
    by_stamp = {st[1]: st for st in probe.states}
    for s, valid in sent.items():
        np.testing.assert_array_equal(by_stamp[s][4], valid)
    assert probe.last_stamp() == stamp + 21 * PERIOD_NS, "the flood must not step the plant more than once per state"
    # Divergence: an absurd force (far beyond the controller's saturation) sent straight to the plant.
    absurd = 0
    for _ in range(20):
        if probe.diag("plant_node").get("_message", "").startswith("stopped"):
            break
        s = probe.last_stamp()
        probe.command(s, [1.0e7, 0.0, 0.0])
        absurd += 1
        probe.spin_until(lambda: probe.last_stamp() > s or probe.diag("plant_node").get("_message", "").startswith("stopped"), 5.0)
    assert _wait_diag(probe, "plant_node", lambda d: d.get("_message", "").startswith("stopped"), 10.0), probe.diag("plant_node")
    diag = probe.diag("plant_node")
    assert diag["_level"] == 2 and "diverged" in diag["_message"], diag
    stopped_at = probe.last_stamp()
    probe.command(stopped_at, hold)  # a valid command no longer moves it
    probe.spin_for(0.5)
    assert probe.last_stamp() == stopped_at
    from pantograph_control.core.settings import Geometry
    from pantograph_control.core.kinematics import PantographKinematics

    kinematics = PantographKinematics(Geometry())
    for _, s, q, qd, f in probe.states:  # nothing published was garbage
        assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(f))
        assert kinematics.in_workspace(q), (s, q)
    print(f"lockstep plant: refused {[c[0] for c in cases]}; flood of 10 commands/state for 20 states -> 20 steps; "
          f"1e7 N sent directly ({absurd} commands sent): {diag['_message'][:120]}")
    _clean_exit(node_processes)


def _realtime_overlay(repo_root):
    """The parameters of config/RT_OVERLAY (rates and the gains designed for them), flat."""
    from pantograph_control.tools.tuning import overlay_parameters

    return overlay_parameters(repo_root / "config" / RT_OVERLAY)


def _rates(overlay):
    """The ``rates.*`` keys of ``overlay``: every node of a run must step at the same rate."""
    return {key: value for key, value in overlay.items() if key.startswith("rates.")}


def test_realtime_plant_brakes_without_commands_and_refuses_stale_or_future_ones(node_processes, probe_factory,
                                                                                config_file, repo_root):
    probe = probe_factory("realtime")
    node_processes.start("plant", config_file, {"clock_mode": "realtime", "trajectory.name": "sine_2",
                                                "command_timeout_s": COMMAND_TIMEOUT_S}
                         | _rates(_realtime_overlay(repo_root)) | DIAG)
    assert probe.spin_until(lambda: len(probe.states) > 50 and probe.diag("plant_node"), 30.0), node_processes.output("plant")
    # 1. No command since start-up: the brake holds the sliders (zero force would let y move).
    probe.spin_for(0.5)
    q0 = probe.states[0][2]
    held = np.array([st[2] for st in probe.states])
    assert probe.diag("plant_node")["braking"] == "True"
    assert np.abs(held - q0).max() < 1e-6, np.abs(held - q0).max()
    assert all(np.array_equal(st[4], np.zeros(3)) for st in probe.states)  # drives off
    # 2. The test plays the controller (gravity + a soft PD, answering every state): released.
    command_log = []  # (system ns, stamp)
    state = {"on": True, "f": _gravity(q0)}

    def answer(stamp, q, qd):
        if state["on"]:
            f = _gravity(q) + 2.0e4 * (q0 - q) - 1.0e3 * qd
            probe.command(stamp, f)
            command_log.append((time.time_ns(), stamp))

    probe.on_state = answer
    assert _wait_diag(probe, "plant_node", lambda d: d.get("braking") == "False", 10.0), probe.diag("plant_node")
    # 3. Stale and future stamps are refused, in real time too; the robot keeps being held.
    for counter, stamp_of, reason in [
        ("refused_stale", lambda s: s - 200_000_000, "ms old"),  # 0.2 s old
        ("refused_future", lambda s: s + 1_000_000_000, "ahead"),  # 1 s ahead
    ]:
        # (force_command is depth 1 in real time: a bad command may be overwritten by the next valid
        # answer before the plant reads it, so send until one was counted.)
        before = int(probe.diag("plant_node").get(counter, "0"))
        for _ in range(100):
            probe.command(stamp_of(probe.last_stamp()), [1000.0, -1000.0, 1000.0])
            if _wait_diag(probe, "plant_node", lambda d: int(d.get(counter, "0")) > before, 0.05):
                break
        assert int(probe.diag("plant_node").get(counter, "0")) > before, probe.diag("plant_node")
        assert reason in probe.diag("plant_node")[f"reason_{counter}"], probe.diag("plant_node")
    # 4. A flood: 10 commands per state the plant cannot trust (non-finite, too long, stamped for a
    #    state not published yet), around the valid answers.
    def flood(stamp, q, qd):
        for _ in range(3):
            probe.command(stamp, [math.nan] * 3)
            probe.command(stamp, [1e4] * 4)
            probe.command(stamp + 1_000_000_000, [1e4] * 3)  # 1 s ahead: never a published state
        answer(stamp, q, qd)
        probe.command(stamp, [math.inf] * 3)

    probe.on_state = flood
    probe.spin_for(1.0)
    probe.on_state = answer
    probe.spin_for(0.3)
    recent = [st for st in probe.states if st[0] > command_log[0][0]]
    efforts = np.array([st[4] for st in recent])
    positions = np.array([st[2] for st in recent])
    assert np.all(np.isfinite(efforts)) and np.abs(efforts).max() < 1000.0, np.abs(efforts).max()
    assert np.abs(positions - q0).max() < 2e-3, np.abs(positions - q0).max()
    assert int(probe.diag("plant_node")["refused_nonfinite"]) > 0
    # 5. Commands stop: the brake engages within the watchdog time and holds the sliders.
    state["on"] = False
    probe.spin_for(0.05)
    last_command_ns, _ = command_log[-1]
    probe.spin_for(0.8)
    after = [st for st in probe.states if st[0] > last_command_ns]
    braked = [st for st in after if np.array_equal(st[4], np.zeros(3))]
    assert braked, "the brake did not engage"
    time_to_brake_s = (braked[0][1] - last_command_ns) * 1e-9
    q_brake = braked[0][2]
    tail = np.array([st[2] for st in braked])
    speed_after = np.abs(np.array([st[3] for st in braked[20:]])).max()
    diag = probe.diag("plant_node")
    print(f"real-time plant: brake engaged {time_to_brake_s * 1e3:.1f} ms after the last command "
          f"(command_timeout_s {COMMAND_TIMEOUT_S * 1e3:.0f} ms), then held within "
          f"{np.abs(tail - q_brake).max():.1e} m; refused stale {diag['refused_stale']}, future "
          f"{diag['refused_future']}, non-finite {diag['refused_nonfinite']}")
    assert diag["braking"] == "True" and int(diag["brake_engagements"]) >= 2
    assert time_to_brake_s < COMMAND_TIMEOUT_S + 0.15, time_to_brake_s  # margin: a loaded machine
    assert np.abs(tail - q_brake).max() < 1e-4 and speed_after < 1e-3
    _clean_exit(node_processes, realtime=True)


# ------------------------------------------------------------------------ setpoints
def test_trajectory_node_refuses_a_trajectory_outside_the_workspace(node_processes, probe_factory, config_file):
    probe = probe_factory("realtime")
    from trajectory_msgs.msg import JointTrajectory

    from pantograph_control.nodes.qos import topic_qos

    windows = []
    probe.node.create_subscription(JointTrajectory, "trajectory", windows.append, topic_qos("realtime").trajectory)
    process = node_processes.start("trajectory", config_file, {
        "trajectory.name": "sine_20", "trajectories.sine_20.amplitude_x_m": "[0.5, 0.3, 0.2]"})
    assert probe.spin_until(lambda: process.poll() is not None, 30.0)
    assert process.poll() == 1
    assert "leaves the workspace" in node_processes.output("trajectory"), node_processes.output("trajectory")
    assert not windows


def test_a_start_up_value_out_of_range_or_of_the_wrong_type_exits_1_with_one_line(node_processes, probe_factory,
                                                                                  config_file):
    """The ROS layer's own range and type checks of a -p value end the node as the core's do: status 1, the reason."""
    probe_factory("realtime")
    for value, reason in (("clock_spin_s:=0.5", "out of range Min: 0.0, Max: 0.0009, value: 0.5"),
                          ("payload_kg:=4", "expecting type 'DOUBLE'")):
        name, parameter = value.split(":=")[0], value.split(":=")[1]
        process = node_processes.start("plant", config_file, {name: parameter})
        process.wait(timeout=30.0)
        output = node_processes.output("plant")
        assert process.poll() == 1 and reason in output, output
        assert "Traceback" not in output, output
        node_processes.processes.remove(process)
        process.stop(1.0)  # closes its log


# ------------------------------------------------------------------------ parameters
def test_parameters_through_the_service_refused_unchanged_and_switch_bumpless(node_processes, probe_factory,
                                                                              config_file, tmp_path):
    from rcl_interfaces.srv import GetParameters, SetParameters
    from rclpy.parameter import Parameter

    from pantograph_control.nodes.parameters import load_defaults

    snapshot = tmp_path / "pantograph.yaml"
    snapshot.write_bytes(config_file.read_bytes())
    defaults = load_defaults(snapshot)
    gains = defaults["controller"]["ffopid"]
    kp, k = list(gains["Kp"]), list(gains["K"])
    invalid = [
        ("negative gain", "controller.ffopid.K", [-1.0, *k[1:]], "must be > 0"),
        ("Kp^2 <= 2 Ki", "controller.ffopid.Ki", [kp[0] ** 2 / 2.0, kp[1] ** 2 / 4.0, kp[2] ** 2 / 4.0], "Kp^2 > 2 Ki"),
        ("unknown controller", "controller.type", "pid", "must be one of"),
        ("wrong array length", "controller.ffopid.Kp", kp[:2], "3 entries"),
        ("NaN", "controller.ffopid.gamma", math.nan, "out of range"),  # rclpy's range check of a scalar
        ("NaN in an array", "controller.ffopid.Kp", [kp[0], math.nan, kp[2]], "finite"),  # the schema's
        ("out of range", "state_timeout_s", 100.0, ""),
        ("read-only", "geometry.a_m", 0.2, "read-only"),
        ("wrong type", "controller.ffopid.gamma", "large", ""),
    ]
    probe = probe_factory("lockstep", record_commands=True)
    common = {"clock_mode": "lockstep", "trajectory.name": "sine_20"}
    node_processes.start("controller", snapshot, common | {"controller.type": "ffopid"})
    set_client = probe.node.create_client(SetParameters, "/pantograph/controller_node/set_parameters")
    get_client = probe.node.create_client(GetParameters, "/pantograph/controller_node/get_parameters")
    assert set_client.wait_for_service(timeout_sec=30.0), node_processes.output("controller")
    assert probe.spin_until(lambda: probe.sub_cmd.get_publisher_count() > 0, 30.0)
    probe.spin_for(0.5)

    def call(client, request):
        future = client.call_async(request)
        probe.executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done()
        return future.result()

    def get(names):
        from rclpy.parameter import parameter_value_to_python

        return [parameter_value_to_python(v) for v in call(get_client, GetParameters.Request(names=list(names))).values]

    def set_(name, value):
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        return call(set_client, request).results[0]

    names = sorted({case[1] for case in invalid} | {"controller.type"})
    before = get(names)
    node_processes.start("trajectory", snapshot, common)
    node_processes.start("plant", snapshot, common)
    assert probe.spin_until(lambda: len(probe.commands) >= 100, 60.0), node_processes.output("plant")
    # Invalid changes while the robot moves: each refused with a reason, nothing changed.
    for label, name, value, reason in invalid:
        result = set_(name, value)
        assert not result.successful and result.reason, label
        assert reason in result.reason, (label, result.reason)
    after = get(names)
    for name, b, a in zip(names, before, after):
        assert np.array_equal(np.asarray(b, dtype=object), np.asarray(a, dtype=object)), name
    # A valid switch mid-motion.
    switch_after = len(probe.commands)
    result = set_("controller.type", "nric")
    assert result.successful, result.reason
    assert get(["controller.type"]) == ["nric"]
    n = switch_after + 300
    assert probe.spin_until(lambda: len(probe.commands) >= n, 60.0)
    _clean_exit(node_processes)
    reference = in_process_reference(snapshot, n).f
    stamps = sorted(probe.commands)[:n]
    assert stamps == [i * PERIOD_NS for i in range(n)], "every command of the run must have been recorded"
    forces = np.array([probe.commands[s] for s in stamps])
    differs = np.flatnonzero(np.any(forces != reference[:n], axis=1))
    assert differs.size, "the switch had no effect"
    k_switch = int(differs[0])
    # Up to the switch the run is bit for bit the in-process one: the refused calls changed nothing.
    assert k_switch >= switch_after - 5, (k_switch, switch_after)
    jump = float(np.abs(forces[k_switch] - reference[k_switch]).max())
    step = float(np.abs(forces[k_switch] - forces[k_switch - 1]).max())
    ordinary = float(np.abs(np.diff(reference[10:n], axis=0)).max())
    print(f"controller switch ffopid -> nric at tick {k_switch}: |f - f_old law| = {jump:.2f} N, "
          f"|f_k - f_k-1| = {step:.2f} N (ordinary per-tick change up to {ordinary:.1f} N); "
          f"refused: {[c[0] for c in invalid]}")
    assert jump <= SWITCH_JUMP_BOUND_N and step <= SWITCH_JUMP_BOUND_N


# ----------------------------------------------------------------- crashes, real time
def _assert_no_shared_memory(*processes):
    """The UDP profile took effect: no Fast DDS shared-memory segment is mapped by these node processes."""
    for process in processes:
        assert "/dev/shm/fastrtps" not in Path(f"/proc/{process.pid}/maps").read_text(), process.name


def _controller_states(probe, since_ns):
    """The controller's reported state and rejoins since ``since_ns``, for a failure message: [(s, state, rejoins)]."""
    return [(round((t - since_ns) * 1e-9, 3), v.get("state"), v.get("rejoins")) for t, n, v in probe.diag_log
            if n == "pantograph/controller_node" and t > since_ns]


def _speeds(states, t0_ns, t1_ns=None):
    rows = [st for st in states if st[1] >= t0_ns and (t1_ns is None or st[1] <= t1_ns)]
    return rows, (np.abs(np.array([st[3] for st in rows])).max() if rows else float("nan"))


@pytest.mark.timeout(180)
def test_realtime_stall_and_crashes_brake_then_resume_without_a_jump(udp_transport, quiet_collector, node_processes,
                                                                     probe_factory, config_file, repo_root):
    """Fault injection over UDP (``udp_transport``): over Fast DDS's shared memory, a process killed or stopped
    inside its port's lock stalls its peers for up to 1 s (docs/reliability.md, "Transport"), which made every
    part of this test fail now and then (in 2 of 8 runs at idle) for the middleware's sake, not the package's."""
    probe = probe_factory("realtime", record_commands=True, record_errors=True)
    overlay = _realtime_overlay(repo_root)
    common = {"clock_mode": "realtime", "trajectory.name": "sine_2"} | _rates(overlay) | DIAG
    # The real-time gains for three processes at RT_OVERLAY's rate.
    controller_parameters = common | overlay | {"controller.type": "ffopid"}
    plant = node_processes.start("plant", config_file, common | {"command_timeout_s": COMMAND_TIMEOUT_S})
    controller = node_processes.start("controller", config_file, controller_parameters)
    assert _wait_diag(probe, "controller_node", lambda d: d.get("_message", "").startswith("waiting for a trajectory"),
                      30.0), node_processes.output("controller")
    _assert_no_shared_memory(plant, controller)
    # A long sine_2 (30 s instead of 4.5 s), so that every fault below happens mid-motion.
    trajectory_parameters = common | {"trajectory.start_delay_s": 0.5, "trajectories.sine_2.duration_s": 30.0}
    trajectory = node_processes.start("trajectory", config_file, trajectory_parameters)
    assert _wait_diag(probe, "plant_node", lambda d: int(d.get("brake_releases", "0")) >= 1
                      and d.get("braking") == "False", 30.0), probe.diag("plant_node")
    _assert_no_shared_memory(trajectory)  # up: its windows drive the robot
    report = {}

    def moving(seconds=0.05):
        """The peak slider speed over the states of the last ``seconds`` seen [m/s]."""
        rows = probe.states[-max(1, round(seconds * 1e9 / RT_PERIOD_NS)):]
        return np.abs(np.array([st[3] for st in rows])).max() if rows else 0.0

    assert probe.spin_until(lambda: moving() > 0.01, 20.0), (probe.diag("controller_node"), probe.diag("plant_node"))
    probe.spin_for(0.5)

    # 1. State watchdog: the plant stalls 0.3 s (SIGSTOP): the controller stops commanding, then
    #    resumes from where the robot is without wind-up.
    f_before = probe.commands[max(probe.commands)]
    os.kill(plant.pid, signal.SIGSTOP)
    t_stop = time.time_ns()
    probe.spin_for(0.3)
    os.kill(plant.pid, signal.SIGCONT)
    stale_seen = any(v.get("state") == "joint states stale" for t, n, v in probe.diag_log
                     if n == "pantograph/controller_node" and t > t_stop)
    probe.spin_for(1.0)
    if not stale_seen:
        stale_seen = any(v.get("state") == "joint states stale" for t, n, v in probe.diag_log
                         if n == "pantograph/controller_node" and t > t_stop)
    resumed = [probe.commands[s] for s in sorted(probe.commands) if s > t_stop][:50]
    assert resumed, (f"the controller did not resume: t_stop {t_stop}, last state stamps "
                     f"{[st[1] for st in probe.states[-3:]]}, last commands {sorted(probe.commands)[-3:]}, "
                     f"{probe.diag('controller_node')}\n{probe.diag('plant_node')}\n"
                     f"{node_processes.output('controller')[-3000:]}")
    first_resumed = min(s for s in probe.commands if s > t_stop)
    # The state that command answers (or, should the probe have missed it, the one just before: a period apart).
    answered = [st for st in probe.states if first_resumed - 5 * RT_PERIOD_NS <= st[1] <= first_resumed]
    assert answered, f"the probe saw none of the states before the first resumed command ({first_resumed})"
    q_resume = answered[-1][2]
    holding = _gravity(q_resume)
    wind_up = float(np.abs(np.array(resumed[0]) - holding).max())
    peak = float(np.abs(np.array(resumed)).max())
    report["stall"] = (f"0.3 s plant stall: controller stale (no commands), then resumed with "
                       f"{np.round(resumed[0], 0).tolist()} N against a holding force {np.round(holding, 0).tolist()} N; "
                       f"peak |f| over the first 50 commands {peak:.0f} N (before the stall {np.round(f_before, 0).tolist()} N)")
    print(report["stall"])
    assert int(probe.diag("controller_node").get("stale_ticks", "0")) > 0 or stale_seen
    # No wind-up: the first command is the holding force (the controller restarted where the robot
    # is) plus the damping of the velocity the robot had when the plant froze (Kd qd: about
    # 9.5 kN s/m x 0.015 m/s = 140 N with the real-time gains; measured 1-155 N), far from what 0.3 s
    # of integrated error would add (it would saturate at 1500 N).
    assert wind_up < 400.0, (wind_up, resumed[:5], holding, [(st[1] - t_stop, st[2], st[3], st[4]) for st in probe.states
                                                            if st[1] >= first_resumed - 2 * RT_PERIOD_NS][:5],
                             [(t - t_stop, v.get("state"), v.get("rejoins")) for t, n, v in probe.diag_log
                              if n == "pantograph/controller_node" and t > t_stop - 200_000_000],
                             node_processes.output("controller")[-2000:])
    assert peak < 1400.0, peak

    # 2. SIGKILL the controller mid-motion: the plant brakes within the watchdog time and holds, in the
    #    plant's own time (the last state driven by the dead controller's force comes at most
    #    COMMAND_TIMEOUT_S + 0.2 s after the kill) and on the wall clock (the first braked state as well).
    assert probe.spin_until(lambda: moving() > 0.01, 10.0), "the robot should be moving again"
    last_command_stamp = max(probe.commands)
    os.kill(controller.pid, signal.SIGKILL)
    t_kill = time.time_ns()
    assert probe.spin_until(lambda: any(st[1] > t_kill and np.array_equal(st[4], np.zeros(3))
                                        for st in probe.states[-200:]), 5.0), "no brake after the controller died"
    probe.spin_for(1.0)
    braked = [st for st in probe.states if st[1] > t_kill and np.array_equal(st[4], np.zeros(3))]
    t_brake_s = (braked[0][1] - t_kill) * 1e-9
    driven = [st for st in probe.states if st[1] > t_kill and not np.array_equal(st[4], np.zeros(3))]
    t_driven_s = (driven[-1][1] - t_kill) * 1e-9 if driven else 0.0
    stopped = next((st for st in braked if np.abs(st[3]).max() < 1e-3), None)
    assert stopped is not None
    t_stopped_s = (stopped[1] - t_kill) * 1e-9
    hold = np.array([st[2] for st in braked if st[1] >= stopped[1]])
    around = sorted(st[1] for st in probe.states if t_kill - 100_000_000 <= st[1] <= braked[0][1])
    gap_ms = max(np.diff(around), default=0) * 1e-6  # the longest stretch without a state from the plant
    report["kill controller"] = (f"last driven state {t_driven_s * 1e3:.0f} ms after SIGKILL ({len(driven)} "
                                 f"driven states), first braked state {t_brake_s * 1e3:.0f} ms after it "
                                 f"({(braked[0][1] - last_command_stamp) * 1e-6:.0f} ms after the stamp of the last "
                                 f"command seen; longest gap between plant states {gap_ms:.0f} ms), sliders at "
                                 f"rest after {t_stopped_s * 1e3:.0f} ms, then held within "
                                 f"{np.abs(hold - hold[0]).max():.1e} m")
    # The plant's diagnostics say so too (the report published at the engagement, or the next periodic one).
    assert _wait_diag(probe, "plant_node", lambda d: d.get("braking") == "True", 2.0), (
        probe.diag("plant_node"), node_processes.output("plant")[-2000:])
    assert t_driven_s < COMMAND_TIMEOUT_S + 0.2, (report["kill controller"], probe.diag("plant_node"))
    assert t_brake_s < COMMAND_TIMEOUT_S + 0.2, (report["kill controller"], probe.diag("plant_node"))
    assert braked[0][1] > (driven[-1][1] if driven else t_kill)  # braked after the last driven state, for good
    assert all(np.array_equal(st[4], np.zeros(3)) for st in probe.states if st[1] >= braked[0][1])
    assert np.abs(hold - hold[0]).max() < 1e-4  # y does not fall
    # Restart: the controller resumes from where the robot is (rejoin), without a jump.
    q_braked = hold[-1]
    node_processes.processes.remove(controller)
    controller.stop(1.0)
    t_restart = time.time_ns()
    restarted = node_processes.start("controller", config_file, controller_parameters)
    assert _wait_diag(probe, "plant_node", lambda d: d.get("braking") == "False", 30.0), node_processes.output("controller")
    _assert_no_shared_memory(restarted)
    # The diagnostics can arrive before the released state itself (published at once, on another topic).
    def first_released():
        return next((st[1] for st in probe.states if st[1] > t_restart and not np.array_equal(st[4], np.zeros(3))),
                    None)

    assert probe.spin_until(lambda: first_released() is not None, 5.0), "released, but no driven state arrived"
    released = first_released()
    probe.spin_for(2.0)
    rows, peak_speed = _speeds(probe.states, released, released + 500_000_000)  # over 0.5 s
    # The release request: the new controller's command answering the last braked state.
    braked_stamps = {st[1] for st in probe.states if t_restart < st[1] < released and np.array_equal(st[4], np.zeros(3))}
    requests = [probe.commands[s] for s in sorted(probe.commands) if s in braked_stamps]
    first = (requests[-1:] + [probe.commands[s] for s in sorted(probe.commands) if s >= released])[:100]
    jump = float(np.abs(np.array([st[2] for st in rows[:FIRST_STATES]]) - q_braked).max())
    report["restart controller"] = (f"release request {np.round(first[0], 0).tolist()} N (holding force "
                                    f"{np.round(_gravity(q_braked), 0).tolist()} N), peak |f| over 0.1 s "
                                    f"{np.abs(first).max():.0f} N, peak slider speed over 0.5 s "
                                    f"{peak_speed:.3f} m/s, moved {jump * 1e3:.2f} mm in the first {FIRST_STATES} states ({FIRST_STATES * RT_PERIOD_NS * 1e-6:.0f} ms)")
    assert np.abs(np.array(first)).max() < 1400.0, report["restart controller"]  # no saturation at the hand-over
    assert peak_speed < 0.25 and jump < 2e-3, (report["restart controller"], _controller_states(probe, t_restart))
    errors = np.array([e for s, e in probe.errors if s > released + 1_000_000_000])
    assert errors.size and np.median(np.abs(errors).max(axis=1)) < 5e-3  # tracking again

    # 3. SIGKILL the trajectory node: the controller holds the last setpoint; the robot stops, no brake.
    #    No brake from the kill itself, that is: on a shared 2-core machine (the full suite) the loop can
    #    fall behind by more than the 50 ms watchdog now and then (seen once in ~20 runs, commands arriving
    #    109 ms old), and the plant rightly brakes. That is accepted only with its evidence, commands refused
    #    as stale (or the controller's own stale-state report), and the brake must be released again.
    assert probe.spin_until(lambda: moving() > 0.01, 10.0), "the robot should be moving again"
    before = probe.diag("plant_node")
    os.kill(trajectory.pid, signal.SIGKILL)
    t_kill = time.time_ns()
    assert _wait_diag(probe, "controller_node", lambda d: d.get("state") == "holding the last setpoint", 10.0)

    def rest_at_the_held_setpoint() -> int:
        # Slower than 2 mm/s over 0.3 s (over a shorter stretch, the turning point of the slow real-time
        # gains' last swing could pass for rest), then 0.1 s more of states; returns the stamp of rest.
        assert probe.spin_until(lambda: moving(0.3) < 2e-3, 5.0), moving(0.3)
        rest = probe.states[-1][1]
        assert probe.spin_until(lambda: probe.states[-1][1] > rest + 100_000_000, 5.0), probe.diag("plant_node")
        return rest

    t_rest = rest_at_the_held_setpoint()
    plant_now = probe.diag("plant_node")
    if int(plant_now.get("brake_engagements", "0")) > int(before.get("brake_engagements", "0")):
        late = int(plant_now.get("refused_stale", "0")) > int(before.get("refused_stale", "0"))
        stale = "joint states stale" in [state for _, state, _ in _controller_states(probe, t_kill)]
        assert late or stale, ("the plant braked after the trajectory's kill without a late loop", plant_now,
                               _controller_states(probe, t_kill))
        assert _wait_diag(probe, "plant_node", lambda d: d.get("braking") == "False", 10.0), probe.diag("plant_node")
        report["late loop"] = (f"the plant braked once after the trajectory's kill: {plant_now.get('last_refusal')!r} "
                               f"(controller stale: {stale}); released again")
        t_rest = rest_at_the_held_setpoint()
    rows, speed = _speeds(probe.states, t_rest)
    stop_rows, stop_speed = _speeds(probe.states, t_kill)
    stop_force = float(np.abs(np.array([st[4] for st in stop_rows])).max())
    drift = float(np.abs(np.array([st[2] for st in rows]) - rows[0][2]).max()) if rows else float("nan")
    report["kill trajectory"] = (f"controller held the last setpoint: robot at rest (|qd| < {speed:.1e} m/s, "
                                 f"drift {drift * 1e3:.2f} mm over 0.1 s) {(t_rest - t_kill) * 1e-9:.2f} s after "
                                 f"SIGKILL, peak speed {stop_speed:.3f} m/s, peak |f| {stop_force:.0f} N, no brake")
    # It stays where it is held. The real-time gains settle slowly (w = 12 rad/s), so after it first comes to
    # rest a few mm/s of residual motion can remain on a loaded machine (measured up to 5.4e-3 m/s); a robot
    # still following the trajectory would move several mm in 0.1 s.
    assert rows and drift < 5e-4 and speed < 1e-2 and probe.diag("plant_node")["braking"] == "False", (
        report, probe.diag("plant_node"))
    assert stop_force < 1500.0
    q_held = rows[-1][2]
    rejoins = int(probe.diag("controller_node").get("rejoins", "0"))
    node_processes.processes.remove(trajectory)
    trajectory.stop(1.0)
    t_restart = time.time_ns()
    restarted = node_processes.start("trajectory", config_file, trajectory_parameters)
    # The new window starts at the trajectory's start point: the controller rejoins from the held
    # setpoint (unless the robot happened to be held within REJOIN_THRESHOLD_M of it).
    _wait_diag(probe, "controller_node", lambda d: int(d.get("rejoins", "0")) > rejoins, 10.0)
    rejoined = int(probe.diag("controller_node").get("rejoins", "0")) - rejoins
    assert _wait_diag(probe, "controller_node", lambda d: d.get("state") == "tracking", 20.0), probe.diag("controller_node")
    _assert_no_shared_memory(restarted)
    probe.spin_for(1.5)
    rows, peak_speed = _speeds(probe.states, t_restart)
    jump = float(np.abs(np.array([st[2] for st in rows[:FIRST_STATES]]) - q_held).max())
    report["restart trajectory"] = (f"{rejoined} rejoin(s) onto the restarted trajectory (held setpoint "
                                    f"{np.abs(q_held - probe.states[-1][2]).max() * 1e3:.1f} mm from the robot now), "
                                    f"peak slider speed {peak_speed:.3f} m/s, "
                                    f"moved {jump * 1e3:.2f} mm in the first {FIRST_STATES} states ({FIRST_STATES * RT_PERIOD_NS * 1e-6:.0f} ms)")
    assert peak_speed < 0.25 and jump < 2e-3, (report["restart trajectory"], _controller_states(probe, t_restart))
    plant = probe.diag("plant_node")  # ERROR only for an overload (a loaded machine), never a failure
    assert plant.get("_level") != 2 or plant.get("_message", "").startswith(("running", "holding")), plant
    for key, text in report.items():
        print(f"{key}: {text}")
    _clean_exit(node_processes, realtime=True)
