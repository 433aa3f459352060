"""Payload estimation through the nodes (issue 11, "Through the nodes"): three processes in lockstep.

FFOPID on sine_20 with a nominal model at 0 kg; ``payload_kg`` of the plant node is set to
4 kg mid-run through its parameter service (what ``ros2 param set /pantograph/plant_node
payload_kg 4.0`` does). With ``controller.payload_estimation.enabled`` the estimate published
on ``payload_estimate`` follows the new payload and the tracking error after the change is
smaller than in the same run without estimation.
"""

from __future__ import annotations

import numpy as np
import pytest

from ros_harness import *  # noqa: F401,F403
from ros_harness import spin_until

from pantograph_control.tools.launcher import node_command

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: Samples (1 kHz) before the payload change is asked for, and in the whole run.
N_BEFORE = 250
N_TOTAL = 1050
#: The estimate must be within this of the true payload at the end [kg] (issue 11's target).
ESTIMATE_TOLERANCE_KG = 0.2
#: The error is compared from this long after the change on [s] (the estimate's transient).
RECOVERY_S = 0.3
NEW_PAYLOAD_KG = 4.0


def _run(node_processes, context, config_file, estimate: bool):
    """One lockstep run with the payload change; returns (errors, estimates, change stamp [ns]) by stamp."""
    import rclpy
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from pantograph_control.nodes.conversions import time_to_ns
    from pantograph_control.nodes.qos import topic_qos

    qos = topic_qos("lockstep")
    node = rclpy.create_node("payload_recorder", namespace="pantograph", context=context)
    errors, estimates = {}, {}

    def vector(m):
        return np.array([m.vector.x, m.vector.y, m.vector.z])

    sub_errors = node.create_subscription(
        Vector3Stamped, "tracking_error", lambda m: errors.setdefault(time_to_ns(m.header.stamp), vector(m)),
        qos.monitor)
    sub_estimate = node.create_subscription(
        Vector3Stamped, "payload_estimate", lambda m: estimates.setdefault(time_to_ns(m.header.stamp), vector(m)),
        qos.monitor)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    tag = "pe" if estimate else "plain"
    common = {"clock_mode": "lockstep", "trajectory.name": "sine_20"}

    def start(name, parameters):  # under a name of its own per run, for its output
        node_processes.start_command(f"{name}-{tag}", node_command(name, config_file, parameters))

    try:
        start("controller", common | {"controller.type": "ffopid", "controller.payload_estimation.enabled": estimate})
        assert spin_until(executor, lambda: sub_errors.get_publisher_count() > 0
                          and sub_estimate.get_publisher_count() > 0, 30.0), node_processes.output(f"controller-{tag}")
        spin_until(executor, lambda: False, 0.5)
        start("trajectory", common)
        start("plant", common)
        assert spin_until(executor, lambda: len(errors) >= N_BEFORE, 60.0), node_processes.output(f"plant-{tag}")
        client = AsyncParameterClient(node, "/pantograph/plant_node")
        assert client.wait_for_services(timeout_sec=30.0)
        future = client.set_parameters([Parameter("payload_kg", value=NEW_PAYLOAD_KG)])
        assert spin_until(executor, future.done, 30.0)
        assert [r.successful for r in future.result().results] == [True], future.result()
        # The plant takes the new payload between two steps: no later than the newest sample seen now.
        changed_ns = max(errors)
        assert spin_until(executor, lambda: len(errors) >= N_TOTAL, 60.0), len(errors)
    finally:
        node.destroy_node()
    codes = node_processes.stop()
    assert all(code == 0 for code in codes.values()), codes
    return errors, estimates, changed_ns


def _after(series: dict, t_ns: int) -> np.ndarray:
    return np.array([series[s] for s in sorted(series) if s >= t_ns])


def test_payload_change_through_the_nodes_estimate_follows_and_tracking_recovers(node_processes, ros_context,
                                                                                config_file, tmp_path):
    snapshot = tmp_path / "pantograph.yaml"
    snapshot.write_bytes(config_file.read_bytes())
    errors_pe, estimates, changed_pe = _run(node_processes, ros_context, snapshot, estimate=True)
    errors_plain, no_estimates, changed_plain = _run(node_processes, ros_context, snapshot, estimate=False)

    assert not no_estimates, "payload_estimate must stay silent when the estimation is off"
    # Published with every monitor message (monitor_decimation 1 in lockstep), stamped on the control grid.
    assert sorted(estimates)[:N_BEFORE] == sorted(errors_pe)[:N_BEFORE]
    before = _after({s: v for s, v in estimates.items() if s < changed_pe}, 0)
    final = np.array(estimates[max(estimates)])
    settled = _after(estimates, changed_pe + int(0.5e9))[:, 0]
    outside = [s for s in sorted(estimates) if abs(estimates[s][0] - NEW_PAYLOAD_KG) >= ESTIMATE_TOLERANCE_KG]
    print(f"payload estimate before the change: {before[-1, 0]:.3f} kg (std {before[-1, 1]:.3f}); "
          f"at the end: {final[0]:.3f} kg (std {final[1]:.3f}, in the model {final[2]:.3f}); "
          f"0.5 s after the change: {settled.min():.3f}..{settled.max():.3f} kg; within "
          f"{ESTIMATE_TOLERANCE_KG} kg for good {(outside[-1] - changed_pe) * 1e-9:.3f} s after the change")
    assert abs(before[-1, 0]) < ESTIMATE_TOLERANCE_KG  # the plant's payload is 0 kg until the change
    assert abs(final[0] - NEW_PAYLOAD_KG) < ESTIMATE_TOLERANCE_KG and abs(final[2] - NEW_PAYLOAD_KG) < ESTIMATE_TOLERANCE_KG
    assert np.all(np.abs(settled - NEW_PAYLOAD_KG) < ESTIMATE_TOLERANCE_KG)
    assert 0.0 < final[1] < 0.3  # a finite, converged uncertainty

    # Tracking after the change: the estimating run recovers, the plain one carries the payload error.
    recovered_pe = np.linalg.norm(_after(errors_pe, changed_pe + int(RECOVERY_S * 1e9)), axis=1)
    recovered_plain = np.linalg.norm(_after(errors_plain, changed_plain + int(RECOVERY_S * 1e9)), axis=1)
    print(f"max |E error| from {RECOVERY_S} s after the change: {recovered_pe.max() * 1e3:.4f} mm with "
          f"estimation, {recovered_plain.max() * 1e3:.4f} mm without")
    assert recovered_pe.max() < 0.5 * recovered_plain.max()
