"""``pantograph_launch --record DIR``: the run recorded into ``DIR/bag`` and reported into ``DIR/report``."""

from __future__ import annotations

import time
from pathlib import Path

from pantograph_control.tools.recording.recorder import BagRecorder
from pantograph_control.tools.recording.topics import architecture_subscriptions, instance_topics, resolve_topics


class RunRecording:
    """The recorder (in this process) subscribes before any node starts; in lockstep each node starts once it
    has matched the publishers of the one before (:meth:`wait_ready`: earlier samples are never delivered).

    ``out_dir`` is created if missing (``out_dir/bag`` must not exist); ``params_file``: the run's first
    file (copied into the bag); ``period_s``: the control period [s] of all its files.
    """

    #: Publishers the recorder must have matched (lockstep) before the next node starts or ``--duration`` counts.
    READY_TOPICS = {"plant": ("joint_states", "end_effector", "/clock"),
                    "controller": ("force_command", "desired_end_effector", "actual_end_effector", "tracking_error"),
                    "trajectory": ("trajectory",)}

    def __init__(self, out_dir, clock_mode: str, namespace: str | None, params_file, title: str,
                 period_s: float | None = None):
        self.out = Path(out_dir)
        self.bag = self.out / "bag"
        self.report_dir = self.out / "report"
        if self.bag.exists():
            raise FileExistsError(f"{self.bag} exists already: give --record a new directory")
        self.out.mkdir(parents=True, exist_ok=True)
        self.namespace = "/" + (namespace or "pantograph").strip("/")
        self.title = title
        topics, known = instance_topics(self.namespace, architecture_subscriptions(clock_mode))
        self.lockstep = clock_mode == "lockstep"
        self.recorder = BagRecorder(self.bag, topics, namespace=self.namespace, params_file=params_file,
                                    known_topics=known, custom_data={"pantograph.clock_mode": clock_mode},
                                    period_s=period_s)

    def wait_ready(self, name: str, process, timeout_s: float = 30.0) -> None:
        """Lockstep: wait until the recorder has matched the publishers of node ``name`` (or it exited)."""
        topics = resolve_topics(instance_topics(self.namespace, topics=self.READY_TOPICS.get(name, ()))[0],
                                self.namespace)
        deadline = time.monotonic() + timeout_s
        while self.lockstep and not all(self.recorder.matched_publishers(t) > 0 for t in topics):
            if process.poll() is not None or time.monotonic() > deadline:
                return
            time.sleep(0.02)

    def snapshot_parameters(self) -> None:
        """The nodes' parameters into the bag (call while they still run)."""
        try:
            self.recorder.snapshot_parameters(timeout_s=2.0)
        except Exception:  # noqa: BLE001 - the bag matters more than its parameter snapshot
            pass

    def close(self) -> tuple[str, str]:
        """Close the bag and write the report; ``(bag line, report line)`` of the summary."""
        bag = f"{self.bag} ({self.recorder.stop().total} messages)"
        from pantograph_control.tools.report.cli import main as report_main

        try:
            status = report_main([str(self.bag), "--out", str(self.report_dir), "--namespace", self.namespace,
                                  "--title", self.title])
        except Exception as exc:  # noqa: BLE001 - the summary says why, the bag is kept
            return bag, f"not written: {type(exc).__name__}: {exc}"
        if status:
            return bag, f"not written (pantograph_report exit code {status}, its reason above)"
        return bag, str(self.report_dir / "report.md")
