"""``pantograph_launch``: the plant, controller and trajectory nodes as processes, by the rules of
launch/pantograph.launch.py (:func:`node_overrides`, :func:`instance_remappings`) from a plain virtual environment.

Each node runs as ``python -m <module> --ros-args ...``, its output prefixed with its name; all stop
(:mod:`.processes`) on Ctrl-C, SIGTERM, when one exits or after ``--duration``. The run ends ``run OK``,
``DEGRADED run`` (exit 3) or ``FAILED run`` (:func:`run_report`); bad arguments exit 2 before any node starts,
a refused parameter file 1. ``pantograph_launch --check`` first, on a new machine: does 1 kHz hold here?
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Mapping, Sequence

from pantograph_control.tools.processes import ManagedProcess, child_environment, stop_all

#: The three nodes, by short name: the module run with ``python -m``.
NODE_MODULES = {name: f"pantograph_control.nodes.{name}_node" for name in ("plant", "controller", "trajectory")}
#: ROS node name of each node (the key of node-specific parameters).
NODE_NAMES = {name: f"{name}_node" for name in NODE_MODULES}
#: The Foxglove live view (``--view``; docs/view.md), started after the three nodes.
VIEW_MODULE = "pantograph_control.nodes.view_node"
#: The three nodes in one process (``pantograph_composed``).
COMPOSED_MODULE = "pantograph_control.nodes.composed"
#: Nodes on the plant's ``/clock`` in lockstep (``use_sim_time``); the plant publishes it.
SIM_TIME_NODES = ("controller", "trajectory")
#: Absolute topics of the nodes that a namespaced instance remaps into its namespace.
GLOBAL_TOPICS = ("/clock", "/diagnostics")


def node_overrides(clock_mode: str, *, clock_mode_override: str | None = None, controller: str | None = None,
                   trajectory: str | None = None) -> dict[str, dict]:
    """``{node: {parameter: value}}`` after the parameter files, only what is given; ``clock_mode`` (the nodes'
    mode) ``"lockstep"`` adds ``use_sim_time`` to :data:`SIM_TIME_NODES`; the plant gets ``trajectory`` too."""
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
    return [(topic, "/" + namespace.strip("/") + topic) for topic in GLOBAL_TOPICS]


def write_node_overrides(path: str | os.PathLike, overrides: Mapping[str, Mapping[str, object]]) -> Path:
    """Write per-node overrides as a ROS parameter file keyed by node name (``/**/plant_node:``); ``path``
    (the composed process's way to give one node a parameter: ``-p`` would reach all three)."""
    import yaml

    document = {f"/**/{NODE_NAMES[name]}": {"ros__parameters": dict(values)}
                for name, values in overrides.items() if values}
    path = Path(path)
    path.write_text(yaml.safe_dump(document, sort_keys=False), encoding="utf-8")
    return path


def _file_list(params_file) -> list:
    """None, one path or a sequence of paths, as a list."""
    if params_file is None or isinstance(params_file, (str, os.PathLike)):
        return [] if params_file is None else [params_file]
    return list(params_file)


def _ros_arguments(params_file, parameters: Mapping | None, namespace: str | None) -> list[str]:
    """``--ros-args`` of a node process: parameter files, ``-p`` overrides, namespace and remappings."""
    arguments = ["--ros-args"]
    for path in _file_list(params_file):
        arguments += ["--params-file", str(path)]
    for key, value in (parameters or {}).items():
        arguments += ["-p", f"{key}:={str(value).lower() if isinstance(value, bool) else value}"]
    if namespace and namespace.strip("/"):
        arguments += ["-r", f"__ns:=/{namespace.strip('/')}"]
    for source, target in instance_remappings(namespace):
        arguments += ["-r", f"{source}:={target}"]
    return arguments


def node_command(name: str, params_file=None, parameters: dict | None = None, namespace: str | None = None) -> list:
    """Command line of node ``name``: the files (later ones win), then ``-p`` overrides and the namespace."""
    return [sys.executable, "-m", NODE_MODULES[name], *_ros_arguments(params_file, parameters, namespace)]


def composed_command(params_file=None, overrides_file=None, namespace: str | None = None) -> list[str]:
    """Command line of the three nodes in one process; ``overrides_file`` (:func:`write_node_overrides`) last."""
    files = _file_list(params_file) + _file_list(overrides_file)
    return [sys.executable, "-m", COMPOSED_MODULE, *_ros_arguments(files, None, namespace)]


def view_command(params_file=None, namespace: str | None = None) -> list[str]:
    """Command line of the live view (``pantograph_view``) with the nodes' files and namespace."""
    return [sys.executable, "-m", VIEW_MODULE, *_ros_arguments(params_file, None, namespace)]


def run_report(processes: Sequence[ManagedProcess], codes: Mapping[str, int], what: str, elapsed_s: float, *,
               lockstep: bool = False, bag: str | None = None, report: str | None = None,
               own_exits: Mapping[str, int] | None = None) -> tuple[list[str], int]:
    """The closing lines and exit code: the nodes' summaries (:func:`~.run_summary.launch_summary`), then
    ``run OK``, ``DEGRADED run`` or ``FAILED run`` of the first of ``own_exits`` (the nodes that exited by
    themselves) with a non-zero code, with its last output line naming a node (``node: why``)."""
    from pantograph_control.core.loop_health import DEGRADED_EXIT_CODE, OVERLOAD_ADVICE, RUN_SUMMARY
    from pantograph_control.core.run_summary import launch_summary, parse_summaries

    node_lines = [line for process in processes for line in getattr(process, "lines", ()) if RUN_SUMMARY in line]
    lines = launch_summary(parse_summaries(node_lines, RUN_SUMMARY), what, elapsed_s, lockstep, bag, report)
    reasons = [f"{line.split(RUN_SUMMARY, 1)[0].strip().rstrip(':')}: {line.split('last: ', 1)[-1].strip()}"
               for line in node_lines if "OVERLOADED" in line]
    code = max((abs(c) for c in codes.values()), default=0)
    degraded = [name for name, c in codes.items() if c == DEGRADED_EXIT_CODE]
    if degraded:
        because = "; ".join(reasons) or "see the nodes' diagnostics"
        lines.append(f"[pantograph_launch] DEGRADED run (exit code {code}): {', '.join(degraded)} could not hold "
                     f"the loop's rate: {because}. What to do: {OVERLOAD_ADVICE}")
    failed = next((p for p in processes if own_exits.get(p.name)), None) if own_exits else None
    if failed is not None:
        code = own_exits[failed.name]
        said = [line.strip() for line in getattr(failed, "lines", ()) if line.strip()]
        named = [line for line in said if line.split(":", 1)[0].strip().endswith("_node")]
        why = (named or said or [f"no output (exit code {code})"])[-1]
        lines.append(f"[pantograph_launch] FAILED run (exit code {code}): {failed.name} exited by itself: {why}")
    elif not degraded:
        lines.append("[pantograph_launch] run OK: every loop held its rate" if code == 0
                     else f"[pantograph_launch] FAILED run (exit code {code})")
    return lines, code


def _seconds(text: str, hint: str = "") -> float:
    """``--grace`` (and ``--duration``): a finite number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds; expected e.g. 12 or 0.5") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text} s: expected a duration > 0 s{hint}")
    return value


def _positive_seconds(text: str) -> float:
    """``--duration``: :func:`_seconds`, whose refusal says how to run without one."""
    return _seconds(text, " (leave it out to run until Ctrl-C)")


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


def _parser() -> argparse.ArgumentParser:
    from pantograph_control.core.controllers import CONTROLLERS
    from pantograph_control.core.trajectories import TRAJECTORIES

    parser = argparse.ArgumentParser(prog="pantograph_launch", description="Start the plant, controller and "
                                     "trajectory nodes (as `ros2 launch` would) and stop them cleanly on Ctrl-C or "
                                     "after --duration.")
    parser.add_argument("--params-file", action="append", help="ROS parameter YAML (default: the package's "
                        "config/pantograph.yaml); repeat to layer files, later ones win")
    parser.add_argument("--no-realtime-gains", action="store_true",
                        help="in real time, do not add the layout's overlay (config/realtime.yaml, with --composed "
                             "config/realtime_composed.yaml: gains for its loop delay, docs/tuning.md) after the "
                             "parameter files")
    parser.add_argument("--duration", type=_positive_seconds,
                        help="stop after this many seconds of wall time (default: run until Ctrl-C)")
    parser.add_argument("--clock-mode", choices=("realtime", "lockstep"),
                        help="clock mode of all three nodes (default: the file's or 'realtime')")
    parser.add_argument("--controller", choices=CONTROLLERS.names(), help="controller.type (default: the file's)")
    parser.add_argument("--trajectory", choices=TRAJECTORIES.names(), help="trajectory.name (default: the file's)")
    parser.add_argument("--namespace", type=_namespace, help="namespace of the nodes, also of their /clock and "
                        "/diagnostics (default: pantograph, with /clock and /diagnostics global)")
    parser.add_argument("--composed", action="store_true", help="run the three nodes in one process on one "
                        "executor (pantograph_composed) instead of one process each")
    parser.add_argument("--view", action="store_true", help="also start the Foxglove live view (pantograph_view, "
                        "docs/view.md): ws://127.0.0.1:8765 by default (the view section of the parameter file)")
    parser.add_argument("--grace", type=_seconds, default=5.0,
                        help="seconds between SIGINT, SIGTERM and SIGKILL (default: 5)")
    parser.add_argument("--log-dir", help="also write each node's raw output to <dir>/<node>.log")
    parser.add_argument("--record", metavar="DIR", help="record the run with the package's recorder into DIR/bag "
                        "(rosbag2, MCAP) and write its report (pantograph_report) into DIR/report; the summary "
                        "says where")
    parser.add_argument("--check", action="store_true",
                        help="start no node: time this machine's real-time hot path per layout and rate (about 10 s), "
                             "say whether 1 kHz holds and what to run (pantograph_control.tools.selfcheck); exit 0 "
                             "if some layout holds 1 kHz, 1 if none does")
    parser.add_argument("--check-seconds", type=float, default=10.0, help="with --check: about how long to time [s]")
    return parser


def realtime_overlay(composed: bool) -> str:
    """The real-time overlay of a layout: its gains for the loop delay that layout measured (docs/tuning.md)."""
    from pantograph_control.tools.realtime_overlays import overlay_path

    return overlay_path("composed" if composed else "processes")


def _parameter_files(args) -> tuple[list, str, float] | int:
    """``(parameter files, clock mode, control period [s])`` of the run, every file checked; an exit code if refused."""
    from pantograph_control.core.parameter_file import find_share_file
    from pantograph_control.core.schema import ConfigError
    from pantograph_control.core.settings import check_parameter_file, load_settings

    files = [Path(f) for f in args.params_file] if args.params_file else [find_share_file("config/pantograph.yaml")]
    missing = [path for path in files if not path.is_file()]
    if missing:
        print(f"pantograph_launch: no such parameter file: {missing[0]}", file=sys.stderr)
        return 2
    try:
        for path in files:  # every key of every section known and valid, before any node starts
            check_parameter_file(path)
        settings = load_settings(*files)
    except ConfigError as exc:  # a configuration refused before any node starts: 1, as a node's refusal
        print(f"pantograph_launch: configuration refused, no node started: {exc}", file=sys.stderr)
        return 1
    clock_mode = args.clock_mode or settings.clock_mode
    if clock_mode == "realtime" and not args.no_realtime_gains:
        # The shipped gains assume a one-period loop delay (lockstep); real time over DDS on a
        # shared machine sees several periods, so layer the gains designed for the layout's delay.
        files.append(find_share_file(realtime_overlay(args.composed)))
        print(f"pantograph_launch: real time: adding {files[-1]} (--no-realtime-gains to keep the file's gains)")
    return files, clock_mode, settings.rates.control_period_s


def _start(commands: Mapping[str, list[str]], args, recording, processes: list) -> None:
    """Start each process in order (in a recorded lockstep run, each once the recorder matched the last), with
    unbuffered output and the package importable from a source checkout too."""
    env = child_environment()
    if args.log_dir:
        Path(args.log_dir).mkdir(parents=True, exist_ok=True)
    for name, command in commands.items():
        log = Path(args.log_dir) / f"{name}.log" if args.log_dir else None
        processes.append(ManagedProcess(name, command, env=env, log_path=log))
        if recording is not None:
            recording.wait_ready(name, processes[-1])


def _watch(processes, duration_s: float | None) -> tuple[dict[str, int], str]:
    """Wait until a process exits or ``duration_s`` elapses: ``(the processes that exited, reason)``."""
    deadline = math.inf if duration_s is None else time.monotonic() + duration_s
    while not (own_exits := {p.name: p.poll() for p in processes if p.poll() is not None}):
        if time.monotonic() >= deadline:
            return own_exits, f"duration of {duration_s} s elapsed"
        time.sleep(0.05)
    return own_exits, "a node exited"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pantograph_launch``; the run's exit code (:func:`run_report`)."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.check:
        from pantograph_control.tools.selfcheck import run_check

        if not args.check_seconds > 0.0:
            parser.error(f"--check-seconds must be > 0, got {args.check_seconds}")
        return run_check(args.check_seconds)
    if args.log_dir and Path(args.log_dir).exists() and not Path(args.log_dir).is_dir():
        parser.error(f"--log-dir {args.log_dir} is not a directory (expected a directory for <node>.log files)")
    loaded = _parameter_files(args)
    if isinstance(loaded, int):
        return loaded
    params_files, clock_mode, period_s = loaded
    # A terminal's Ctrl-C raises KeyboardInterrupt here, even if our parent ignored SIGINT;
    # SIGTERM (e.g. from a supervisor) is handled the same way.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    processes: list[ManagedProcess] = []
    own_exits: dict[str, int] = {}  # the nodes that exited by themselves, before the launcher stopped any
    started = time.monotonic()
    scratch = tempfile.TemporaryDirectory(prefix="pantograph_launch_")
    per_node = node_overrides(clock_mode, clock_mode_override=args.clock_mode, controller=args.controller,
                              trajectory=args.trajectory)
    if args.composed:  # node-specific overrides in a file: -p would reach all three nodes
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
            from pantograph_control.tools.recording.launched import RunRecording

            try:
                recording = RunRecording(args.record, clock_mode, args.namespace, params_files[0], what, period_s)
            except FileExistsError as exc:  # --record into a directory that has a bag already
                print(f"pantograph_launch: --record: {exc}", file=sys.stderr)
                return 2
            recording.recorder.start()
            print(f"pantograph_launch: recording into {recording.bag}", flush=True)
        _start(commands, args, recording, processes)
        started = time.monotonic()
        own_exits, reason = _watch(processes, args.duration)
    except KeyboardInterrupt:
        reason = "interrupted"
    finally:
        # Ignore further Ctrl-C while stopping, so the shutdown itself is not cut short.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        elapsed_s = time.monotonic() - started
        if recording is not None:
            recording.snapshot_parameters()
        codes = stop_all(processes, args.grace)
        bag, report = recording.close() if recording is not None else (None, None)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        scratch.cleanup()
    print(f"[pantograph_launch] stopped ({reason}); exit codes {', '.join(f'{n}: {c}' for n, c in codes.items())}",
          flush=True)
    lines, code = run_report(processes, codes, what, elapsed_s, lockstep=clock_mode == "lockstep", bag=bag,
                             report=report, own_exits=own_exits)
    print("\n".join(lines), flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
