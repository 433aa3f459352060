"""pantograph_sim: the full closed-chain pantograph in PyBullet, the project's "real plant"."""
