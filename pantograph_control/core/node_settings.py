"""The node-level sections of :class:`~pantograph_control.core.settings.Settings`: the real-time loop,
scheduling, overload, the trajectory stream, visualization, ros2_control interop and the command source.
"""

from __future__ import annotations

from dataclasses import dataclass

from pantograph_control.core.schema import PLANT_NODE, TRAJECTORY_NODE, ConfigError, Section, param, resolve

__all__ = ["MAX_SETPOINT_SPACING_PERIODS", "REALTIME_TRIGGERS", "RealtimeSettings", "SchedulingSettings",
           "OverloadSettings", "TrajectoryStreamSettings", "VisualizationSettings", "InteropSettings",
           "CommandSourceSettings", "joint_list"]

_CORE = "pantograph_control.core."
#: Values of ``realtime.trigger``.
REALTIME_TRIGGERS = ("state", "timer")
#: Widest spacing of two window points the controller interpolates across [control periods]; a wider
#: hole (windows lost) is not covered. The trajectory node's real-time spacing is bounded by it.
MAX_SETPOINT_SPACING_PERIODS = 20


@dataclass(frozen=True)
class RealtimeSettings(Section):
    """The ``realtime:`` section: the controller node's options for wall-clock operation."""

    key = "realtime"

    trigger: str = param(
        "state", choices=REALTIME_TRIGGERS,
        description="Real time only: 'state' answers each joint state at its arrival (setpoint of the state's time; a "
                    "watchdog timer checks for stale states); 'timer' computes on a wall-clock timer at the control "
                    "rate from the newest state (setpoint of the tick's time).")
    watchdog_period_s: float = param(
        0.005, unit="s", ge=0.0005, le=1.0,
        description="Real time, trigger 'state': period of the stale-state watchdog.")
    design_delay_periods: int = param(
        1, unit="control periods", ge=1, le=1000,
        description="Real time: the loop delay the gains were designed for (tuning --loop-delay-periods d); "
                    "diagnostics report the loop as degraded when the median state-to-command latency exceeds d "
                    "periods.")
    gain_schedule: bool = param(
        True,
        description="Real time: switch bumplessly to the gains of config/delay_schedule.yaml for the loop delay "
                    "measured (p90 over 1 s) when it exceeds design_delay_periods, and back after gain_schedule_hold_s "
                    "without it. Lockstep never switches (its delay is one period).")
    gain_schedule_hold_s: float = param(
        5.0, unit="s", ge=0.0, le=600.0,
        description="Real time: the gains of a smaller delay are taken back only once the measured delay stayed below "
                    "the one running for this long (hysteresis: a load that comes and goes does not make the gains "
                    "chatter).")


@dataclass(frozen=True)
class SchedulingSettings(Section):
    """The ``scheduling:`` section: how the plant's and controller's processes ask the OS for real time."""

    key = "scheduling"

    thread_priority: int = param(
        0, unit="-", ge=0, le=99,
        description="Real time: scheduling of the process's loop thread (the plant's clock thread; a controller "
                    "process alone: its executor thread), as ros2_control's thread_priority. 0: normal scheduling; "
                    "1..99: SCHED_FIFO at that priority (root, CAP_SYS_NICE or an rtprio limit; refused, the node logs "
                    "why and runs with normal scheduling). config/realtime_scheduling.yaml sets 50; off by default: a "
                    "FIFO thread that falls behind takes its core from every normal process on it.")
    lock_memory: bool = param(
        False,
        description="Real time: lock the process's memory (mlockall(MCL_CURRENT | MCL_FUTURE)): no page fault or "
                    "swap-in on the loop. Needs root, CAP_IPC_LOCK or an unlimited memlock limit (a bounded limit is "
                    "refused: a process that could not grow would fail later); refused, the node logs why and runs "
                    "unlocked.")


@dataclass(frozen=True)
class OverloadSettings(Section):
    """The ``overload:`` section: when a real-time loop counts as overloaded (plant and controller nodes)."""

    key = "overload"

    overrun_fraction: float = param(
        0.2, unit="-", ge=0.0, le=1.0,
        description="Real time: the loop is overloaded (diagnostics ERROR, one ERROR log line) when over the last "
                    "second more than this share of its ticks overran (thread CPU or lateness above one period). 0.2: "
                    "a loop that loses a period every fifth tick no longer holds its rate, while idle runs measure "
                    "below 1 % (docs/reliability.md).")
    unanswered_fraction: float = param(
        0.25, unit="-", ge=0.0, le=1.0,
        description="Real time, controller: overloaded when over the last second more than this share of the plant's "
                    "states went unanswered. 0.25: above the idle three-process layout (6-9 %) and the composed one (< "
                    "1 %), below the collapsed runs of a loaded or slow machine (31-98 %).")
    recovery_s: float = param(
        3.0, unit="s", ge=0.0, le=600.0,
        description="Real time: an overloaded loop counts as recovered (INFO log line) after this long below both "
                    "thresholds, so a load that comes and goes gives one ERROR line, not one a second.")


@dataclass(frozen=True)
class TrajectoryStreamSettings(Section):
    """The ``trajectory:`` section: which trajectory is streamed, and how."""

    key = "trajectory"

    name: str = param(
        "sine_20", choices=lambda: resolve(_CORE + "trajectories:TRAJECTORIES").names(),
        nodes=(PLANT_NODE, TRAJECTORY_NODE),
        description="Trajectory to stream (its shape is in trajectories.<name>); the plant starts at its start point "
                    "when initial_position_m is all zeros. Fixed at start-up.")
    window_s: float = param(
        0.2, unit="s", ge=0.01, le=10.0, read_only=False, constraints="> 2 / trajectory.publish_hz",
        description="Look-ahead of each published setpoint window; points are on the control grid.")
    realtime_point_spacing_periods: int = param(
        5, unit="control periods", ge=1, le=MAX_SETPOINT_SPACING_PERIODS,
        description="Real time: one window point every this many control periods; the controller interpolates between "
                    "points with the quintic Hermite of their q, qd, qdd (exact to degree 5), so a window costs a "
                    "fifth to publish and parse at 5. Lockstep: always 1, every tick on a point, bit for bit the "
                    "in-process setpoints.")
    publish_hz: float = param(
        20.0, unit="Hz", ge=1.0, le=1000.0,
        description="Real time: rate at which windows are published. Lockstep: a window is published whenever /clock "
                    "passes the middle of the previous one.")
    start_delay_s: float = param(
        1.0, unit="s", ge=0.0, le=3600.0,
        description="Real time only: the trajectory's t = 0 is this long after the first subscriber (the controller) "
                    "is matched, on the ROS clock (lockstep: t = 0 is simulated time 0).")

    def __post_init__(self):
        super().__post_init__()
        if self.window_s <= 2.0 / self.publish_hz:
            raise ConfigError(f"trajectory.window_s = {self.window_s} s must exceed two publishing periods "
                              f"(2 / trajectory.publish_hz = {2.0 / self.publish_hz} s), or the controller runs dry")


@dataclass(frozen=True)
class VisualizationSettings(Section):
    """The ``visualization:`` section: the plant node's live view (``markers``, visualization_msgs/MarkerArray)."""

    key = "visualization"

    rate_hz: float = param(
        30.0, unit="Hz", ge=0.0, le=1000.0,
        description="Rate of the live view on 'markers' (MarkerArray in frame world: links, sliders, E and the last 2 "
                    "s of the desired and actual E paths), on stamp time (simulated time in lockstep); 0 disables it.")


def joint_list(text: str, what: str) -> tuple[str, ...]:
    """The names of a comma-separated list (``"a, b, c"``); ConfigError naming ``what`` for an empty or repeated one."""
    names = tuple(name.strip() for name in text.split(",")) if text.strip() else ()
    if any(not name for name in names):
        raise ConfigError(f"{what} must be joint names separated by commas, got {text!r}")
    if len(set(names)) != len(names):
        raise ConfigError(f"{what} names a joint twice: {text!r}")
    return names


@dataclass(frozen=True)
class InteropSettings(Section):
    """The ``interop:`` section: the ros2_control topics (docs/ros_interface.md, "ros2_control").

    Every topic is off (empty) by default: the nodes then speak the package's topics only. Both nodes
    declare the section (one document); each reads the keys its description starts with.
    """

    key = "interop"

    joint_names: str = param(
        "slider_x, slider_y, slider_z",
        description="The robot's names of slider_x, slider_y, slider_z (comma-separated, in this order), as the "
                    "ros2_control topics carry them (joint_states_topic, effort_commands_topic, commands_topic, "
                    "states_topic).")
    joint_states_topic: str = param(
        "",
        description="Controller: read the joint states here instead of joint_states, by name (any order, other joints "
                    "ignored), e.g. '/joint_states' of a joint_state_broadcaster; empty: the package's joint_states "
                    "(slider_x/y/z in order).")
    effort_commands_topic: str = param(
        "",
        description="Controller: also publish each force command here as std_msgs/Float64MultiArray in the order of "
                    "command_joints, e.g. '/effort_controller/commands' of a JointGroupEffortController; empty: off.")
    command_joints: str = param(
        "",
        description="Controller: the effort controller's 'joints' list in its order (comma-separated, the three names "
                    "of joint_names); empty: the order of joint_names.")
    commands_topic: str = param(
        "",
        description="Plant: also take force commands as sensor_msgs/JointState (names of joint_names, any order, field "
                    "effort [N]) here, the topic_based_ros2_control pattern (its joint_commands_topic, e.g. "
                    "'/robot_joint_commands'); empty: off.")
    states_topic: str = param(
        "",
        description="Plant: also publish the joint states with the names of joint_names here (the "
                    "topic_based_ros2_control joint_states_topic, e.g. '/robot_joint_states'); empty: off.")

    def __post_init__(self):
        super().__post_init__()
        if len(self.names) != 3:
            raise ConfigError(f"interop.joint_names must name 3 joints (slider_x, slider_y, slider_z), "
                              f"got {self.joint_names!r}")
        order = joint_list(self.command_joints, "interop.command_joints")
        if order and sorted(order) != sorted(self.names):
            raise ConfigError(f"interop.command_joints must be the joints of interop.joint_names "
                              f"{list(self.names)} in any order, got {list(order)}")

    @property
    def names(self) -> tuple[str, ...]:
        """The robot's names of slider_x, slider_y, slider_z."""
        return joint_list(self.joint_names, "interop.joint_names")

    @property
    def command_order(self) -> tuple[int, ...]:
        """For each entry of the effort controller's command, the slider (0, 1, 2 for x, y, z) it drives."""
        order = joint_list(self.command_joints, "interop.command_joints") or self.names
        return tuple(self.names.index(name) for name in order)


@dataclass(frozen=True)
class CommandSourceSettings(Section):
    """The ``command_source:`` section: one source of force commands at a time (docs/reliability.md)."""

    key = "command_source"

    exclusive: bool = param(
        True,
        description="The first source whose force command reaches the plant owns the force input; another source's "
                    "commands are refused and counted (a WARN names it) until the owner goes away.")
    release_s: float = param(
        0.5, unit="s", ge=0.01, le=60.0,
        description="The owner has gone away after this long without a command (or at once when its node no longer "
                    "publishes on the command topic); the next source may then take over.")
