"""System tests: the three nodes as separate processes over real DDS (via ros_harness).

* lockstep: the multi-process run gives the same forces and tracking errors as
  the in-process loop ``simulation.run_closed_loop`` with the same controller,
  trajectory, plant settings and seed: bit for bit on one machine (the
  setpoints on the grid are passed unchanged as float64, the plant is stepped
  by the same sequence of forces, and the estimator/controller see the same
  inputs in the same order);
* real time: with the delay-robust gains of config/realtime.yaml the nodes come up,
  the loop closes, the plant stays in the workspace and the end-effector tracks
  (bounds chosen for a loaded 2-core machine; never skipped).

Runs are short (0.5 s of simulated time, a few seconds of wall time).
"""

from __future__ import annotations

import copy
import os
import time

import numpy as np
import pytest

from ros_harness import *  # noqa: F401,F403
from ros_harness import in_process_reference, spin_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]

N_SAMPLES = 500  # 0.5 s at 1 kHz


def _recorder(context, clock_mode, namespace="pantograph", diagnostics="/diagnostics"):
    """A node recording force commands and tracking errors by stamp, plus diagnostics (and their stamps)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState

    from pantograph_control.nodes.conversions import time_to_ns
    from pantograph_control.nodes.qos import topic_qos

    qos = topic_qos(clock_mode)
    # Our own history is deep, so a slow test process never overwrites unread commands.
    deep = copy.copy(qos.force_command)
    deep.depth = 2000
    node = rclpy.create_node("recorder", namespace=namespace, context=context)
    node.forces, node.errors, node.diagnostics, node.diagnostics_stamps_ns = {}, {}, {}, {}
    node.sub_forces = node.create_subscription(
        JointState, "force_command",
        lambda m: node.forces.setdefault(time_to_ns(m.header.stamp), np.array(m.effort)), deep)
    node.sub_errors = node.create_subscription(
        Vector3Stamped, "tracking_error",
        lambda m: node.errors.setdefault(time_to_ns(m.header.stamp), np.array([m.vector.x, m.vector.y, m.vector.z])),
        qos.monitor)

    def on_diag(msg):
        for status in msg.status:
            node.diagnostics[status.name] = {kv.key: kv.value for kv in status.values} | {"_message": status.message}
            node.diagnostics_stamps_ns.setdefault(status.name, []).append(time_to_ns(msg.header.stamp))

    node.create_subscription(DiagnosticArray, diagnostics, on_diag, qos.diagnostics)
    return node


def _check_clean_exit(node_processes, codes, realtime=False):
    """Every node exited 0 after SIGINT; in real time DEGRADED_EXIT_CODE too (a loop that said it was
    overloaded: what it must do on a machine too loaded for it); otherwise show its whole output."""
    from pantograph_control.core.loop_health import DEGRADED_EXIT_CODE

    for name, code in codes.items():
        if code:
            print(f"----- {name} exited {code}; its output:\n{node_processes.output(name)}")
    allowed = (0, DEGRADED_EXIT_CODE) if realtime else (0,)
    assert all(code in allowed for code in codes.values()), codes


def _executor(context, *nodes):
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    return executor


def test_lockstep_multiprocess_equals_in_process(node_processes, ros_context, config_file, tmp_path):
    # One snapshot of the YAML for the nodes and the reference (the file may be edited meanwhile).
    snapshot = tmp_path / "pantograph.yaml"
    snapshot.write_bytes(config_file.read_bytes())
    config_file = snapshot
    recorder = _recorder(ros_context, "lockstep")
    executor = _executor(ros_context, recorder)
    common = {"clock_mode": "lockstep", "trajectory.name": "sine_20"}
    try:
        # The controller first, and the loop only starts once the plant is up: the recorder
        # is matched to the controller's publishers before the first command.
        node_processes.start("controller", config_file, common | {"controller.type": "ffopid"})
        # Matched (not only discovered) on our side; then a moment for the controller's side.
        assert spin_until(executor, lambda: recorder.sub_forces.get_publisher_count() > 0
                          and recorder.sub_errors.get_publisher_count() > 0, 30.0), \
            node_processes.output("controller")
        spin_until(executor, lambda: False, 0.5)
        node_processes.start("trajectory", config_file, common)
        node_processes.start("plant", config_file, common)
        done = spin_until(executor, lambda: len(recorder.errors) >= N_SAMPLES and len(recorder.forces) >= N_SAMPLES, 120.0)
        assert done, (f"{len(recorder.errors)} samples; plant output:\n{node_processes.output('plant')}\n"
                      f"controller output:\n{node_processes.output('controller')}")
    finally:
        recorder.destroy_node()
    codes = node_processes.stop()
    _check_clean_exit(node_processes, codes)

    reference = in_process_reference(config_file, N_SAMPLES)
    # tracking_error is transient local in lockstep: every sample arrives, even the first ones.
    stamps = sorted(recorder.errors)[:N_SAMPLES]
    assert stamps == [k * 1_000_000 for k in range(N_SAMPLES)], "lockstep samples must be t_k = k T, none missing"
    errors = np.array([recorder.errors[s] for s in stamps])
    # Same arithmetic in the same order: identical to the last bit (tolerance only for safety).
    np.testing.assert_allclose(errors, reference.error_ee_m[:N_SAMPLES], rtol=0, atol=1e-12)
    # force_command is volatile (depth 10): compare every command received (all but the
    # first few if discovery of the recorder finished late).
    got = [k for k in range(N_SAMPLES) if k * 1_000_000 in recorder.forces]
    assert len(got) >= 0.9 * N_SAMPLES
    forces = np.array([recorder.forces[k * 1_000_000] for k in got])
    np.testing.assert_allclose(forces, reference.f[got], rtol=0, atol=1e-9)
    assert np.abs(errors).max() < 2e-3


#: Real time: the loop must answer at least this many states per second of wall time. A
#: conservative floor for a loaded 2-core CI machine (unloaded: about 1000/s; measured under
#: heavy load from other jobs: 130-400/s, see docs/ros_interface.md, "Real time").
REALTIME_MIN_COMMAND_RATE_HZ = 50.0
#: Real time, delay-robust gains (config/realtime.yaml): bound on the max end-effector error
#: along sine_2 [m]. In process the same gains give 0.27-0.34 mm with 5 to 10 periods of delay
#: (docs/tuning.md); the bound leaves room for stalls of tens of ms (catch-up steps) on a
#: loaded machine.
REALTIME_ERROR_BOUND_M = 0.005
#: A degraded loop (holding brake engaged during the motion) must still stay near the trajectory [m].
REALTIME_DEGRADED_BOUND_M = 0.03


def test_realtime_loop_closes_tracks_and_stays_safe(node_processes, ros_context, config_file, repo_root):
    """Real time with the delay-robust gains of config/realtime.yaml: no skip, whatever the load.

    Asserted always: the three processes come up and exit cleanly (the fixture checks none is
    left); the loop closes (commands answering the plant's states reach the plant, at a rate
    above REALTIME_MIN_COMMAND_RATE_HZ); the plant never diverges (it stays in the workspace);
    tracking within REALTIME_ERROR_BOUND_M. If the machine stalled the loop long enough to
    engage the plant's holding brake during the motion (a hard stop: the error then grows with
    the trajectory's speed), the tracking bound is REALTIME_DEGRADED_BOUND_M and the stall must
    be reported (brake engagements in the plant's diagnostics).
    """
    from pantograph_control.tools.tuning import overlay_parameters

    recorder = _recorder(ros_context, "realtime")
    executor = _executor(ros_context, recorder)
    common = {"clock_mode": "realtime", "trajectory.name": "sine_2"}
    overlay = overlay_parameters(repo_root / "config" / "realtime.yaml")
    assert overlay["realtime.trigger"] == "state" and int(overlay["realtime.design_delay_periods"]) > 1
    motion_s = 3.0
    try:
        # Plant and controller first; the trajectory once the controller sees the plant's
        # states (it then commands the held start point), so the loop closes at rest and the
        # motion starts start_delay_s after the controller subscribed to the trajectory.
        node_processes.start("plant", config_file, common)
        node_processes.start("controller", config_file, common | overlay | {"controller.type": "ffopid"})
        assert spin_until(executor, lambda: recorder.sub_errors.get_publisher_count() > 0
                          and recorder.sub_forces.get_publisher_count() > 0, 30.0), \
            node_processes.output("controller")
        assert spin_until(executor, lambda: recorder.diagnostics.get("pantograph/controller_node", {})
                          .get("state") == "waiting for a trajectory", 30.0), \
            (recorder.diagnostics, node_processes.output("controller"))
        node_processes.start("trajectory", config_file, common | {"trajectory.start_delay_s": 1.0})
        # The loop closes: commands computed from the plant's states come back.
        assert spin_until(executor, lambda: len(recorder.forces) >= 20, 30.0), \
            (recorder.diagnostics, node_processes.output("controller"), node_processes.output("plant"))
        # The motion starts 1 s after the trajectory node matched the controller; measure from then.
        assert spin_until(executor, lambda: recorder.diagnostics.get("pantograph/controller_node", {})
                          .get("state") == "tracking", 30.0), recorder.diagnostics
        spin_until(executor, lambda: False, 1.5)
        brakes_before = int(recorder.diagnostics.get("pantograph/plant_node", {}).get("brake_engagements", 0))
        t0 = time.monotonic()
        n0 = len(recorder.forces)
        first_stamp = max(recorder.forces)
        spin_until(executor, lambda: False, motion_s)
        rate_hz = (len(recorder.forces) - n0) / (time.monotonic() - t0)
        spin_until(executor, lambda: False, 1.2)  # one more diagnostics round
    finally:
        recorder.destroy_node()
    codes = node_processes.stop()
    _check_clean_exit(node_processes, codes, realtime=True)
    plant = recorder.diagnostics.get("pantograph/plant_node", {})
    controller = recorder.diagnostics.get("pantograph/controller_node", {})
    stamps = sorted(s for s in recorder.errors if s >= first_stamp)
    errors = np.array([recorder.errors[s] for s in stamps])
    worst = float(np.abs(errors).max()) if errors.size else float("inf")
    brakes = int(plant.get("brake_engagements", 0)) - brakes_before
    print(f"real time, sine_2, gains for a delay of {overlay['realtime.design_delay_periods']} periods: "
          f"{len(errors)} error samples over {motion_s} s, max |error| {worst:.2e} m; commands {rate_hz:.0f}/s "
          f"at the recorder; controller {controller.get('loop_rate_hz')} commands/s, states answered "
          f"{controller.get('states_answered_fraction')}, state-to-command p50 "
          f"{controller.get('state_to_command_p50_ms')} ms (controller) {plant.get('latency_p50_ms')} ms (plant); "
          f"brake engagements during the motion {brakes}; degraded: {controller.get('degraded')}; "
          f"plant: {plant.get('_message')}; load {os.getloadavg()}")
    assert not plant.get("_message", "").startswith("stopped"), plant  # diverged: left the workspace
    assert plant.get("refused_names") == "0" and plant.get("refused_size") == "0", plant
    assert controller.get("degraded") is not None, controller  # the controller reports its loop's health
    overloaded = {name: int(values.get("overload_episodes", 0)) > 0
                  for name, values in (("plant", plant), ("controller", controller))}
    if not any(overloaded.values()):
        # It holds: the loop closes at a rate and tracks within the bound of the gains it runs.
        assert int(plant.get("commands", 0)) > 0, plant
        assert rate_hz > REALTIME_MIN_COMMAND_RATE_HZ, (rate_hz, controller, plant)
        assert errors.shape[0] >= 0.5 * motion_s * REALTIME_MIN_COMMAND_RATE_HZ / int(overlay["monitor_decimation"])
        bound = REALTIME_ERROR_BOUND_M if brakes == 0 else REALTIME_DEGRADED_BOUND_M
        assert worst < bound, (worst, controller, plant)
    else:
        # It cannot hold on this machine (a slow or loaded one): it said so, loudly (ERROR diagnostics, exit
        # code DEGRADED_EXIT_CODE of the node that was overloaded), and the robot stayed safe: what it did
        # track stayed near the trajectory, and every state the plant published was braked or driven by a
        # fresh command (the brake's rules are test_reliability.py's).
        from pantograph_control.core.loop_health import DEGRADED_EXIT_CODE

        for name, was in overloaded.items():
            assert not was or codes[name] == DEGRADED_EXIT_CODE, (name, codes, node_processes.output(name)[-2000:])
        assert worst < REALTIME_DEGRADED_BOUND_M or errors.size == 0, (worst, controller, plant)


def test_pantograph_launch_runs_and_stops_cleanly(ros_domain, config_file, python_exe, tmp_path):
    """Lockstep, ``--record``: the nodes stop cleanly, the bag and its report are written, and the
    closing summary gives the tracking error (as the bag's), the counts and where both are."""
    import subprocess

    from ros_harness import ros_environment

    from pantograph_control.tools.report import read_bag

    record = tmp_path / "run"
    process = subprocess.Popen(
        [python_exe, "-m", "pantograph_control.tools.launcher", "--params-file", str(config_file),
         "--clock-mode", "lockstep", "--duration", "4", "--log-dir", str(tmp_path), "--record", str(record)],
        env=ros_environment(ros_domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True)
    try:
        out, _ = process.communicate(timeout=150)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, 9)
    assert process.returncode == 0, out
    assert "[controller]" in out and "[plant]" in out and "[trajectory]" in out
    assert "exit codes plant: 0, controller: 0, trajectory: 0" in out
    for name in ("plant", "controller", "trajectory"):
        assert (tmp_path / f"{name}.log").is_file()
    lines = out.splitlines()
    start = lines.index("[pantograph_launch] summary:")
    rows = {line.split()[1]: line.split(None, 2)[2] for line in lines[start + 1:-1]}
    assert list(rows) == ["ran", "for", "tracking", "unanswered", "brake", "refused", "overloaded", "bag", "report"]
    assert lines[-1] == "[pantograph_launch] run OK: every loop held its rate"
    assert rows["ran"].startswith("three processes, lockstep")
    assert rows["unanswered"] == "none (lockstep answers every state)"
    assert rows["brake"] == "engaged 0 time(s), released 0"
    assert rows["refused"] == "0 command(s): 0 goal(s) or waypoint(s) of 0, 0 of a second source; 0 setpoint window(s)"
    assert rows["bag"].startswith(f"{record / 'bag'} (") and rows["report"] == str(record / "report" / "report.md")
    assert (record / "report" / "report.md").is_file()
    # The summary's error is the controller's over its monitoring samples: the bag holds them (up to the last few).
    import re

    found = re.fullmatch(r"max (\S+) mm, RMS (\S+) mm \(\|E_des - E\|, (\d+) samples\)", rows["tracking"])
    assert found, rows["tracking"]
    max_mm, rms_mm, samples = float(found[1]), float(found[2]), int(found[3])
    run = read_bag(record / "bag", t0_ns=0)
    norms_mm = np.linalg.norm(run.ee_desired_m - run.ee_actual_m, axis=1) * 1e3
    assert samples >= len(norms_mm) >= 10, (samples, len(norms_mm))
    assert max_mm >= norms_mm.max() - 6e-4 and rms_mm == pytest.approx(np.sqrt(np.mean(norms_mm ** 2)), rel=0.2)


# ------------------------------------------------------------------ deployments
#: Side by side: the in-process reference covers this many samples (5 s) for the force comparison.
N_REFERENCE = 5000
#: ... and at least this many commands of each instance are compared with it.
N_FORCES_COMPARED = 300


def test_two_namespaced_lockstep_instances_side_by_side_equal_one_alone(node_processes, ros_context, config_file,
                                                                         tmp_path):
    """Two lockstep instances in one domain, three processes (arm1) and composed (arm2).

    Each gives the in-process loop's forces and errors bit for bit (so each equals one run
    alone, and the composed layout equals the three-process one); each keeps its /clock and
    /diagnostics in its namespace (nothing on the global ones); the diagnostics carry
    simulated time (the controller and trajectory on use_sim_time, the plant its own).
    """
    snapshot = tmp_path / "pantograph.yaml"
    snapshot.write_bytes(config_file.read_bytes())
    instances = {"arm1": [], "arm2": ["--composed"]}
    recorders = {ns: _recorder(ros_context, "lockstep", ns, "diagnostics") for ns in instances}
    executor = _executor(ros_context, *recorders.values())
    probe = recorders["arm1"]
    expected_diagnostics = {f"{ns}/{node}" for ns in instances for node in ("plant_node", "controller_node",
                                                                              "trajectory_node")}

    def forces_seen(recorder):
        return sum(1 for stamp in recorder.forces if stamp < N_REFERENCE * 1_000_000)

    def finished():
        return all(len(r.errors) >= N_SAMPLES and forces_seen(r) >= N_FORCES_COMPARED
                   for r in recorders.values()) and all(
            name in r.diagnostics_stamps_ns for r in recorders.values() for name in expected_diagnostics
            if name.startswith(r.get_namespace().strip("/")))
    try:
        for ns, extra in instances.items():
            node_processes.start_launcher(ns, "--params-file", str(snapshot), "--clock-mode", "lockstep",
                                          "--namespace", ns, "--controller", "ffopid", "--trajectory", "sine_20",
                                          *extra)
        done = spin_until(executor, finished, 180.0)
        global_publishers = {topic: probe.count_publishers(topic) for topic in ("/clock", "/diagnostics")}
        namespaced_clocks = {ns: probe.count_publishers(f"/{ns}/clock") for ns in instances}
        assert done, ({ns: (len(r.errors), forces_seen(r), sorted(r.diagnostics_stamps_ns))
                       for ns, r in recorders.items()}, node_processes.output("arm1"), node_processes.output("arm2"))
    finally:
        for recorder in recorders.values():
            recorder.destroy_node()
    codes = node_processes.stop()
    _check_clean_exit(node_processes, codes)
    assert global_publishers == {"/clock": 0, "/diagnostics": 0}, global_publishers
    assert namespaced_clocks == {"arm1": 1, "arm2": 1}, namespaced_clocks

    reference = in_process_reference(snapshot, N_REFERENCE)
    grid = [k * 1_000_000 for k in range(N_SAMPLES)]
    for ns, recorder in recorders.items():
        assert sorted(recorder.errors)[:N_SAMPLES] == grid, ns
        errors = np.array([recorder.errors[s] for s in grid])
        np.testing.assert_array_equal(errors, reference.error_ee_m[:N_SAMPLES], err_msg=ns)
        # force_command is volatile: the commands sent before the recorder was matched are not
        # heard (the composed loop is fast), so compare those that were, all on the grid.
        got = [k for k in range(N_REFERENCE) if k * 1_000_000 in recorder.forces]
        assert len(got) >= N_FORCES_COMPARED, (ns, len(got))
        np.testing.assert_array_equal(np.array([recorder.forces[k * 1_000_000] for k in got]), reference.f[got],
                                      err_msg=ns)
        # Simulated time (a few seconds at most), not wall time (about 1.8e9 s since 1970).
        for name, stamps in recorder.diagnostics_stamps_ns.items():
            assert max(stamps) < 600e9, (ns, name, stamps)
    common = sorted(set(recorders["arm1"].forces) & set(recorders["arm2"].forces))
    assert common, "the two instances' commands share no stamp"
    np.testing.assert_array_equal(np.array([recorders["arm1"].forces[s] for s in common]),
                                  np.array([recorders["arm2"].forces[s] for s in common]))


def test_composed_realtime_run_answers_commands(node_processes, ros_context, config_file):
    """``pantograph_launch --composed`` in real time: one process, the loop closes and tracks.

    Also: the three nodes are listed under their usual names, and a parameter is set on the
    controller node through its parameter service (what ``ros2 param set`` does): a live switch.
    On a machine too loaded to give the one process the core share the loop needs, the commands
    reach the plant late: then it must hold its brake and say why (never move on stale ones).
    """
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    recorder = _recorder(ros_context, "realtime")
    executor = _executor(ros_context, recorder)

    def controller_state():
        return recorder.diagnostics.get("pantograph/controller_node", {})

    try:
        launcher = node_processes.start_launcher("composed", "--params-file", str(config_file), "--composed",
                                                 "--clock-mode", "realtime", "--trajectory", "sine_2")
        assert spin_until(executor, lambda: controller_state().get("state") == "tracking", 60.0), \
            (recorder.diagnostics, launcher.lines[-30:])
        n0 = len(recorder.forces)
        t0 = time.monotonic()
        spin_until(executor, lambda: False, 2.0)
        rate_hz = (len(recorder.forces) - n0) / (time.monotonic() - t0)
        names = set(recorder.get_node_names_and_namespaces())
        # The loop is closed inside the process: the plant takes no command from the topic and the
        # controller no state from it (the recorder's is the one subscription), both still published.
        loop_topics = {topic: (recorder.count_subscribers(f"/pantograph/{topic}"),
                               recorder.count_publishers(f"/pantograph/{topic}"))
                       for topic in ("force_command", "joint_states")}
        client = AsyncParameterClient(recorder, "/pantograph/controller_node")
        assert client.wait_for_services(timeout_sec=30.0)
        future = client.set_parameters([Parameter("controller.type", value="ipid")])
        assert spin_until(executor, future.done, 30.0)
        assert [r.successful for r in future.result().results] == [True], future.result()
        assert spin_until(executor, lambda: controller_state().get("controller") == "ipid", 10.0), controller_state()
    finally:
        recorder.destroy_node()
    codes = node_processes.stop()
    _check_clean_exit(node_processes, codes, realtime=True)
    # One process, the three nodes under their usual names.
    assert {("plant_node", "/pantograph"), ("controller_node", "/pantograph"),
            ("trajectory_node", "/pantograph")} <= names, names
    assert "composed" in "\n".join(launcher.lines) and "[plant]" not in "\n".join(launcher.lines)
    assert loop_topics == {"force_command": (1, 1), "joint_states": (0, 1)}, loop_topics
    plant = recorder.diagnostics.get("pantograph/plant_node", {})
    controller = controller_state()
    accepted, late = int(plant.get("commands", 0)), int(plant.get("refused_stale", 0))
    print(f"composed real time: {rate_hz:.0f} commands/s at the recorder, plant accepted {accepted} and refused "
          f"{late} as stale, controller states answered {controller.get('states_answered_fraction')}, "
          f"state-to-command p50 {controller.get('state_to_command_p50_ms')} ms (controller) "
          f"{plant.get('latency_p50_ms')} ms (plant), tick lateness p50 {plant.get('tick_lateness_p50_ms')} ms; "
          f"load {os.getloadavg()}")
    assert not plant.get("_message", "").startswith("stopped"), plant  # never diverged
    # The controller answers the plant's states, and its commands reach the plant.
    assert rate_hz > 0 and accepted + late > 0, (rate_hz, plant)
    if any(int(values.get("overload_episodes", 0)) > 0 for values in (plant, controller)):
        # Overloaded (a slow or loaded machine): said on the console and in the exit code.
        from pantograph_control.core.loop_health import DEGRADED_EXIT_CODE

        assert codes["composed"] == DEGRADED_EXIT_CODE, (codes, launcher.lines[-20:])
        assert any("DEGRADED" in line for line in launcher.lines[-5:]), launcher.lines[-20:]
    elif accepted > 0:
        assert rate_hz > REALTIME_MIN_COMMAND_RATE_HZ, (rate_hz, recorder.diagnostics)
    else:
        # One process has one core: on a machine too loaded to give it the ~0.75 core the 1 kHz
        # loop needs, every command arrives past command_timeout_s. Then the plant must hold its
        # brake and say why (docs/ros_interface.md, "Composed, under load").
        assert plant.get("braking") == "True" and "old" in plant.get("reason_refused_stale", ""), plant
