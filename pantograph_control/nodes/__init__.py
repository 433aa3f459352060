"""The ROS shell: the plant, controller and trajectory nodes and their shared ROS helpers.

A node converts messages, keeps time and handles parameters; the logic it runs lives in
``pantograph_control.core`` (control, trajectories) and ``pantograph_sim`` (the plant).
"""
