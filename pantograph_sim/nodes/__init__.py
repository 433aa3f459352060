"""ROS 2 shell of the PyBullet plant (:mod:`pantograph_sim.nodes.plant_node`)."""
