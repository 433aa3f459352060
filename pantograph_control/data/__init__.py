"""Package data of pantograph_control (the paper's published numbers).

Loaded with :func:`importlib.resources.files`, so it works from a checkout,
a pip install or a colcon install alike.
"""
