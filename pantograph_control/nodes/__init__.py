"""The ROS shell: the nodes convert messages, keep time and handle parameters; the logic they run lives in
``pantograph_control.core`` (control, trajectories) and ``pantograph_sim`` (the plant)."""
