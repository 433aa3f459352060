"""QoS profiles of every topic of the pantograph nodes, chosen in one place (why: docs/ros_interface.md, "Topics")."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["TopicQoS", "topic_qos"]


def _profile(reliable: bool, depth: int, transient_local: bool = False, keep_all: bool = False) -> QoSProfile:
    """A profile; ``keep_all`` keeps every unacknowledged sample (``depth`` is then ignored by DDS)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE,
    )


class TopicQoS:
    """The QoS profile of every topic for one ``clock_mode`` (``monitor``: the three monitoring streams)."""

    def __init__(self, clock_mode: str):
        lockstep = clock_mode == "lockstep"
        self.joint_states = _profile(reliable=lockstep, depth=10 if lockstep else 1, keep_all=lockstep)
        self.force_command = _profile(reliable=True, depth=10 if lockstep else 1, keep_all=lockstep)
        # Depth 2: the window being played and the next one.
        self.trajectory = _profile(reliable=True, depth=2, transient_local=True)
        self.end_effector = _profile(reliable=lockstep, depth=10 if lockstep else 1,
                                     transient_local=lockstep, keep_all=lockstep)
        self.monitor = _profile(reliable=lockstep, depth=10, transient_local=lockstep, keep_all=lockstep)
        # Never holds a lockstep writer back.
        self.answered_state = _profile(reliable=False, depth=1)
        self.diagnostics = _profile(reliable=True, depth=10)  # as the diagnostic aggregator expects
        self.clock = _profile(reliable=True, depth=10, keep_all=True)  # every tick counts for sim time
        # markers reliable, as RViz and ros2 bag expect; the view's input best effort.
        self.markers = _profile(reliable=True, depth=10)
        self.view_input = _profile(reliable=False, depth=10)


def topic_qos(clock_mode: str) -> TopicQoS:
    """Return the :class:`TopicQoS` of ``clock_mode``."""
    return TopicQoS(clock_mode)
