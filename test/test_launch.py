"""What the launchers start: launch/pantograph.launch.py and ``pantograph_launch``, without starting it.

PyPI has no ROS launch wheels, so in the pip set-up the launch file runs against
minimal stand-ins of ``launch`` / ``launch_ros`` that record what it declares
(nodes, executables, parameters, remappings, arguments); on a ROS install the real
API builds it. The pip launcher is run with its process class replaced by a
recorder. Both must apply the same rules (``pantograph_control.tools.launcher``):
the parameter files, then the overrides; in lockstep ``use_sim_time`` on the
controller and trajectory only; a namespace remaps ``/clock`` and ``/diagnostics``
into it; ``composed`` runs one process with node-specific overrides.
"""

from __future__ import annotations

import importlib.util
import py_compile
import sys
import types
from pathlib import Path

import pytest
import yaml

from ros_harness import ros_domain  # noqa: F401  (fixture)

# Every check here reads the installed package's files and helpers: run again under colcon test.
pytestmark = pytest.mark.install

REPO_ROOT = Path(__file__).resolve().parent.parent
LAUNCH_FILE = REPO_ROOT / "launch" / "pantograph.launch.py"


def _load_launch_file(modules: dict):
    """Execute launch/pantograph.launch.py with ``modules`` standing in for launch/launch_ros."""
    saved = {name: sys.modules.get(name) for name in modules}
    sys.modules.update(modules)
    try:
        spec = importlib.util.spec_from_file_location("pantograph_launch_file", LAUNCH_FILE)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    finally:
        for name, old in saved.items():
            if old is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = old


def _launch_stand_ins():
    """Minimal launch / launch_ros stand-ins that record what the launch file declares.

    They check what it builds (nodes, executables, parameters, arguments), not ros2 launch itself.
    """

    class Recorder:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

    class LaunchConfiguration(Recorder):
        def perform(self, context):
            return context[self.args[0]]

    launch = types.ModuleType("launch")
    launch.LaunchDescription = type("LaunchDescription", (Recorder,), {})
    actions = types.ModuleType("launch.actions")
    actions.DeclareLaunchArgument = type("DeclareLaunchArgument", (Recorder,), {})
    actions.OpaqueFunction = type("OpaqueFunction", (Recorder,), {})
    actions.ExecuteProcess = type("ExecuteProcess", (Recorder,), {})
    actions.Shutdown = type("Shutdown", (Recorder,), {})
    substitutions = types.ModuleType("launch.substitutions")
    substitutions.LaunchConfiguration = LaunchConfiguration
    substitutions.PathJoinSubstitution = type("PathJoinSubstitution", (Recorder,), {})
    launch_ros = types.ModuleType("launch_ros")
    ros_actions = types.ModuleType("launch_ros.actions")
    ros_actions.Node = type("Node", (Recorder,), {})
    ros_substitutions = types.ModuleType("launch_ros.substitutions")
    ros_substitutions.FindPackageShare = type("FindPackageShare", (Recorder,), {})
    return {"launch": launch, "launch.actions": actions, "launch.substitutions": substitutions,
            "launch_ros": launch_ros, "launch_ros.actions": ros_actions, "launch_ros.substitutions": ros_substitutions}


@pytest.fixture(scope="module")
def launch_file():
    """``(declared arguments with their defaults, the function building the nodes)`` of the launch file."""
    py_compile.compile(str(LAUNCH_FILE), doraise=True)
    if importlib.util.find_spec("launch_ros") is not None:  # a ROS install: the real API
        description = _load_launch_file({}).generate_launch_description()
        assert description.entities
        pytest.skip("launch_ros is installed: the stand-in checks do not apply (ros2 launch is used)")
    module = _load_launch_file(_launch_stand_ins())
    entities = module.generate_launch_description().args[0]
    declared = {e.args[0]: e.kwargs["default_value"] for e in entities if type(e).__name__ == "DeclareLaunchArgument"}
    (opaque,) = [e for e in entities if type(e).__name__ == "OpaqueFunction"]
    return declared, opaque.kwargs["function"]


def test_launch_file_declares_the_three_nodes_with_one_parameter_file(launch_file):
    declared, build = launch_file
    assert set(declared) == {"params_file", "namespace", "clock_mode", "controller", "trajectory",
                             "realtime_gains", "realtime_params_file", "composed", "view", "record"}
    assert declared["composed"] == "false" and declared["namespace"] == "" and declared["view"] == "false"
    nodes = build({**declared, "params_file": "/tmp/p.yaml", "clock_mode": "lockstep", "controller": "nric"})
    executables = [n.kwargs["executable"] for n in nodes]
    assert executables == ["plant_node", "controller_node", "trajectory_node"]
    entry_points = (REPO_ROOT / "setup.py").read_text()
    for n in nodes:
        kw = n.kwargs
        assert kw["package"] == "pantograph_control" and f"{kw['executable']} = " in entry_points
        assert kw["name"] == kw["executable"]
        assert type(kw["on_exit"]).__name__ == "Shutdown"  # one node exiting ends the launch
        # No namespace given: the nodes' own (/pantograph); /clock and /diagnostics stay global.
        assert kw["namespace"] is None and kw["remappings"] == []
        assert kw["parameters"][0] == "/tmp/p.yaml"  # the file first
        assert kw["parameters"][1]["clock_mode"] == "lockstep"  # then only the overrides given
    plant, controller, trajectory = (n.kwargs["parameters"][1] for n in nodes)
    assert controller["controller.type"] == "nric" and "controller.type" not in plant
    # Lockstep: the controller and trajectory on the plant's /clock; the plant is the clock source.
    assert controller["use_sim_time"] is True and trajectory["use_sim_time"] is True
    assert "use_sim_time" not in plant
    # Nothing given (the package file: real time by default): the file, then the real-time gains.
    main_file = str(REPO_ROOT / "config" / "pantograph.yaml")
    bare = build({**declared, "params_file": main_file, "realtime_params_file": "/tmp/rt.yaml"})
    assert all(n.kwargs["parameters"] == [main_file, "/tmp/rt.yaml"] for n in bare)
    plain = build({**declared, "params_file": main_file, "realtime_gains": "false"})
    assert all(n.kwargs["parameters"] == [main_file] for n in plain)
    # No overlay given: the layout's own, from the package (three processes: realtime.yaml).
    from pantograph_control.core.parameter_file import find_share_file

    default = build({**declared, "params_file": main_file})
    assert all(n.kwargs["parameters"] == [main_file, str(find_share_file("config/realtime.yaml"))] for n in default)
    (composed,) = build({**declared, "params_file": main_file, "composed": "true"})
    assert composed.kwargs["parameters"][:2] == [main_file, str(find_share_file("config/realtime_composed.yaml"))]


def test_launch_file_view_adds_the_live_view_with_the_same_files_and_namespace(launch_file):
    declared, build = launch_file
    for composed in ("false", "true"):
        nodes = build({**declared, "params_file": "/tmp/p.yaml", "clock_mode": "lockstep", "view": "true",
                       "namespace": "arm2", "composed": composed})
        view = nodes[-1].kwargs
        assert view["executable"] == "pantograph_view" and "pantograph_view = " in (REPO_ROOT / "setup.py").read_text()
        assert view["name"] == "view_node" and view["parameters"] == ["/tmp/p.yaml"]
        assert view["namespace"] == "arm2" and ("/diagnostics", "/arm2/diagnostics") in view["remappings"]
        assert len(nodes) == (2 if composed == "true" else 4)


def test_launch_file_record_starts_ros2_bag_record_of_the_instance_first(launch_file):
    declared, build = launch_file
    assert declared["record"] == ""
    lockstep = {**declared, "params_file": "/tmp/p.yaml", "clock_mode": "lockstep"}
    assert all(type(n).__name__ == "Node" for n in build(lockstep))
    nodes = build({**lockstep, "record": "/tmp/run", "namespace": "arm2"})
    assert type(nodes[0]).__name__ == "ExecuteProcess" and len(nodes) == 4
    cmd = nodes[0].kwargs["cmd"]
    assert cmd[:7] == ["ros2", "bag", "record", "-s", "mcap", "-o", "/tmp/run/bag"]
    assert {"/arm2/joint_states", "/arm2/tracking_error", "/arm2/clock", "/arm2/diagnostics"} <= set(cmd[7:])


def test_launch_file_namespace_takes_clock_and_diagnostics_along(launch_file):
    declared, build = launch_file
    nodes = build({**declared, "params_file": "/tmp/p.yaml", "clock_mode": "lockstep", "namespace": "/arm2/"})
    for n in nodes:
        assert n.kwargs["namespace"] == "arm2"
        assert n.kwargs["remappings"] == [("/clock", "/arm2/clock"), ("/diagnostics", "/arm2/diagnostics")]


def test_launch_file_composed_is_one_process_with_node_specific_overrides(launch_file):
    declared, build = launch_file
    (node,) = build({**declared, "params_file": "/tmp/p.yaml", "clock_mode": "lockstep", "controller": "ipid",
                     "trajectory": "quintic", "composed": "true", "namespace": "arm3"})
    kw = node.kwargs
    assert kw["executable"] == "pantograph_composed" and "pantograph_composed = " in (REPO_ROOT / "setup.py").read_text()
    assert "name" not in kw, "a name would rename all three nodes of the process"
    assert kw["remappings"] == [("/clock", "/arm3/clock"), ("/diagnostics", "/arm3/diagnostics")]
    assert kw["parameters"][0] == "/tmp/p.yaml"
    overrides_file = Path(kw["parameters"][-1])
    try:
        overrides = yaml.safe_load(overrides_file.read_text())
    finally:
        overrides_file.unlink()
    assert overrides == {
        "/**/plant_node": {"ros__parameters": {"clock_mode": "lockstep", "trajectory.name": "quintic"}},
        "/**/controller_node": {"ros__parameters": {"clock_mode": "lockstep", "controller.type": "ipid",
                                                    "use_sim_time": True}},
        "/**/trajectory_node": {"ros__parameters": {"clock_mode": "lockstep", "trajectory.name": "quintic",
                                                    "use_sim_time": True}},
    }


# ------------------------------------------------------------------ pantograph_launch
def test_launcher_command_lines():
    from pantograph_control.tools.launcher import node_command

    command = node_command("controller", "/tmp/p.yaml", {"controller.type": "nric", "clock_mode": "lockstep"})
    assert command[1:3] == ["-m", "pantograph_control.nodes.controller_node"]
    assert command[3:6] == ["--ros-args", "--params-file", "/tmp/p.yaml"]
    assert "controller.type:=nric" in command and "clock_mode:=lockstep" in command
    assert "-r" not in command  # no namespace: the nodes' own, /clock and /diagnostics global
    command = node_command("plant", "/tmp/p.yaml", {"use_sim_time": False}, namespace="arm2")
    assert "use_sim_time:=false" in command
    remaps = [command[i + 1] for i, word in enumerate(command) if word == "-r"]
    assert remaps == ["__ns:=/arm2", "/clock:=/arm2/clock", "/diagnostics:=/arm2/diagnostics"]


def _run_launcher(monkeypatch, argv):
    """``pantograph_launch <argv>`` with nothing started: ``[(name, command, overrides file content)]``."""
    import pantograph_control.tools.launcher as launcher

    started = []

    class NotStarted:  # records the command (and the overrides file, deleted at the end) instead
        def __init__(self, name, command, env=None, log_path=None):
            self.name = name
            files = [command[i + 1] for i, word in enumerate(command) if word == "--params-file"]
            overrides = [yaml.safe_load(Path(f).read_text()) for f in files if "pantograph_launch_" in f]
            started.append((name, list(command), overrides[0] if overrides else None))

        def poll(self):
            return 0

    monkeypatch.setattr(launcher, "ManagedProcess", NotStarted)
    monkeypatch.setattr(launcher, "stop_all", lambda processes, grace_s=5.0: {s[0]: 0 for s in started})
    assert launcher.main(argv) == 0
    return started


def _files(command):
    return [command[i + 1] for i, word in enumerate(command) if word == "--params-file"]


@pytest.mark.parametrize(
    "argv, realtime_layer",
    [
        (["--duration", "0.01"], True),  # the nodes' default clock: real time
        (["--clock-mode", "realtime", "--duration", "0.01"], True),
        (["--clock-mode", "realtime", "--no-realtime-gains", "--duration", "0.01"], False),
        (["--clock-mode", "lockstep", "--duration", "0.01"], False),
    ],
)
def test_launcher_layers_the_realtime_gains_in_real_time_only(monkeypatch, argv, realtime_layer):
    """Real time gets config/realtime.yaml after the main file (delay-robust gains), lockstep does not.

    The layer is the installed package's copy (``find_share_file``): the source tree's under
    ``make test``, the share directory's under ``colcon test``.
    """
    from pantograph_control.core.parameter_file import find_share_file

    main_file = REPO_ROOT / "config" / "pantograph.yaml"
    started = _run_launcher(monkeypatch, ["--params-file", str(main_file), *argv])
    assert [name for name, _, _ in started] == ["plant", "controller", "trajectory"]
    realtime_file = str(find_share_file("config/realtime.yaml"))
    for name, command, _ in started:
        files = _files(command)
        assert files == ([str(main_file), realtime_file] if realtime_layer else [str(main_file)])
        sim_time = "use_sim_time:=true" in command
        assert sim_time == ("lockstep" in argv and name != "plant"), (name, command)


def test_launcher_composed_runs_one_process_with_node_specific_overrides(monkeypatch):
    main_file = REPO_ROOT / "config" / "pantograph.yaml"
    started = _run_launcher(monkeypatch, ["--params-file", str(main_file), "--composed", "--clock-mode", "lockstep",
                                          "--controller", "nric", "--namespace", "arm4", "--duration", "0.01"])
    ((name, command, overrides),) = started
    assert name == "composed" and command[1:3] == ["-m", "pantograph_control.nodes.composed"]
    files = _files(command)
    assert files[0] == str(main_file) and len(files) == 2  # lockstep: no real-time layer; overrides last
    assert "-p" not in command, "-p would reach all three nodes of the process"
    assert "/clock:=/arm4/clock" in command and "/diagnostics:=/arm4/diagnostics" in command
    # Real time: the composed layout's overlay (its loop closed in the process: delay 1 period).
    from pantograph_control.core.parameter_file import find_share_file

    ((_, realtime_command, _),) = _run_launcher(monkeypatch, ["--params-file", str(main_file), "--composed",
                                                              "--duration", "0.01"])
    assert _files(realtime_command)[:2] == [str(main_file), str(find_share_file("config/realtime_composed.yaml"))]
    assert overrides["/**/controller_node"]["ros__parameters"] == {
        "clock_mode": "lockstep", "controller.type": "nric", "use_sim_time": True}
    assert overrides["/**/plant_node"]["ros__parameters"] == {"clock_mode": "lockstep"}
    assert overrides["/**/trajectory_node"]["ros__parameters"]["use_sim_time"] is True


def test_launcher_view_starts_the_live_view_with_the_nodes_files(monkeypatch):
    main_file = REPO_ROOT / "config" / "pantograph.yaml"
    for layout in ([], ["--composed"]):
        started = _run_launcher(monkeypatch, ["--params-file", str(main_file), "--clock-mode", "lockstep", "--view",
                                              "--namespace", "arm5", "--duration", "0.01", *layout])
        name, command, _ = started[-1]
        assert name == "view" and command[1:3] == ["-m", "pantograph_control.nodes.view_node"]
        assert _files(command) == [str(main_file)] and "/diagnostics:=/arm5/diagnostics" in command
        assert len(started) == (2 if layout else 4)
    assert "view" not in [n for n, _, _ in _run_launcher(monkeypatch, ["--clock-mode", "lockstep", "--duration", "0.01"])]


@pytest.mark.ros
def test_node_specific_overrides_reach_only_their_node(tmp_path, ros_domain):
    """The overrides file as rcl reads it: a ``/**/<node>`` section sets that node only, after ``/**``."""
    import rclpy
    from rclpy.context import Context

    from pantograph_control.tools.launcher import write_node_overrides

    base = tmp_path / "base.yaml"
    base.write_text("/**:\n  ros__parameters:\n    use_sim_time: false\n")
    overrides = write_node_overrides(tmp_path / "overrides.yaml", {"plant": {}, "controller": {"use_sim_time": True}})
    context = Context()
    rclpy.init(context=context, args=["--ros-args", "--params-file", str(base), "--params-file", str(overrides)])
    try:
        nodes = {name: rclpy.create_node(name, namespace="pantograph", context=context)
                 for name in ("plant_node", "controller_node")}
        assert nodes["controller_node"].get_parameter("use_sim_time").value is True
        assert nodes["plant_node"].get_parameter("use_sim_time").value is False
        for node in nodes.values():
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize("argv, message", [
    (["--controller", "pid"], r"--controller: invalid choice: 'pid' \(choose from 'ipid', 'ffopid', 'nric'"),
    (["--trajectory", "nonsense"], r"--trajectory: invalid choice: 'nonsense' \(choose from 'quintic'"),
    (["--duration", "-5"], r"--duration: -5 s: expected a duration > 0 s"),
    (["--duration", "0"], r"--duration: 0 s: expected a duration > 0 s"),
    (["--duration", "soon"], r"--duration: 'soon' is not a number of seconds"),
    (["--grace", "-1"], r"--grace: -1 s: expected a duration > 0 s$"),
    (["--namespace", "bad ns"], r"--namespace: 'bad ns' is not a ROS namespace: namespace must not contain "
                                r"characters other than alphanumerics"),
    (["--namespace", "arm/2x"], r"not a ROS namespace: namespace must not have a token that starts with a number"),
])
def test_launcher_refuses_bad_arguments_before_any_node_starts(monkeypatch, capsys, argv, message):
    import re

    import pantograph_control.tools.launcher as launcher

    monkeypatch.setattr(launcher, "ManagedProcess", lambda *a, **k: pytest.fail("a node was started"))
    with pytest.raises(SystemExit) as info:
        launcher.main(argv)
    assert info.value.code == 2
    assert re.search(message, capsys.readouterr().err)


def test_a_log_dir_that_is_a_file_and_a_record_dir_with_a_bag_are_refused_before_any_node(monkeypatch, capsys,
                                                                                         tmp_path):
    import pantograph_control.tools.launcher as launcher

    monkeypatch.setattr(launcher, "ManagedProcess", lambda *a, **k: pytest.fail("a node was started"))
    a_file = tmp_path / "afile"
    a_file.write_text("")
    with pytest.raises(SystemExit) as info:
        launcher.main(["--clock-mode", "lockstep", "--log-dir", str(a_file)])
    assert info.value.code == 2
    assert f"--log-dir {a_file} is not a directory" in capsys.readouterr().err
    (tmp_path / "run" / "bag").mkdir(parents=True)
    assert launcher.main(["--clock-mode", "lockstep", "--record", str(tmp_path / "run")]) == 2
    assert "--record: " in capsys.readouterr().err


def test_launcher_choices_are_the_registries():
    """A new controller or trajectory is one file: the launcher's choices follow the registries."""
    from pantograph_control.core.controllers import CONTROLLERS
    from pantograph_control.core.trajectories import TRAJECTORIES
    from pantograph_control.tools.launcher import _parser

    actions = {a.dest: a for a in _parser()._actions}
    assert tuple(actions["controller"].choices) == CONTROLLERS.names()
    assert tuple(actions["trajectory"].choices) == TRAJECTORIES.names()
    args = _parser().parse_args(["--namespace", "/lab/arm2/", "--duration", "0.5"])
    assert args.namespace == "/lab/arm2/" and args.duration == 0.5


def test_a_parameter_file_refused_before_start_exits_1_with_the_reason(monkeypatch, capsys, tmp_path):
    import pantograph_control.tools.launcher as launcher

    monkeypatch.setattr(launcher, "ManagedProcess", lambda *a, **k: pytest.fail("a node was started"))
    bad = tmp_path / "p.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    payload_kg: 4\n")
    assert launcher.main(["--params-file", str(bad)]) == 1
    assert "payload_kg: 4 in" in capsys.readouterr().err


def test_the_first_node_that_fails_gives_the_exit_code_and_the_last_line(monkeypatch, capsys):
    """The controller refuses its configuration (1); the others, stopped by SIGINT, say -2: the run says 1."""
    import pantograph_control.tools.launcher as launcher

    class Fake:
        def __init__(self, name, command, env=None, log_path=None):
            self.name = name
            self.lines = (["[INFO] starting", "controller_node: controller.ffopid.Ki[x] = 5000.0 violates Choi's "
                           "condition", "rclpy shut down"] if name == "controller" else ["[INFO] running"])

        def poll(self):
            return 1 if self.name == "controller" else None

    monkeypatch.setattr(launcher, "ManagedProcess", Fake)
    monkeypatch.setattr(launcher, "stop_all",
                        lambda processes, grace_s=5.0: {p.name: (1 if p.name == "controller" else -2)
                                                        for p in processes})
    assert launcher.main(["--clock-mode", "lockstep", "--duration", "5"]) == 1
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last == ("[pantograph_launch] FAILED run (exit code 1): controller exited by itself: "
                    "controller_node: controller.ffopid.Ki[x] = 5000.0 violates Choi's condition")


@pytest.mark.parametrize("ros_args", [["--params-file", "/nonexistent/pantograph.yaml"], ["-p", "controller.type"]])
def test_a_node_given_bad_ros_args_says_why_in_one_line_not_a_traceback(ros_args):
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-m", "pantograph_control.nodes.controller_node", "--ros-args", *ros_args],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert "controller_node: cannot start: " in run.stderr and "--ros-args" in run.stderr
    assert "Traceback" not in run.stderr
