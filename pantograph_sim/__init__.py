"""pantograph_sim: the full closed-chain pantograph in PyBullet, the project's "real plant".

Imports the core and PyBullet, never rclpy (test/test_layering.py).
"""
