"""System tests: the three nodes as separate processes over real DDS (via ros_harness).

* lockstep: the multi-process run gives the same forces and tracking errors as
  the in-process loop ``simulation.run_closed_loop`` with the same controller,
  trajectory, plant settings and seed: bit for bit on one machine (the
  setpoints on the grid are passed unchanged as float64, the plant is stepped
  by the same sequence of forces, and the estimator/controller see the same
  inputs in the same order);
* real time: the nodes come up at 1 kHz, the loop closes and the end-effector
  tracks (loose bound: wall-clock jitter on a shared machine).

Runs are short (0.5 s of simulated time, a few seconds of wall time).
"""

from __future__ import annotations

import copy
import os

import numpy as np
import pytest

from ros_harness import *  # noqa: F401,F403
from ros_harness import spin_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]

N_SAMPLES = 500  # 0.5 s at 1 kHz


def _recorder(context, clock_mode):
    """A node recording force commands and tracking errors by stamp, plus diagnostics."""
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
    node = rclpy.create_node("recorder", namespace="pantograph", context=context)
    node.forces, node.errors, node.diagnostics = {}, {}, {}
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

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, qos.diagnostics)
    return node


def _check_clean_exit(node_processes, codes):
    """Every node exited 0 after SIGINT; otherwise show its whole output."""
    for name, code in codes.items():
        if code:
            print(f"----- {name} exited {code}; its output:\n{node_processes.output(name)}")
    assert all(code == 0 for code in codes.values()), codes


def _executor(context, node):
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    return executor


def _in_process_reference(config_file, n_samples):
    from pantograph_control.controllers import make_controller
    from pantograph_control.dynamics import NominalPlant
    from pantograph_control.estimation import make_estimator
    from pantograph_control.kinematics import PantographKinematics
    from pantograph_control.settings import load_settings
    from pantograph_control.simulation import run_closed_loop
    from pantograph_control.trajectories import make_trajectory
    from pantograph_sim.plant import Plant

    s = load_settings(config_file)
    rate = s.rates.control_hz
    trajectory = make_trajectory("sine_20", s.trajectories, PantographKinematics(s.geometry))
    model = NominalPlant.from_settings(s)
    controller = make_controller("ffopid", s.controller, model, rate, s.actuators.force_limit_N)
    with Plant(s) as plant:
        return run_closed_loop(controller, trajectory, plant, rate, duration_s=(n_samples - 1) / rate,
                               estimator=make_estimator(s.estimator, rate, model=model))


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

    reference = _in_process_reference(config_file, N_SAMPLES)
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


def test_realtime_loop_closes_and_tracks(node_processes, ros_context, config_file):
    recorder = _recorder(ros_context, "realtime")
    executor = _executor(ros_context, recorder)
    # The slow trajectory: on a loaded machine the loop rate drops below 1 kHz and the
    # latency grows to several ms, which a 20 rad/s trajectory turns into centimetres.
    common = {"clock_mode": "realtime", "trajectory.name": "sine_2"}
    try:
        # Plant and controller first; the trajectory once the controller sees the plant's
        # states (it then commands the held start point), so the loop closes at rest and the
        # motion starts start_delay_s after the controller subscribed to the trajectory.
        node_processes.start("plant", config_file, common)
        node_processes.start("controller", config_file, common | {"controller.type": "ffopid"})
        assert spin_until(executor, lambda: recorder.sub_errors.get_publisher_count() > 0, 30.0)
        spin_until(executor, lambda: recorder.diagnostics.get("pantograph/controller_node", {}).get("_message")
                   == "waiting for a trajectory", 30.0)
        node_processes.start("trajectory", config_file, common | {"trajectory.start_delay_s": 1.0})
        # The loop closes: commands computed from the plant's states come back. (On an overloaded
        # machine the real-time loop may diverge after a while; the plant then reports it.)
        def plant_stopped():
            return recorder.diagnostics.get("pantograph/plant_node", {}).get("_message", "").startswith("stopped")

        spin_until(executor, lambda: len(recorder.errors) >= 300 or plant_stopped(), 60.0)
        done = len(recorder.errors) >= 50
        assert done, (f"{len(recorder.errors)} samples; diagnostics {recorder.diagnostics}; controller output:\n"
                      f"{node_processes.output('controller')}\nplant output:\n{node_processes.output('plant')}")
        spin_until(executor, lambda: len(recorder.errors) >= 1000 or plant_stopped(), 3.0)
        spin_until(executor, lambda: {"pantograph/plant_node", "pantograph/controller_node"} <= set(recorder.diagnostics), 5.0)
        spin_until(executor, lambda: False, 1.1)  # one more diagnostics round
    finally:
        recorder.destroy_node()
    codes = node_processes.stop()
    _check_clean_exit(node_processes, codes)
    plant = recorder.diagnostics.get("pantograph/plant_node", {})
    controller = recorder.diagnostics.get("pantograph/controller_node", {})
    assert int(plant.get("commands", 0)) > 0, plant
    assert plant.get("refused_names") == "0" and plant.get("refused_size") == "0", plant
    errors = np.array([recorder.errors[s] for s in sorted(recorder.errors)])
    worst = float(np.abs(errors[-200:]).max())
    rate = float(controller.get("loop_rate_hz", "0"))
    latency = float(plant.get("latency_p50_ms", "inf"))
    print(f"real time, sine_2: {len(errors)} samples, max |error| (last 200) {worst:.2e} m, controller "
          f"{rate} Hz, state-to-command latency p50 {latency} ms at the plant")
    # Tracking is asserted only when the machine let the loop keep its rate: with a few ms of
    # latency the 1 kHz gains lose stability margin (docs/ros_interface.md, "Real time").
    if rate < 950.0 or latency > 2.0 or plant.get("_message", "").startswith("stopped"):
        pytest.skip(f"machine too loaded for 1 kHz real time (controller {rate} Hz, latency p50 "
                    f"{latency} ms, plant: {plant.get('_message')}); loop closure checked, tracking not")
    assert worst < 0.01


def test_pantograph_launch_runs_and_stops_cleanly(ros_domain, config_file, python_exe, tmp_path):
    import subprocess

    from ros_harness import ros_environment

    process = subprocess.Popen(
        [python_exe, "-m", "pantograph_control.launcher", "--params-file", str(config_file),
         "--clock-mode", "lockstep", "--duration", "4", "--log-dir", str(tmp_path)],
        env=ros_environment(ros_domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True)
    try:
        out, _ = process.communicate(timeout=90)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, 9)
    assert process.returncode == 0, out
    assert "[controller]" in out and "[plant]" in out and "[trajectory]" in out
    assert "exit codes plant: 0, controller: 0, trajectory: 0" in out
    for name in ("plant", "controller", "trajectory"):
        assert (tmp_path / f"{name}.log").is_file()
