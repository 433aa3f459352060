"""Child processes in their own session, output prefixed, stopped by SIGINT on the pid (a node shuts rclpy down,
``nodes.runtime.run_node``), then SIGTERM and SIGKILL on the whole group after each grace period."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, Sequence


def child_environment() -> dict[str, str]:
    """This process's environment for a child node: unbuffered output, and this source tree first on
    ``PYTHONPATH`` so that a checkout runs without an install."""
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


class ManagedProcess:
    """A child in its own session; its output lines kept in :attr:`lines`, prefixed with ``name`` on ``output``
    (None: not shown) and appended raw to ``log_path``; a staged :meth:`stop`."""

    def __init__(self, name: str, command: Sequence[str], env: dict | None = None,
                 output: IO | None = sys.stdout, log_path: str | os.PathLike | None = None):
        self.name = name
        self.command = list(command)
        self.lines: list[str] = []
        self._output = output
        self._log = open(log_path, "a", encoding="utf-8") if log_path else None
        # Own session: Ctrl-C in a terminal goes to the launcher only, which stops the children in
        # order, and the whole group can be killed as a last resort. A non-interactive shell starts
        # background jobs with SIGINT ignored, which survives exec: preexec restores the default.
        self.process = subprocess.Popen(self.command, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True, bufsize=1, start_new_session=True,
                                        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        self.pid = self.pgid = self.process.pid  # a new session's leader: pgid == pid
        self._reader = threading.Thread(target=self._pump, name=f"{name}-output", daemon=True)
        self._reader.start()

    def _pump(self) -> None:
        for line in self.process.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            if len(self.lines) > 5000:
                del self.lines[:2500]
            if self._log is not None:
                self._log.write(line + "\n")
                self._log.flush()
            if self._output is not None:  # one write per line: the lines of two children never interleave
                self._output.write(f"[{self.name}] {line}\n")
                self._output.flush()

    def poll(self) -> int | None:
        """Exit code, or None while running."""
        return self.process.poll()

    def interrupt(self) -> None:
        """Send SIGINT to the process itself (not its group): the node shuts down cleanly."""
        if self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGINT)

    def _signal_group(self, sig: int) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pgid, sig)

    def wait(self, timeout: float | None = None) -> int | None:
        """Wait for the exit; None on timeout."""
        with contextlib.suppress(subprocess.TimeoutExpired):
            return self.process.wait(timeout)
        return None

    def stop(self, grace_s: float = 5.0) -> int:
        """SIGINT, then SIGTERM and SIGKILL to the group after ``grace_s`` each; returns the exit code."""
        self.interrupt()
        code = self.wait(grace_s)
        for sig in (signal.SIGTERM, signal.SIGKILL):
            if code is None:
                self._signal_group(sig)
                code = self.wait(grace_s)
        self._signal_group(signal.SIGKILL)  # children the node may have started stay in its group: clear them too
        self._reader.join(timeout=1.0)
        if self.process.stdout is not None:
            self.process.stdout.close()
        if self._log is not None:
            self._log.close()
            self._log = None
        return code if code is not None else -signal.SIGKILL

    def group_alive(self) -> bool:
        """True if any process of its group still exists."""
        try:
            os.killpg(self.pgid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:  # it exists, not ours to signal
            pass
        return True


def stop_all(processes: Sequence[ManagedProcess], grace_s: float = 5.0) -> dict[str, int]:
    """Stop every process: SIGINT to all first (so they stop together), then escalate per process."""
    for p in processes:
        p.interrupt()
    deadline = time.monotonic() + grace_s
    for p in processes:
        p.wait(max(0.0, deadline - time.monotonic()))
    return {p.name: p.stop(grace_s) for p in processes}
