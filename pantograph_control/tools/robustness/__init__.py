"""The robustness study (``pantograph_experiment robustness``): Monte-Carlo over model error, payload, noise,
loop delay and speed, on a local pool or a Dask cluster, resumable; docs/reproducing.md."""

from pantograph_control.tools.robustness.cli import main

__all__ = ["main"]
