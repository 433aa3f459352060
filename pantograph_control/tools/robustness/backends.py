"""Where the study's tasks run: a local process pool (the default) or a Dask distributed cluster, both as a
:class:`concurrent.futures.Executor`, so :func:`execute` is the one code path (it reruns or records the tasks of
lost workers). A bad cluster raises :class:`StudyError` before any task."""

from __future__ import annotations

import concurrent.futures as cf
import os
import re
from concurrent.futures.process import BrokenProcessPool
from typing import Callable, Sequence

__all__ = ["StudyError", "LocalPool", "DaskCluster", "execute", "batches_of"]

#: New pools a study may start after a local worker process died, before it gives up.
MAX_POOL_RESTARTS = 3


class StudyError(ValueError):
    """The study cannot run as asked (bad arguments, unreachable scheduler, ...); the message says why."""


class LocalPool:
    """Tasks on ``jobs`` local processes (default: every core)."""

    name = "local"

    def __init__(self, jobs: int | None = None):
        jobs = (os.cpu_count() or 1) if jobs is None else jobs
        if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
            raise StudyError(f"--jobs must be an integer >= 1, got {jobs!r}")
        self.jobs = jobs

    def slots(self) -> int:
        return self.jobs

    def executor(self) -> cf.Executor:
        return cf.ProcessPoolExecutor(max_workers=self.jobs)

    def describe(self) -> str:
        return f"local process pool, {self.jobs} process(es)"

    def close(self) -> None:  # each pool is shut down by execute()
        pass


_ADDRESS = re.compile(r"^(tcp|tls|inproc|ucx)://[^:/\s]+(:\d+)?$")


class DaskCluster:
    """Tasks on a running Dask cluster at ``address`` (``tcp://HOST:PORT``); connects (within ``connect_timeout_s``
    [s]) and awaits a first worker (``worker_timeout_s`` [s]) here, so that a bad cluster fails before any work."""

    name = "dask"

    def __init__(self, address: str, connect_timeout_s: float = 10.0, worker_timeout_s: float = 30.0):
        if not isinstance(address, str) or not _ADDRESS.match(address):
            raise StudyError(f"--scheduler must be an address like tcp://HOST:PORT, got {address!r}")
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - installed by requirements/dev.txt
            raise StudyError(f"--scheduler needs dask[distributed] (requirements/dev.txt): {exc}") from None
        self.address = address
        try:
            self.client = Client(address, timeout=f"{connect_timeout_s}s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise StudyError(
                f"cannot reach the Dask scheduler at {address} within {connect_timeout_s:g} s ({exc}); "
                "start one with `dask scheduler --port PORT` and workers with `dask worker tcp://HOST:PORT`"
            ) from None
        try:
            self.client.wait_for_workers(1, timeout=worker_timeout_s)
        except (TimeoutError, OSError):
            self.client.close()
            raise StudyError(
                f"the Dask scheduler at {address} has no worker after {worker_timeout_s:g} s; "
                f"start some with `dask worker {address}`"
            ) from None

    def slots(self) -> int:
        """Worker threads of the cluster now (tasks that run at once)."""
        workers = self.client.scheduler_info(n_workers=-1)["workers"]
        return max(1, sum(int(w.get("nthreads", 1)) for w in workers.values()))

    def executor(self) -> cf.Executor:
        return self.client.get_executor(pure=False)  # each task a fresh submission

    def describe(self) -> str:
        return f"Dask cluster at {self.address}, {self.slots()} worker thread(s)"

    def close(self) -> None:
        """Disconnect from the scheduler (the cluster keeps running)."""
        self.client.close()


def batches_of(samples: Sequence[int], batch_size: int) -> list[tuple[int, ...]]:
    """``samples`` cut into consecutive tasks of ``batch_size`` >= 1 samples (the last may be shorter)."""
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise StudyError(f"batch size must be an integer >= 1, got {batch_size!r}")
    samples = list(samples)
    return [tuple(samples[i:i + batch_size]) for i in range(0, len(samples), batch_size)]


def execute(backend, task: Callable, args: tuple, batches: Sequence[tuple], on_result: Callable,
            on_failure: Callable) -> None:
    """Run ``task(*args, batch)`` (a module-level function) for every batch on ``backend``, calling here
    ``on_result(batch, result)`` or, if it raised, ``on_failure(batch, reason)``. StudyError after
    :data:`MAX_POOL_RESTARTS` new local pools; a KeyboardInterrupt cancels the pending tasks and is passed on."""
    pending, restarts = list(batches), 0
    while pending:
        executor, broken, finished = backend.executor(), False, False
        try:
            futures = {executor.submit(task, *args, batch): batch for batch in pending}
            for future in cf.as_completed(futures):
                batch = futures[future]
                try:
                    result = future.result()
                except BrokenProcessPool:
                    broken = True
                    break
                except Exception as exc:  # noqa: BLE001 - e.g. distributed's KilledWorker
                    on_failure(batch, f"task failed on the {backend.name} backend: {type(exc).__name__}: {exc}")
                else:
                    on_result(batch, result)
                pending.remove(batch)
            finished = True
        finally:
            # After an interruption, do not wait for the tasks still running: cancel them.
            if isinstance(executor, cf.ProcessPoolExecutor):
                executor.shutdown(wait=finished, cancel_futures=True)
            else:
                executor.shutdown(wait=False)
        if broken:
            restarts += 1
            if restarts > MAX_POOL_RESTARTS:
                raise StudyError(f"local worker processes died {restarts} times; "
                                 f"{sum(len(b) for b in pending)} sample(s) not run (--resume completes them)")
