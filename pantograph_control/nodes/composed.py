"""``pantograph_composed``: the plant, controller and trajectory nodes unchanged on one executor, rclpy's component
container (docs/ros_interface.md, "Deployments"); in real time the loop is closed in the process."""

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
    """Real time: wire states, commands and windows between the nodes (of :data:`COMPOSED_NODES`, in its order)
    as calls in the process; False in lockstep."""
    controller, trajectory, plant = nodes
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
