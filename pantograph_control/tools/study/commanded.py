"""The study's commanded motions: what a client sends the trajectory node (docs/ros_interface.md, "Commanding
the arm") at t = 0, accepted by :class:`~pantograph_control.core.commands.MotionCommander` at the default
``motion.*`` limits: ``waypoints``, 3 slider-space points; ``goal_0.1m``, a 0.1 m end-effector goal (minimum
jerk). A run lasts the motion plus :data:`TAIL_S`."""

from __future__ import annotations

import numpy as np

from pantograph_control.core.kinematics import SLIDER_JOINTS, PantographKinematics

__all__ = ["COMMANDS", "TAIL_S", "GOAL_OFFSET_M", "WAYPOINT_TIMES_S", "WAYPOINT_OFFSETS_M", "commanded_motion"]

#: The study's commands, in the order of its rows.
COMMANDS = ("waypoints", "goal_0.1m")
#: Time measured after the motion ends [s] (the settling onto the rest point).
TAIL_S = 0.2
#: ``goal_0.1m``: the goal's offset from ``trajectories.commanded.start_m`` [m] (|offset| = 0.1 m).
GOAL_OFFSET_M = (0.06, 0.0, 0.08)
#: ``waypoints``: ``time_from_start`` of the 3 points [s] and their slider offsets from the start [m].
WAYPOINT_TIMES_S = (0.4, 0.8, 1.2)
WAYPOINT_OFFSETS_M = ((0.01, 0.01, 0.0), (0.015, 0.0, 0.015), (0.0, 0.0, 0.0))


def commanded_motion(settings, command: str):
    """The ``commanded`` trajectory with ``command`` (of :data:`COMMANDS`) accepted at t = 0, and the run's
    duration [s] (the motion's end plus :data:`TAIL_S`); CommandRefused if the ``motion.*`` limits refuse it."""
    from pantograph_control.core.commands import MotionCommander
    from pantograph_control.core.trajectories import make_trajectory

    if command not in COMMANDS:
        raise ValueError(f"unknown commanded motion {command!r}; expected one of {list(COMMANDS)}")
    kinematics = PantographKinematics(settings.geometry)
    trajectory = make_trajectory("commanded", settings.trajectories, kinematics)
    commander = MotionCommander(trajectory, kinematics, settings.motion, SLIDER_JOINTS)
    if command == "waypoints":
        q0 = trajectory.start.q_m
        commander.joint_trajectory(0.0, None, SLIDER_JOINTS, WAYPOINT_TIMES_S,
                                   [q0 + np.asarray(offset) for offset in WAYPOINT_OFFSETS_M])
    else:
        start = np.asarray(settings.trajectories.commanded.start_m, dtype=float)
        commander.goal(0.0, None, start + GOAL_OFFSET_M)
    return trajectory, commander.end_s + TAIL_S
