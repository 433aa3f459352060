"""``pantograph_composed``: the plant, controller and trajectory nodes in one process.

rclpy's counterpart of a C++ component container (ros2_control closes its
read / update / write loop inside one process for the same reason): the three
nodes of :mod:`~pantograph_control.nodes.plant_node`,
:mod:`~pantograph_control.nodes.controller_node` and
:mod:`~pantograph_control.nodes.trajectory_node`, unchanged, spun by one
executor (:func:`~pantograph_control.nodes.runtime.run_nodes`; the
EventsExecutor in real time). Node names, topics, parameters and services are
those of the three-process layout, so ``ros2 node list``, ``ros2 param set`` and
``ros2 bag record`` work unchanged.

In real time the loop is closed inside the process (:func:`close_loop_in_process`),
as rclcpp's intra-process communication and ros2_control's read / update / write
do: the plant hands each state to the controller at its deadline, the answer comes
back within the same tick and acts from that deadline on (no period of delay, the
discrete loop of lockstep), with no serialisation and no DDS hop; the trajectory
node hands its windows to the controller the same way. ``joint_states`` and
``force_command`` are still published for recording and monitoring, ``trajectory``
while someone subscribes to it; the plant takes no commands from the topic then (an
outside controller uses the three-process layout). Lockstep keeps the topics in the loop (its exchange is already one
command per state, paced by the controller).

The command-line arguments reach all three nodes: ``--params-file`` sections
keyed ``/**`` apply to each, sections keyed by node name (``/**/controller_node:``)
to that node only (``pantograph_launch --composed`` writes its per-node overrides
so, e.g. ``use_sim_time: true`` for the controller and trajectory in lockstep).

Run: ``ros2 run pantograph_control pantograph_composed --ros-args --params-file config/pantograph.yaml``,
``pantograph_launch --composed`` or ``ros2 launch pantograph_control pantograph.launch.py composed:=true``.
"""

from __future__ import annotations

import sys

from pantograph_control.nodes.controller_node import ControllerNode
from pantograph_control.nodes.plant_node import PlantNode
from pantograph_control.nodes.runtime import run_nodes
from pantograph_control.nodes.trajectory_node import TrajectoryNode

__all__ = ["COMPOSED_NODES", "close_loop_in_process", "main"]

#: Creation order: the controller and the trajectory first, so their subscriptions exist when
#: the plant publishes its first state (in lockstep the plant starts the exchange at creation).
COMPOSED_NODES = (ControllerNode, TrajectoryNode, PlantNode)


def close_loop_in_process(nodes) -> bool:
    """Real time: wire the nodes of ``nodes`` to each other in the process; False in lockstep.

    States and commands go between the plant and the controller, windows from the trajectory
    node to the controller, as calls within the process.
    """
    controller = next(node for node in nodes if isinstance(node, ControllerNode))
    plant = next(node for node in nodes if isinstance(node, PlantNode))
    trajectory = next(node for node in nodes if isinstance(node, TrajectoryNode))
    if plant.lockstep or controller.lockstep:
        return False
    controller.hand_commands_to(plant.apply_command, plant.lock)
    plant.hand_states_to(controller.on_plant_state)
    trajectory.hand_windows_to(controller.on_window)
    return True


def main(args=None) -> int:
    """Entry point of ``ros2 run pantograph_control pantograph_composed``."""
    return run_nodes(COMPOSED_NODES, "pantograph_composed", args, connect=close_loop_in_process)


if __name__ == "__main__":
    sys.exit(main())
