"""Launch the plant, controller and trajectory nodes with one parameter file (ROS 2 Jazzy).

Usage::

    ros2 launch pantograph_control pantograph.launch.py
    ros2 launch pantograph_control pantograph.launch.py clock_mode:=lockstep controller:=nric trajectory:=quintic
    ros2 launch pantograph_control pantograph.launch.py params_file:=/path/to/my.yaml

Every node gets the same ``params_file`` (default: the installed
``config/pantograph.yaml``). ``clock_mode``, ``controller`` and ``trajectory``
override the file only when given (empty = keep the file's value). In real time
``config/realtime.yaml`` (gains designed for the loop delay of a real-time run
over DDS, docs/tuning.md) is layered after it unless ``realtime_gains:=false``.
Without a ROS install, ``pantograph_launch`` (pantograph_control/tools/launcher.py)
starts the same three nodes from a virtual environment.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def _nodes(context, *args, **kwargs):
    """Build the three nodes once the arguments are known, adding only the given overrides."""
    params_file = LaunchConfiguration("params_file").perform(context)
    namespace = LaunchConfiguration("namespace").perform(context)
    clock_mode = LaunchConfiguration("clock_mode").perform(context)
    controller = LaunchConfiguration("controller").perform(context)
    trajectory = LaunchConfiguration("trajectory").perform(context)
    files = [params_file]
    effective_clock = clock_mode or _file_clock_mode(params_file)
    if effective_clock == "realtime" and LaunchConfiguration("realtime_gains").perform(context).lower() == "true":
        files.append(LaunchConfiguration("realtime_params_file").perform(context))

    common = {"clock_mode": clock_mode} if clock_mode else {}
    plant = dict(common)
    control = dict(common)
    stream = dict(common)
    if controller:
        control["controller.type"] = controller
    if trajectory:
        stream["trajectory.name"] = trajectory
        plant["trajectory.name"] = trajectory  # the plant starts at the trajectory's start point

    def node(executable, overrides):
        return Node(
            package="pantograph_control",
            executable=executable,
            name=executable,
            namespace=namespace,
            # The file(s) first, then the overrides (later entries win).
            parameters=[*files, overrides] if overrides else list(files),
            output="screen",
            emulate_tty=True,
        )

    return [
        node("plant_node", plant),
        node("controller_node", control),
        node("trajectory_node", stream),
    ]


def _file_clock_mode(params_file):
    """The ``clock_mode`` a parameter file sets (``realtime``, the nodes' default, if none)."""
    from pantograph_control.core.config import read_parameter_file

    return read_parameter_file(params_file).get("clock_mode", "realtime")


def generate_launch_description():
    """The launch description: arguments, then the three nodes."""
    default_params = PathJoinSubstitution([FindPackageShare("pantograph_control"), "config", "pantograph.yaml"])
    default_realtime = PathJoinSubstitution([FindPackageShare("pantograph_control"), "config", "realtime.yaml"])
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="ROS parameter YAML given to all three nodes"),
        DeclareLaunchArgument("namespace", default_value="pantograph", description="namespace of the nodes"),
        DeclareLaunchArgument("clock_mode", default_value="",
                              description="realtime or lockstep (empty: the file's value, else realtime)"),
        DeclareLaunchArgument("controller", default_value="",
                              description="controller.type: ffopid, ipid or nric (empty: the file's)"),
        DeclareLaunchArgument("realtime_gains", default_value="true",
                              description="in real time, layer realtime_params_file (delay-robust gains)"),
        DeclareLaunchArgument("realtime_params_file", default_value=default_realtime,
                              description="parameter YAML layered after params_file in real time"),
        DeclareLaunchArgument("trajectory", default_value="",
                              description="trajectory.name: quintic, sine_2, sine_6, sine_20, pick_and_place"),
        OpaqueFunction(function=_nodes),
    ])
