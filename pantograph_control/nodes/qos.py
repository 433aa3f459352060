"""QoS profiles of every topic of the pantograph nodes, chosen in one place (docs/reproducing.md).

Real time: high-rate state is best effort, depth 1 (a late sample is worth less than the
next one); commands and setpoints are reliable, so ``ros2 bag record`` records them and a lost
command cannot go unnoticed; the trajectory window is also transient local, for a controller
that starts late. Lockstep: every per-step topic is reliable *keep all*, since a lost state or
command would stall or change the run and a keep-last writer drops samples a slow recorder has
not acknowledged; ``end_effector`` and the monitoring streams are also transient local, for a
recorder matched after the first state.
"""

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
    """The QoS profile of every topic for one ``clock_mode`` (validated by the schema).

    Attributes: ``joint_states``, ``end_effector``, ``force_command``, ``trajectory``, ``monitor``
    (the three monitoring streams), ``answered_state`` (the live view's input: best effort, depth 1
    in both modes), ``diagnostics``, ``clock``, ``markers`` and ``view_input`` (the plant's view).
    """

    def __init__(self, clock_mode: str):
        lockstep = clock_mode == "lockstep"
        # Real time: only the newest state and command matter (the plant applies the newest command).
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
        # markers reliable, as RViz and ros2 bag expect; the view's input best effort (never makes the controller wait).
        self.markers = _profile(reliable=True, depth=10)
        self.view_input = _profile(reliable=False, depth=10)


def topic_qos(clock_mode: str) -> TopicQoS:
    """Return the :class:`TopicQoS` of ``clock_mode``."""
    return TopicQoS(clock_mode)
