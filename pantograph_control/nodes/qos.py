"""QoS profiles of every topic of the pantograph nodes, chosen in one place (why: docs/ros_interface.md, "Topics")."""

from __future__ import annotations

from types import SimpleNamespace

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["topic_qos"]


def _profile(reliable: bool, depth: int, transient_local: bool = False, keep_all: bool = False) -> QoSProfile:
    """A profile; ``keep_all`` keeps every unacknowledged sample (``depth`` is then ignored by DDS)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE,
    )


def topic_qos(clock_mode: str) -> SimpleNamespace:
    """The QoS profile of every topic for one ``clock_mode`` (``monitor``: the three monitoring streams)."""
    lockstep = clock_mode == "lockstep"
    stream_depth = 10 if lockstep else 1
    return SimpleNamespace(
        joint_states=_profile(lockstep, stream_depth, keep_all=lockstep),
        force_command=_profile(True, stream_depth, keep_all=lockstep),
        trajectory=_profile(True, 2, transient_local=True),  # the window being played and the next one
        end_effector=_profile(lockstep, stream_depth, transient_local=lockstep, keep_all=lockstep),
        monitor=_profile(lockstep, 10, transient_local=lockstep, keep_all=lockstep),
        answered_state=_profile(False, 1),  # never holds a lockstep writer back
        diagnostics=_profile(True, 10),  # as the diagnostic aggregator expects
        clock=_profile(True, 10, keep_all=True),  # every tick counts for sim time
        markers=_profile(True, 10),  # reliable, as RViz and ros2 bag expect
        view_input=_profile(False, 10),  # the view's input: best effort
    )
