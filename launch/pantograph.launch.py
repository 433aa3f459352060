"""Launch the plant, controller and trajectory nodes with one parameter file (ROS 2 Jazzy).

Usage::

    ros2 launch pantograph_control pantograph.launch.py
    ros2 launch pantograph_control pantograph.launch.py clock_mode:=lockstep controller:=nric trajectory:=quintic
    ros2 launch pantograph_control pantograph.launch.py params_file:=/path/to/my.yaml

    ros2 launch pantograph_control pantograph.launch.py composed:=true namespace:=arm2
    ros2 launch pantograph_control pantograph.launch.py clock_mode:=lockstep view:=true
    ros2 launch pantograph_control pantograph.launch.py record:=out/run    # ros2 bag record into out/run/bag

The rules are those of ``pantograph_launch`` (pantograph_control/tools/launcher.py): one ``params_file``
for every node, overridden only by the arguments given, the layout's real-time overlay layered after it
(docs/tuning.md). ``record:=DIR`` reports with ``pantograph_report DIR/bag --out DIR/report``.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction, Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def _nodes(context, *args, **kwargs):
    """Build the nodes (or the composed process) once the arguments are known."""
    import os
    import tempfile

    from pantograph_control.core.settings import load_settings
    from pantograph_control.core.parameter_file import find_share_file
    from pantograph_control.tools.launcher import (
        NODE_NAMES, instance_remappings, node_overrides, realtime_overlay, write_node_overrides)

    def arg(name: str) -> str:
        return LaunchConfiguration(name).perform(context)

    files = [arg("params_file")]
    namespace = arg("namespace").strip("/")
    clock_mode = arg("clock_mode")
    composed = arg("composed").lower() == "true"
    effective_clock = clock_mode or load_settings(files[0]).clock_mode
    if effective_clock == "realtime" and arg("realtime_gains").lower() == "true":
        # Empty: the overlay of the layout (config/realtime.yaml, or realtime_composed.yaml composed).
        files.append(arg("realtime_params_file") or str(find_share_file(realtime_overlay(composed))))
    overrides = node_overrides(effective_clock, clock_mode_override=clock_mode, controller=arg("controller"),
                               trajectory=arg("trajectory"))
    # No namespace: the nodes' own (/pantograph), with /clock and /diagnostics global. A node that exits
    # (a bad parameter, a crash) ends the launch, as pantograph_launch does: a plant alone would sit braked.
    common = dict(package="pantograph_control", namespace=namespace or None, remappings=instance_remappings(namespace),
                  output="screen", emulate_tty=True, on_exit=Shutdown(reason="a pantograph node exited"))
    if composed:
        # One process, three nodes: node-specific overrides go in a file keyed by node name
        # (a dict here would reach all three). No `name`: it would rename every node.
        handle, overrides_file = tempfile.mkstemp(prefix="pantograph_overrides_", suffix=".yaml")
        os.close(handle)
        write_node_overrides(overrides_file, overrides)
        nodes = [Node(executable="pantograph_composed", parameters=[*files, overrides_file], **common)]
    else:
        # The file(s) first, then the overrides (later entries win).
        nodes = [Node(executable=NODE_NAMES[name], name=NODE_NAMES[name],
                      parameters=[*files, overrides[name]] if overrides[name] else list(files), **common)
                 for name in ("plant", "controller", "trajectory")]
    if arg("view").lower() == "true":
        # The Foxglove live view (docs/view.md): the same files, so the same geometry and view section.
        nodes.append(Node(executable="pantograph_view", name="view_node", parameters=list(files), **common))
    record = arg("record")
    if record:
        from pantograph_control.tools.recording.topics import instance_topics, resolve_topics

        instance = "/" + (namespace or "pantograph")
        topics = resolve_topics(instance_topics(instance)[0], instance)
        # First, so that it subscribes while the nodes start.
        nodes.insert(0, ExecuteProcess(cmd=["ros2", "bag", "record", "-s", "mcap", "-o",
                                            os.path.join(record, "bag"), *topics], output="screen"))
    return nodes


#: The launch arguments: (name, default, description); params_file's default is the package's file.
ARGUMENTS = (
    ("params_file", None, "ROS parameter YAML given to all three nodes"),
    ("namespace", "", "namespace of the nodes and of their /clock and /diagnostics "
                      "(empty: pantograph, with /clock and /diagnostics global)"),
    ("composed", "false", "true: the three nodes in one process on one executor (pantograph_composed)"),
    ("clock_mode", "", "realtime or lockstep (empty: the file's value, else realtime)"),
    ("controller", "", "controller.type: ffopid, ipid or nric (empty: the file's)"),
    ("realtime_gains", "true", "in real time, layer realtime_params_file (delay-robust gains)"),
    ("realtime_params_file", "", "parameter YAML layered after params_file in real time (empty: "
                                 "config/realtime.yaml, composed: config/realtime_composed.yaml)"),
    ("trajectory", "", "trajectory.name: quintic, sine_2, sine_6, sine_20, pick_and_place"),
    ("record", "", "a directory: also record the instance's topics with ros2 bag record into <record>/bag "
                   "(empty: no recording)"),
    ("view", "false", "true: also the Foxglove live view (pantograph_view, ws://127.0.0.1:8765 by default; "
                      "docs/view.md)"),
)


def generate_launch_description():
    """The launch description: arguments, then the three nodes."""
    default_params = PathJoinSubstitution([FindPackageShare("pantograph_control"), "config", "pantograph.yaml"])
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default_params if default is None else default,
                                description=description) for name, default, description in ARGUMENTS),
        OpaqueFunction(function=_nodes),
    ])
