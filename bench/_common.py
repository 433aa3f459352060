"""What the benches share: the paths, the command line, the nominal ID call, timing loops and result files.

Imported as ``_common`` (a bench run as ``python bench/<name>.py`` has bench/ on its path); importing it
puts the checkout and test/ (the ROS harness) on the path too. The unit of the figures in ID calls is
:func:`pantograph_control.core.loop_health.measure_nominal_id_call_ns`, timed in the same run.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
CONFIG = ROOT / "config" / "pantograph.yaml"
for _folder in (ROOT / "test", ROOT):  # run from a checkout
    if str(_folder) not in sys.path:
        sys.path.insert(0, str(_folder))


class _BenchParser(argparse.ArgumentParser):
    """``--no-write`` wins over ``--out``, in either order: ``args.out`` is then None."""

    def parse_args(self, args=None, namespace=None):
        parsed = super().parse_args(args, namespace)
        if getattr(parsed, "no_write", False):
            parsed.out = None
        return parsed


def bench_parser(doc: str, result: str | None = None, no_write: bool = False) -> argparse.ArgumentParser:
    """A parser described by ``doc``'s first line, with ``--out`` (default ``bench/results/<result>``)."""
    parser = _BenchParser(description=doc.split("\n\n")[0])
    if result is not None:
        parser.add_argument("--out", type=Path, default=RESULTS / result)
    if no_write:
        parser.add_argument("--no-write", action="store_true", help="do not write the JSON file")
    return parser


@functools.lru_cache(maxsize=None)
def bench_settings(*overlays: str):
    """config/pantograph.yaml with ``overlays`` (paths from the checkout) layered on it: the benches' one load."""
    from pantograph_control.core.settings import load_settings

    return load_settings(CONFIG, *(ROOT / overlay for overlay in overlays))


def bench_trajectory(name: str, settings):
    """Trajectory ``name`` of ``settings`` on their geometry (its ``kinematics`` too)."""
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.trajectories import make_trajectory

    return make_trajectory(name, settings.trajectories, PantographKinematics(settings.geometry))


def machine() -> dict:
    """Python version, processor and CPU count of this machine."""
    return {"python": platform.python_version(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count()}


def command_line(script: str, argv) -> str:
    """How the bench was run: ``python bench/<script> <arguments>``."""
    return f"python bench/{script} " + " ".join(argv if argv is not None else sys.argv[1:])


def ros_domain() -> None:
    """Give this run a ROS domain of its own unless one is set (1 to 100, from the process id)."""
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))


def id_call_us(calls: int = 2000) -> float:
    """The nominal inverse-dynamics call [us] (thread CPU), timed now: the unit of the ID-call figures."""
    from pantograph_control.core.loop_health import measure_nominal_id_call_ns

    return measure_nominal_id_call_ns(calls) * 1e-3


def median_thread_cpu_ns(fn, repeats: int, inner: int = 1) -> float:
    """Median thread CPU time of one ``fn()`` call [ns] over ``repeats`` batches of ``inner`` calls."""
    per_call = np.empty(repeats)
    for k in range(repeats):
        start = time.thread_time_ns()
        for _ in range(inner):
            fn()
        per_call[k] = (time.thread_time_ns() - start) / inner
    return float(np.median(per_call))


def summary(values, unit: str, scale: float, digits: int | None = None, prefix: str = "") -> dict:
    """``n`` and the median, p99 and max of ``values`` times ``scale``, keyed ``{prefix}median_{unit}`` ..."""
    v = np.asarray(values, dtype=float) * scale
    row = {f"{prefix}median_{unit}": float(np.median(v)), f"{prefix}p99_{unit}": float(np.percentile(v, 99)),
           f"{prefix}max_{unit}": float(v.max())}
    if digits is not None:
        row = {key: round(value, digits) for key, value in row.items()}
    return row if prefix else {"n": int(v.size), **row}


def spin_for(executor, seconds: float, until=None, timeout_sec: float = 0.05) -> None:
    """Spin ``executor`` for ``seconds`` of wall time, or until ``until()`` holds."""
    end = time.monotonic() + seconds
    while (until is None or not until()) and time.monotonic() < end:
        executor.spin_once(timeout_sec=timeout_sec)


@contextlib.contextmanager
def ros_node(name: str | None = None, make=None, executor: str = "single", **options):
    """``(node, executor)`` in a context of their own, shut down at the end.

    ``make(context=..., **options)`` builds the node (default: ``rclpy.create_node(name, ...)``);
    ``executor``: ``"single"`` or ``"events"``.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor

    context = Context()
    rclpy.init(context=context)
    node = executor_ = None
    try:
        node = make(context=context, **options) if make else rclpy.create_node(name, context=context, **options)
        executor_ = (EventsExecutor if executor == "events" else SingleThreadedExecutor)(context=context)
        executor_.add_node(node)
        yield node, executor_
    finally:
        if executor_ is not None:
            executor_.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def process_cpu_s(pid: int) -> float:
    """CPU time of process ``pid`` so far, all its threads (user + system, ``/proc/<pid>/stat``) [s]."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as stream:
        fields = stream.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def write_result(path: Path | None, result, **json_options) -> None:
    """Write ``result`` to ``path`` as indented JSON (its folder made if need be) and say so; None: not at all."""
    if path is None:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2, **json_options) + "\n", encoding="utf-8")
    print(f"wrote {path}")
