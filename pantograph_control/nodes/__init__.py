"""ROS 2 shells of the controller and trajectory generator.

The modules here convert messages, keep time and handle parameters; all the
control, trajectory and physics math lives in the core modules. The plant
node lives in :mod:`pantograph_sim.nodes`.
"""
