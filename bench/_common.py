"""What the benches share: the median thread CPU of a call, and writing a result file.

Imported as ``_common`` (a bench run as ``python bench/<name>.py`` has bench/ on its path). The unit
of the figures in ID calls is :func:`pantograph_control.core.loop_health.measure_nominal_id_call_ns`.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np


def median_thread_cpu_ns(fn, repeats: int, inner: int = 1) -> float:
    """Median thread CPU time of one ``fn()`` call [ns] over ``repeats`` batches of ``inner`` calls."""
    per_call = np.empty(repeats)
    for k in range(repeats):
        start = time.thread_time_ns()
        for _ in range(inner):
            fn()
        per_call[k] = (time.thread_time_ns() - start) / inner
    return float(np.median(per_call))


def write_result(path: Path, result: dict, **json_options) -> None:
    """Write ``result`` to ``path`` as indented JSON (its folder made if need be) and say so."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2, **json_options) + "\n", encoding="utf-8")
    print(f"wrote {path}")
