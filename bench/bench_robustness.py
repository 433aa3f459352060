"""Throughput of the robustness study: local pool at 1 and 2 processes, Dask cluster at 1 and 2 workers.

The same study (``--samples`` worlds of ``--seed``) on each: samples/s, the scaling efficiency
``rate(2) / (2 rate(1))``, the slots' idle share, CPU per sample, and the per-task scheduling overhead of
no-op tasks against the mean task time (target < 5 %). The four robustness.json files must be identical.
Writes bench/results/robustness.json with the nominal ID call and the load average of the run.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import tempfile
import time
from pathlib import Path

from _common import bench_parser, id_call_us, machine, write_result
from pantograph_control.tools.robustness.backends import DaskCluster, LocalPool
from pantograph_control.tools.robustness.localcluster import LocalDaskProcesses
from pantograph_control.tools.robustness.sampling import controller_names
from pantograph_control.tools.robustness.study import RESULT_FILE, StudyPlan, run_study

NOOP_TASKS = 40


def noop(batch):
    """A task that does nothing: its round trip is the backend's scheduling overhead."""
    return batch


def _per_task_overhead_s(backend) -> float:
    """Mean wall time per no-op task with one task in flight per slot [s]."""
    executor = backend.executor()
    try:
        list(executor.map(noop, range(backend.slots())))  # warm up: pool start, imports
        start = time.perf_counter()
        for f in cf.as_completed([executor.submit(noop, k) for k in range(NOOP_TASKS)]):
            f.result()
        return (time.perf_counter() - start) * backend.slots() / NOOP_TASKS
    finally:
        executor.shutdown(wait=True)


def _measure(label: str, backend, plan: StudyPlan, work: Path) -> tuple[dict, bytes]:
    overhead = _per_task_overhead_s(backend)
    out = work / label.replace(" ", "_")
    run = run_study(out, backend, plan=plan, progress=False, plots=False)
    assert run.complete
    mean_task_s = run.compute_s / run.tasks
    row = {"backend": label, "slots": run.slots, "samples": run.ran, "tasks": run.tasks, "wall_s": run.wall_s,
           "samples_per_s": run.ran / run.wall_s, "compute_s": run.compute_s, "cpu_s_per_sample": run.cpu_s / run.ran,
           "idle_share": 1.0 - run.compute_s / (run.wall_s * run.slots), "per_task_overhead_s": overhead,
           "mean_task_s": mean_task_s, "scheduling_overhead_share": overhead / mean_task_s}
    print(f"{label:>16} {run.slots:5d} {row['samples_per_s']:11.3f} {run.wall_s:8.1f} {100 * row['idle_share']:8.1f} "
          f"{1e3 * overhead:13.2f} {mean_task_s:11.2f} {100 * row['scheduling_overhead_share']:10.2f} "
          f"{row['cpu_s_per_sample']:13.2f}", flush=True)
    return row, (out / RESULT_FILE).read_bytes()


def main(argv=None) -> int:
    parser = bench_parser(__doc__, "robustness.json")
    parser.add_argument("--samples", type=int, default=12)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration-scale", type=float, default=1.0)
    args = parser.parse_args(argv)
    plan = StudyPlan(seed=args.seed, samples=args.samples, only=None, duration_scale=args.duration_scale,
                     controllers=controller_names())
    load_before = os.getloadavg()[0]
    id_us = id_call_us()
    print(f"nominal ID call {id_us:.2f} us; load average (1 min): {load_before:.2f} on {os.cpu_count()} CPUs; "
          f"{args.samples} samples x {len(controller_names())} controllers, seed {args.seed}, "
          f"duration scale {args.duration_scale:g}")
    print(f"{'backend':>16} {'slots':>5} {'samples/s':>11} {'wall s':>8} {'idle %':>8} {'ms/no-op task':>13} "
          f"{'s/task':>11} {'sched. %':>10} {'CPU s/sample':>13}")
    measured = []
    with tempfile.TemporaryDirectory(prefix="bench_robustness_") as tmp:
        work = Path(tmp)
        for jobs in (1, 2):
            measured.append(_measure(f"local pool {jobs}", LocalPool(jobs), plan, work))
        with LocalDaskProcesses(workers=1, log_dir=work) as cluster:
            backend = DaskCluster(cluster.address)
            try:
                measured.append(_measure("dask 1 worker", backend, plan, work))
                cluster.add_worker(1)
                backend.client.wait_for_workers(2, timeout=90)
                measured.append(_measure("dask 2 workers", backend, plan, work))
            finally:
                backend.close()
    rows, files = [row for row, _ in measured], [data for _, data in measured]
    identical = all(f == files[0] for f in files)
    efficiency = {"local pool": rows[1]["samples_per_s"] / (2 * rows[0]["samples_per_s"]),
                  "dask": rows[3]["samples_per_s"] / (2 * rows[2]["samples_per_s"])}
    # The cost on one core: CPU time per sample of the 1-process pool (the load of others does not count).
    per_core_s = rows[0]["cpu_s_per_sample"]
    print(f"scaling efficiency 1 -> 2: local pool {100 * efficiency['local pool']:.0f} %, "
          f"dask {100 * efficiency['dask']:.0f} %")
    print(f"one core: {per_core_s:.2f} CPU s per sample -> a 10,000-sample study is "
          f"{per_core_s * 1e4 / 3600:.1f} core-hours")
    print(f"robustness.json identical on all four: {identical}")
    load_after = os.getloadavg()[0]
    write_result(args.out, {
        "machine": machine(),
        "load_average_1min": {"before": load_before, "after": load_after},
        "samples": args.samples, "seed": args.seed, "duration_scale": args.duration_scale,
        "controllers": list(controller_names()), "runs": rows, "scaling_efficiency": efficiency,
        "cpu_s_per_sample": per_core_s, "core_hours_per_10000_samples": per_core_s * 1e4 / 3600,
        "identical_results": identical, "nominal_id_call_us": id_us})
    return 0 if identical else 1


if __name__ == "__main__":
    raise SystemExit(main())
