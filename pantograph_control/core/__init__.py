"""Core math: kinematics, dynamics, controllers, estimation, trajectories, the control loop.

No rclpy, no messages, no PyBullet (test/test_layering.py).
"""
