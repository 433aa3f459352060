"""``pantograph_launch``: start the plant, controller and trajectory nodes as processes.

A stand-in for ``ros2 launch pantograph_control pantograph.launch.py`` that
works from a plain virtual environment (no ``launch``/``launch_ros``, no
sourced workspace, no entry points needed): each node is started with
``python -m <module> --ros-args --params-file <yaml> ...``, its output is
prefixed with the node's name, and all three are shut down cleanly on Ctrl-C,
on SIGTERM, when one of them exits, or after ``--duration`` seconds.

Clean shutdown: each child runs in its own session (so a terminal's Ctrl-C
reaches only this launcher, which then stops the children in order) and gets
SIGINT on its pid (the node finishes its current callback, leaves its spin
loop, destroys itself and shuts rclpy down; see
``pantograph_control.nodes.runtime.run_node``); a child still alive
after ``--grace`` seconds gets SIGTERM, then SIGKILL, on its whole process
group.

Layouts: three processes, one node each (the default), or ``--composed``: one
process (``pantograph_composed``, :mod:`pantograph_control.nodes.composed`) with
the three nodes on one executor, under the same names, topics, parameters and
services.

Time and namespaces: in lockstep the controller and trajectory nodes get
``use_sim_time: true`` and run on the plant's ``/clock``; the plant keeps
``use_sim_time: false`` (it is the clock source, it stamps its own simulated
time). ``--namespace <ns>`` also remaps ``/clock`` and ``/diagnostics`` to
``/<ns>/clock`` and ``/<ns>/diagnostics``, so instances in different namespaces
share one domain without sharing a clock. The same rules serve
``launch/pantograph.launch.py`` (:func:`node_overrides`, :func:`instance_remappings`).

End of a run: each node prints a run summary line at its stop (states unanswered, tracking error,
brake engagements, refused commands, gain switches, overloads); the launcher sums them up in a few
aligned lines (:mod:`pantograph_control.core.run_summary`: what ran, for how long, max and RMS
tracking error, unanswered states, brake engagements, refused commands, where the bag and report
are: ``--record DIR`` records the run into ``DIR/bag`` and reports it into ``DIR/report``) and ends
with one line: ``run OK`` or ``DEGRADED run`` with the nodes' reason. A node
process whose loop was overloaded during the run exits with
:data:`~pantograph_control.core.loop_health.DEGRADED_EXIT_CODE` (3), and so does the launcher
(a node that exits by itself with another code first, such as 1 for a configuration refused at
start-up, gives its code and its reason in the last line: not the signal codes of the nodes
stopped after it). Bad arguments (a controller or trajectory not registered, a duration <= 0,
a namespace ROS refuses) exit 2 before any node starts; a parameter file refused by
:func:`~pantograph_control.core.settings.check_parameter_file` exits 1.

Example::

    pantograph_launch --clock-mode lockstep --controller ffopid --trajectory sine_20 --duration 5
    pantograph_launch --composed --namespace arm2
    pantograph_launch --check      # first, on a new machine: does 1 kHz hold here, and how to run
    pantograph_launch --clock-mode lockstep --view        # and the Foxglove live view (docs/view.md)
    pantograph_launch --clock-mode lockstep --duration 5 --record out/run   # bag and report in out/run
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import IO, Mapping, Sequence

__all__ = ["NODE_MODULES", "NODE_NAMES", "COMPOSED_MODULE", "VIEW_MODULE", "view_command", "SIM_TIME_NODES", "GLOBAL_TOPICS",
           "node_overrides", "instance_remappings", "write_node_overrides", "node_command",
           "composed_command", "ManagedProcess", "stop_all", "run_report", "RunRecording", "first_failure", "main"]

#: The three nodes, by short name: the module run with ``python -m``.
NODE_MODULES = {
    "plant": "pantograph_control.nodes.plant_node",
    "controller": "pantograph_control.nodes.controller_node",
    "trajectory": "pantograph_control.nodes.trajectory_node",
}
#: The Foxglove live view (``pantograph_launch --view``; docs/view.md), started after the three nodes.
VIEW_MODULE = "pantograph_control.nodes.view_node"
#: ROS node name of each node (what ``ros2 node list`` shows, and the key of node-specific parameters).
NODE_NAMES = {"plant": "plant_node", "controller": "controller_node", "trajectory": "trajectory_node"}
#: The composed deployment: the three nodes in one process (``pantograph_composed``).
COMPOSED_MODULE = "pantograph_control.nodes.composed"
#: Nodes that run on the plant's ``/clock`` in lockstep (``use_sim_time: true``). Not the plant:
#: it publishes ``/clock`` and stamps its own simulated time, so it must not take time from it.
SIM_TIME_NODES = ("controller", "trajectory")
#: Absolute topics of the nodes that a namespaced instance remaps into its namespace.
GLOBAL_TOPICS = ("/clock", "/diagnostics")


def node_overrides(clock_mode: str, *, clock_mode_override: str | None = None, controller: str | None = None,
                   trajectory: str | None = None) -> dict[str, dict]:
    """Parameter overrides of each node, applied after the parameter files.

    Parameters
    ----------
    clock_mode : str
        The clock mode the nodes will run in (the override, else the file's):
        ``"lockstep"`` adds ``use_sim_time: true`` to :data:`SIM_TIME_NODES`.
    clock_mode_override, controller, trajectory : str, optional
        ``clock_mode`` of all nodes, ``controller.type`` (controller), ``trajectory.name``
        (trajectory and plant: the plant starts at the trajectory's start point); only
        what is given is overridden.

    Returns
    -------
    dict
        ``{"plant": {...}, "controller": {...}, "trajectory": {...}}``.
    """
    common = {"clock_mode": clock_mode_override} if clock_mode_override else {}
    overrides = {name: dict(common) for name in NODE_MODULES}
    if controller:
        overrides["controller"]["controller.type"] = controller
    if trajectory:
        overrides["trajectory"]["trajectory.name"] = trajectory
        overrides["plant"]["trajectory.name"] = trajectory
    if clock_mode == "lockstep":
        for name in SIM_TIME_NODES:
            overrides[name]["use_sim_time"] = True
    return overrides


def instance_remappings(namespace: str | None) -> list[tuple[str, str]]:
    """``(from, to)`` remappings that put :data:`GLOBAL_TOPICS` inside ``namespace`` (none if not given)."""
    if not namespace or not namespace.strip("/"):
        return []
    prefix = "/" + namespace.strip("/")
    return [(topic, prefix + topic) for topic in GLOBAL_TOPICS]


def write_node_overrides(path: str | os.PathLike, overrides: Mapping[str, Mapping[str, object]]) -> Path:
    """Write per-node overrides as a ROS parameter file keyed by node name (``/**/plant_node:``).

    How one process with several nodes (the composed deployment) gets parameters for one node
    only: ``-p`` on its command line would reach all of them. Returns ``path``.
    """
    import yaml

    document = {f"/**/{NODE_NAMES[name]}": {"ros__parameters": dict(values)}
                for name, values in overrides.items() if values}
    path = Path(path)
    path.write_text(yaml.safe_dump(document, sort_keys=False), encoding="utf-8")
    return path


def _ros_arguments(params_file, parameters: Mapping | None, namespace: str | None) -> list[str]:
    """``--ros-args`` of a node process: parameter files, ``-p`` overrides, namespace and remappings."""
    arguments = ["--ros-args"]
    files = [] if params_file is None else [params_file] if isinstance(params_file, (str, os.PathLike)) else params_file
    for path in files:
        arguments += ["--params-file", str(path)]
    for key, value in (parameters or {}).items():
        if isinstance(value, bool):
            value = "true" if value else "false"
        arguments += ["-p", f"{key}:={value}"]
    if namespace and namespace.strip("/"):
        arguments += ["-r", f"__ns:=/{namespace.strip('/')}"]
    for source, target in instance_remappings(namespace):
        arguments += ["-r", f"{source}:={target}"]
    return arguments


def node_command(
    name: str,
    params_file: str | os.PathLike | None = None,
    parameters: dict | None = None,
    namespace: str | None = None,
    python: str = sys.executable,
) -> list[str]:
    """Command line of one node: ``python -m <module> --ros-args ...``.

    Parameters
    ----------
    name : str
        ``"plant"``, ``"controller"`` or ``"trajectory"``.
    params_file : path or sequence of paths, optional
        ROS parameter YAML file(s), each given with ``--params-file`` (later files win).
    parameters : dict, optional
        Extra ``-p name:=value`` overrides (applied after the file).
    namespace : str, optional
        Node namespace (``-r __ns:=/<namespace>``, and :func:`instance_remappings`);
        default: the nodes' own (``/pantograph``) with ``/clock`` and ``/diagnostics`` global.
    """
    return [python, "-m", NODE_MODULES[name], *_ros_arguments(params_file, parameters, namespace)]


def composed_command(
    params_file: str | os.PathLike | Sequence | None = None,
    overrides_file: str | os.PathLike | None = None,
    namespace: str | None = None,
    python: str = sys.executable,
) -> list[str]:
    """Command line of the composed deployment: the three nodes in one process.

    ``overrides_file`` (from :func:`write_node_overrides`) comes after the parameter files,
    so its node-specific values win; ``namespace`` as in :func:`node_command`.
    """
    files = [] if params_file is None else [params_file] if isinstance(params_file, (str, os.PathLike)) else list(params_file)
    if overrides_file is not None:
        files.append(overrides_file)
    return [python, "-m", COMPOSED_MODULE, *_ros_arguments(files, None, namespace)]


def view_command(params_file=None, namespace: str | None = None, python: str = sys.executable) -> list[str]:
    """Command line of the live view (``pantograph_view``): the same parameter files and namespace as the nodes."""
    return [python, "-m", VIEW_MODULE, *_ros_arguments(params_file, None, namespace)]


class ManagedProcess:
    """One child process in its own session, with prefixed output and a staged stop.

    Parameters
    ----------
    name : str
        Prefix of its output lines.
    command : list of str
    env : dict, optional
        Environment (default: this process's).
    output : file, optional
        Where prefixed lines go (default ``sys.stdout``); None to discard.
    log_path : path, optional
        Also append the raw output to this file.
    """

    def __init__(self, name: str, command: Sequence[str], env: dict | None = None,
                 output: IO | None = sys.stdout, log_path: str | os.PathLike | None = None):
        self.name = name
        self.command = list(command)
        self.lines: list[str] = []
        self._output = output
        self._log = open(log_path, "a", encoding="utf-8") if log_path else None
        self.process = subprocess.Popen(
            self.command,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            # Own session: Ctrl-C in a terminal goes to the launcher only, which stops the
            # children in order; and the whole group can be killed as a last resort.
            start_new_session=True,
            # A non-interactive shell starts background jobs with SIGINT ignored, and an ignored
            # disposition survives exec: restore the default so SIGINT stops the node cleanly.
            preexec_fn=_default_sigint,
        )
        self.pgid = self.process.pid  # a new session's leader: pgid == pid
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

    @property
    def pid(self) -> int:
        """Process id."""
        return self.process.pid

    def poll(self) -> int | None:
        """Exit code, or None while running."""
        return self.process.poll()

    def interrupt(self) -> None:
        """Send SIGINT to the process itself (not its group): the node shuts down cleanly."""
        if self.process.poll() is None:
            try:
                os.kill(self.process.pid, signal.SIGINT)
            except ProcessLookupError:
                pass

    def _signal_group(self, sig: int) -> None:
        try:
            os.killpg(self.pgid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def wait(self, timeout: float | None = None) -> int | None:
        """Wait for the exit; None on timeout."""
        try:
            return self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, grace_s: float = 5.0) -> int:
        """SIGINT, then SIGTERM and SIGKILL to the group after ``grace_s`` each; returns the exit code."""
        self.interrupt()
        code = self.wait(grace_s)
        if code is None:
            self._signal_group(signal.SIGTERM)
            code = self.wait(grace_s)
        if code is None:
            self._signal_group(signal.SIGKILL)
            code = self.wait(grace_s)
        # Children the node may have started stay in its group: clear them too.
        self._signal_group(signal.SIGKILL)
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
        except PermissionError:
            return True
        return True


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def stop_all(processes: Sequence[ManagedProcess], grace_s: float = 5.0) -> dict[str, int]:
    """Stop every process: SIGINT to all first (so they stop together), then escalate per process."""
    for p in processes:
        p.interrupt()
    deadline = time.monotonic() + grace_s
    for p in processes:
        p.wait(max(0.0, deadline - time.monotonic()))
    return {p.name: p.stop(grace_s) for p in processes}


def run_report(processes: Sequence["ManagedProcess"], codes: Mapping[str, int], what: str,
               elapsed_s: float, *, lockstep: bool = False, bag: str | None = None,
               report: str | None = None, own_exits: Mapping[str, int] | None = None) -> tuple[list[str], int]:
    """The launcher's closing lines and its exit code, from the nodes' exit codes and run summaries.

    First the summary (:func:`~pantograph_control.core.run_summary.launch_summary`: what ran, for
    how long, max and RMS tracking error, unanswered states, brake engagements, refused commands,
    where the bag and report are); the last line says ``run OK`` or ``DEGRADED run`` (a node exited
    with DEGRADED_EXIT_CODE: its loop was overloaded during the run), with the reason of the nodes'
    summaries. A node that exited by itself (``own_exits``, :func:`first_failure`) ends it instead
    with ``FAILED run``, its code and its reason: not the signal codes of the nodes stopped after it.
    """
    from pantograph_control.core.loop_health import DEGRADED_EXIT_CODE, OVERLOAD_ADVICE, RUN_SUMMARY
    from pantograph_control.core.run_summary import launch_summary, parse_summaries

    node_lines = [line for process in processes for line in getattr(process, "lines", ()) if RUN_SUMMARY in line]
    lines = launch_summary(parse_summaries(node_lines, RUN_SUMMARY), what, elapsed_s, lockstep, bag, report)
    reasons = []
    for line in node_lines:
        if "OVERLOADED" in line:
            node = line.split(RUN_SUMMARY, 1)[0].strip().rstrip(":")
            reasons.append(f"{node}: {line.split('last: ', 1)[-1].strip()}")
    code = max((abs(c) for c in codes.values()), default=0)
    degraded = [name for name, c in codes.items() if c == DEGRADED_EXIT_CODE]
    if degraded:
        because = "; ".join(reasons) or "see the nodes' diagnostics"
        lines.append(f"[pantograph_launch] DEGRADED run (exit code {code}): {', '.join(degraded)} could not hold "
                     f"the loop's rate: {because}. What to do: {OVERLOAD_ADVICE}")
    failure = first_failure(processes, own_exits) if own_exits else None
    if failure is not None:
        name, code, why = failure
        lines.append(f"[pantograph_launch] FAILED run (exit code {code}): {name} exited by itself: {why}")
    elif not degraded:
        lines.append("[pantograph_launch] run OK: every loop held its rate" if code == 0
                     else f"[pantograph_launch] FAILED run (exit code {code})")
    return lines, code


class RunRecording:
    """``pantograph_launch --record DIR``: the run recorded into ``DIR/bag``, reported into ``DIR/report``.

    The package's recorder (:class:`~pantograph_control.tools.recording.BagRecorder`, in this
    process) subscribes to the instance's topics with the nodes' QoS before any node starts. In
    lockstep with one process per node, each node starts only once the recorder has matched the
    publishers of the one before (as ``pantograph_experiment demo``): lockstep runs at once, and a
    sample published before its reader matched is never delivered, so the bag has no gap. After the
    stop, ``pantograph_report`` writes the report of the bag.

    Parameters
    ----------
    out_dir : path
        Created if missing; ``out_dir/bag`` must not exist yet.
    clock_mode : str
    namespace : str, optional
        The nodes' namespace (default ``/pantograph``).
    params_file : path
        The run's first parameter file (copied into the bag).
    """

    #: Publishers the recorder must have matched before the next node starts, the last one's before
    #: ``--duration`` counts (lockstep, three processes: nothing of the run is left out of the bag).
    READY_TOPICS = {"plant": ("joint_states", "end_effector", "/clock"),
                    "controller": ("force_command", "desired_end_effector", "actual_end_effector", "tracking_error"),
                    "trajectory": ("trajectory",)}

    def __init__(self, out_dir, clock_mode: str, namespace: str | None, params_file, title: str):
        from pantograph_control.tools.recording import BagRecorder, architecture_subscriptions, instance_topics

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
                                    known_topics=known, custom_data={"pantograph.clock_mode": clock_mode})
        self.stats = None

    def start(self) -> None:
        """Start recording (before the first node)."""
        self.recorder.start()

    def wait_ready(self, name: str, process: "ManagedProcess", timeout_s: float = 30.0) -> None:
        """Lockstep: wait until the recorder has matched the publishers of node ``name`` (or it exited)."""
        from pantograph_control.tools.recording import instance_topics, resolve_topics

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
        self.stats = self.recorder.stop()
        bag = f"{self.bag} ({self.stats.total} messages)"
        from pantograph_control.tools.report import main as report_main

        try:
            status = report_main([str(self.bag), "--out", str(self.report_dir), "--namespace", self.namespace,
                                  "--title", self.title])
        except Exception as exc:  # noqa: BLE001 - the summary says why, the bag is kept
            return bag, f"not written: {type(exc).__name__}: {exc}"
        if status:
            return bag, f"not written (pantograph_report exit code {status}, its reason above)"
        return bag, str(self.report_dir / "report.md")


def _positive_seconds(text: str) -> float:
    """``--duration``: a finite number of seconds > 0."""
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds; expected e.g. 12 or 0.5") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text} s: expected a duration > 0 s (leave it out to run until Ctrl-C)")
    return value


def _namespace(text: str) -> str:
    """``--namespace``: a ROS namespace (rclpy's rules), leading and trailing '/' optional."""
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace

    if text.strip("/"):
        try:
            validate_namespace("/" + text.strip("/"))
        except InvalidNamespaceException as exc:
            why = str(exc).splitlines()[0].replace("Invalid namespace: ", "").rstrip(":")
            raise argparse.ArgumentTypeError(f"{text!r} is not a ROS namespace: {why}; expected names of letters, "
                                             "digits and '_' (not starting with a digit) separated by '/', "
                                             "e.g. arm2 or /lab/arm2") from None
    return text


def first_failure(processes: Sequence["ManagedProcess"], own_exits: Mapping[str, int]) -> tuple | None:
    """``(name, exit code, reason)`` of the first node that exited by itself with a non-zero code, or None.

    ``own_exits`` are the codes of the processes found exited before the launcher
    stopped the others (a node that refused its configuration exits 1 at
    start-up); the reason is its last output line naming a node (``node: why``),
    else its last line.
    """
    for process in processes:
        code = own_exits.get(process.name)
        if code:
            said = [line.strip() for line in getattr(process, "lines", ()) if line.strip()]
            named = [line for line in said if line.split(":", 1)[0].strip().endswith("_node")]
            why = (named or said or [f"no output (exit code {code})"])[-1]
            return process.name, code, why
    return None


def _parser() -> argparse.ArgumentParser:
    from pantograph_control.core.controllers import CONTROLLERS
    from pantograph_control.core.trajectories import TRAJECTORIES

    parser = argparse.ArgumentParser(
        prog="pantograph_launch",
        description="Start the plant, controller and trajectory nodes (as `ros2 launch` would) "
                    "and stop them cleanly on Ctrl-C or after --duration.",
    )
    parser.add_argument("--params-file", action="append", default=None,
                        help="ROS parameter YAML (default: the package's config/pantograph.yaml); "
                             "repeat to layer files, later ones win")
    parser.add_argument("--no-realtime-gains", action="store_true",
                        help="in real time, do not add the layout's overlay (config/realtime.yaml, with --composed "
                             "config/realtime_composed.yaml: gains for its loop delay, docs/tuning.md) after the "
                             "parameter files")
    parser.add_argument("--duration", type=_positive_seconds, default=None,
                        help="stop after this many seconds of wall time (default: run until Ctrl-C)")
    parser.add_argument("--clock-mode", choices=("realtime", "lockstep"), default=None,
                        help="clock mode of all three nodes (default: the file's or 'realtime')")
    parser.add_argument("--controller", default=None, choices=CONTROLLERS.names(),
                        help="controller.type (default: the file's)")
    parser.add_argument("--trajectory", default=None, choices=TRAJECTORIES.names(),
                        help="trajectory.name (default: the file's)")
    parser.add_argument("--namespace", default=None, type=_namespace,
                        help="namespace of the nodes, also of their /clock and /diagnostics "
                             "(default: pantograph, with /clock and /diagnostics global)")
    parser.add_argument("--composed", action="store_true",
                        help="run the three nodes in one process on one executor (pantograph_composed) "
                             "instead of one process each")
    parser.add_argument("--view", action="store_true",
                        help="also start the Foxglove live view (pantograph_view, docs/view.md): "
                             "ws://127.0.0.1:8765 by default (the view section of the parameter file)")
    parser.add_argument("--grace", type=float, default=5.0, help="seconds between SIGINT, SIGTERM and SIGKILL")
    parser.add_argument("--log-dir", default=None, help="also write each node's raw output to <dir>/<node>.log")
    parser.add_argument("--record", metavar="DIR", default=None,
                        help="record the run with the package's recorder into DIR/bag (rosbag2, MCAP) and write "
                             "its report (pantograph_report) into DIR/report; the summary says where")
    parser.add_argument("--check", action="store_true",
                        help="start no node: time this machine's real-time hot path per layout and rate (about 10 s), "
                             "say whether 1 kHz holds and what to run (pantograph_control.tools.selfcheck); exit 0 "
                             "if some layout holds 1 kHz, 1 if none does")
    parser.add_argument("--check-seconds", type=float, default=10.0, help="with --check: about how long to time [s]")
    return parser


def realtime_overlay(composed: bool) -> str:
    """The real-time overlay of a layout: its gains for the loop delay that layout measured (docs/tuning.md)."""
    return "config/realtime_composed.yaml" if composed else "config/realtime.yaml"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pantograph_launch``; returns the exit code of the run (:func:`run_report`, :func:`first_failure`)."""
    args = _parser().parse_args(argv)
    if args.check:
        from pantograph_control.tools.selfcheck import main as check

        return check(["--check-seconds", str(args.check_seconds)])

    from pantograph_control.core.schema import ConfigError
    from pantograph_control.core.settings import check_parameter_file, find_share_file, read_parameter_file

    params_files = [Path(f) for f in args.params_file] if args.params_file else [find_share_file("config/pantograph.yaml")]
    for path in params_files:
        if not path.is_file():
            print(f"pantograph_launch: no such parameter file: {path}", file=sys.stderr)
            return 2
    try:
        file_clock_mode = read_parameter_file(params_files[0]).get("clock_mode", "realtime")
        for path in params_files:  # every key of every section known and valid, before any node starts
            check_parameter_file(path)
    except ConfigError as exc:  # a configuration refused before any node starts: 1, as a node's refusal
        print(f"pantograph_launch: configuration refused, no node started: {exc}", file=sys.stderr)
        return 1
    clock_mode = args.clock_mode or file_clock_mode
    if clock_mode == "realtime" and not args.no_realtime_gains:
        # The shipped gains assume a one-period loop delay (lockstep); real time over DDS on a
        # shared machine sees several periods, so layer the gains designed for the layout's delay.
        params_files.append(find_share_file(realtime_overlay(args.composed)))
        print(f"pantograph_launch: real time: adding {params_files[-1]} (--no-realtime-gains to keep the file's gains)")
    per_node = node_overrides(clock_mode, clock_mode_override=args.clock_mode, controller=args.controller,
                              trajectory=args.trajectory)
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    # Make the package importable by `python -m` from a source checkout too.
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")

    # A terminal's Ctrl-C raises KeyboardInterrupt here, even if our parent ignored SIGINT;
    # SIGTERM (e.g. from a supervisor) is handled the same way.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))

    processes: list[ManagedProcess] = []
    own_exits: dict[str, int] = {}  # the nodes that exited by themselves, before the launcher stopped any
    reason = "a node exited"
    started = time.monotonic()
    scratch = tempfile.TemporaryDirectory(prefix="pantograph_launch_")
    if args.composed:
        overrides = write_node_overrides(Path(scratch.name) / "node_overrides.yaml", per_node)
        commands = {"composed": composed_command(params_files, overrides, args.namespace)}
    else:
        commands = {name: node_command(name, params_files, per_node[name], args.namespace) for name in NODE_MODULES}
    if args.view:
        commands["view"] = view_command(params_files, args.namespace)
    what = (f"{'composed (one process)' if args.composed else 'three processes'}, {clock_mode}, "
            f"controller {args.controller or 'of the file'}, trajectory {args.trajectory or 'of the file'}"
            + (", live view" if args.view else ""))
    recording = None
    try:
        if args.record:
            try:
                recording = RunRecording(args.record, clock_mode, args.namespace, params_files[0], what)
            except FileExistsError as exc:
                print(f"pantograph_launch: {exc}", file=sys.stderr)
                return 2
            recording.start()
            print(f"pantograph_launch: recording into {recording.bag}", flush=True)
        for name, command in commands.items():
            log = Path(args.log_dir) / f"{name}.log" if args.log_dir else None
            if log is not None:
                log.parent.mkdir(parents=True, exist_ok=True)
            processes.append(ManagedProcess(name, command, env=env, log_path=log))
            if recording is not None:
                recording.wait_ready(name, processes[-1])
        started = time.monotonic()
        deadline = None if args.duration is None else started + args.duration
        while True:
            own_exits = {p.name: p.poll() for p in processes if p.poll() is not None}
            if own_exits:
                break
            if deadline is not None and time.monotonic() >= deadline:
                reason = f"duration of {args.duration} s elapsed"
                break
            time.sleep(0.05)
    except KeyboardInterrupt:
        reason = "interrupted"
    finally:
        # Ignore further Ctrl-C while stopping, so the shutdown itself is not cut short.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        elapsed_s = time.monotonic() - started
        if recording is not None:
            recording.snapshot_parameters()
        codes = stop_all(processes, args.grace)
        bag = report = None
        if recording is not None:
            bag, report = recording.close()
        signal.signal(signal.SIGINT, signal.default_int_handler)
        scratch.cleanup()
    summary = ", ".join(f"{name}: {code}" for name, code in codes.items())
    print(f"[pantograph_launch] stopped ({reason}); exit codes {summary}", flush=True)
    lines, code = run_report(processes, codes, what, elapsed_s, lockstep=clock_mode == "lockstep", bag=bag,
                             report=report, own_exits=own_exits)
    print("\n".join(lines), flush=True)
    # SIGINT-terminated nodes that shut down cleanly exit 0; a degraded run 3; anything else is reported.
    return code


if __name__ == "__main__":
    sys.exit(main())
