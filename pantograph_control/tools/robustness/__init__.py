"""The robustness study: Monte-Carlo over model error, payload, noise, loop delay and speed.

``pantograph_experiment robustness --samples N --seed S --out DIR`` draws the worlds
(:mod:`.sampling`), runs every controller on each (:mod:`.tasks`) on a local pool or a Dask
cluster (:mod:`.backends`), keeps each finished sample on disk (:mod:`.study`, ``--resume``) and
writes the report (:mod:`.outputs`). See docs/reproducing.md.
"""

from pantograph_control.tools.robustness.cli import main

__all__ = ["main"]
