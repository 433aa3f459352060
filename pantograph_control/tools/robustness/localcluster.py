"""A real Dask cluster on this host for the tests and the bench: ``dask scheduler`` + ``dask worker`` processes
as on a real cluster's hosts (docs/reproducing.md), each worker in its own process group, killed like a lost host."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["LocalDaskProcesses"]

#: The tree this copy of the package is imported from, put first on the workers' PYTHONPATH.
PACKAGE_ROOT = Path(__file__).resolve().parents[3]
#: How long the scheduler and each worker may take to start [s].
START_TIMEOUT_S = 90.0


def _signal_group(pid: int, sig: int) -> None:
    try:
        os.killpg(pid, sig)
    except ProcessLookupError:
        pass


class LocalDaskProcesses:
    """``dask scheduler`` and ``workers`` one-thread ``dask worker`` processes on 127.0.0.1 (at ``address``), a
    context manager; output to ``log_dir`` (default: a temporary directory)."""

    def __init__(self, workers: int = 2, log_dir=None):
        self.n_workers = workers
        self._tmp = tempfile.TemporaryDirectory(prefix="pantograph_dask_")
        self.log_dir = Path(log_dir) if log_dir is not None else Path(self._tmp.name)
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:  # a free port
            probe.bind(("127.0.0.1", 0))
            self.port = probe.getsockname()[1]
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.scheduler: subprocess.Popen | None = None
        self.workers: list[subprocess.Popen] = []
        self.env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            p for p in (str(PACKAGE_ROOT), os.environ.get("PYTHONPATH")) if p))

    def _spawn(self, name: str, args: list[str]) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "wb")
        try:
            return subprocess.Popen([sys.executable, "-m", "dask", *args], stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, env=self.env, start_new_session=True)
        finally:
            log.close()

    def log(self, name: str) -> str:
        """The output of ``scheduler`` or ``worker-<i>`` so far."""
        path = self.log_dir / f"{name}.log"
        return path.read_text(errors="replace") if path.is_file() else ""

    def start(self) -> "LocalDaskProcesses":
        """Start the scheduler, then the workers; return once every worker is connected."""
        from distributed import Client

        self.scheduler = self._spawn("scheduler", ["scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                                                   "--no-dashboard"])
        try:
            for i in range(self.n_workers):
                self.add_worker(i)
            with Client(self.address, timeout=f"{START_TIMEOUT_S}s", set_as_default=False) as client:
                client.wait_for_workers(self.n_workers, timeout=START_TIMEOUT_S)
        except BaseException:
            self.stop()
            raise
        return self

    def add_worker(self, i: int) -> subprocess.Popen:
        """Start worker ``i`` (``worker-<i>.log``)."""
        worker = self._spawn(f"worker-{i}", [
            "worker", self.address, "--nthreads", "1", "--no-dashboard", "--memory-limit", "0",
            "--name", f"worker-{i}", "--local-directory", str(Path(self._tmp.name) / f"worker-{i}"),
            "--death-timeout", "60"])
        self.workers.append(worker)
        return worker

    def kill_worker(self, i: int) -> None:
        """SIGKILL worker ``i`` and its nanny (its whole process group), as a lost host."""
        _signal_group(self.workers[i].pid, signal.SIGKILL)
        self.workers[i].wait(timeout=10)

    def stop(self) -> None:
        """Stop every process (SIGTERM to each group, SIGKILL after 10 s), remove the scratch space."""
        processes = [p for p in self.workers + [self.scheduler] if p is not None]
        for p in processes:
            if p.poll() is None:
                _signal_group(p.pid, signal.SIGTERM)
        deadline = time.monotonic() + 10.0
        for p in processes:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal_group(p.pid, signal.SIGKILL)
                p.wait(timeout=10)
        self._tmp.cleanup()

    def __enter__(self) -> "LocalDaskProcesses":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
