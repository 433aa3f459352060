"""The robustness study: Monte-Carlo over model error, payload, noise, loop delay and speed.

``pantograph_experiment robustness --samples N --seed S --out DIR`` draws
``N`` perturbed worlds (:mod:`.sampling`), runs every controller on each of
them (:mod:`.tasks`, paired comparison) on a local process pool or, with
``--scheduler tcp://HOST:PORT``, on a Dask distributed cluster
(:mod:`.backends`), keeps every finished sample on disk (:mod:`.study`,
``--resume DIR``) and writes ``robustness.json``, ``robustness.md`` and the
plots (:mod:`.outputs`). See docs/reproducing.md.
"""

from pantograph_control.tools.robustness.cli import main

__all__ = ["main"]
