"""QoS profiles of every topic of the pantograph nodes, chosen in one place.

Real time (``clock_mode: realtime``): high-rate state is *best effort, depth 1*
(the usual sensor-data choice: a late sample is worth less than the next one,
and retransmissions would add latency at 1 kHz). Commands and setpoints are
*reliable* so that ``ros2 bag record`` (which subscribes reliably by default
and matches only reliable publishers with a reliable request) records them and
a lost command cannot go unnoticed. The trajectory window is also *transient
local* so a controller that starts late still receives the current window.

Lockstep (``clock_mode: lockstep``): every per-step topic is *reliable, keep all*:
a lost state or command would either stall the lockstep exchange or change the
run, and a lost sample in a recording would change its figures. A reliable
*keep last* writer drops the oldest sample when its history is full even if a
slow reader has not acknowledged it (depth 10 lost samples of a 1 kHz run to a
loaded recorder); a *keep all* writer keeps every sample until each matched
reader has acknowledged it. Its cost: the unacknowledged samples stay in the
writer's memory, and once the DDS resource limit is reached (Fast DDS: 5000
samples per writer) a write blocks (up to the reliability's max blocking time),
so a recorder that lags far behind slows the lockstep run down instead of losing
its samples. Nothing in the exchange waits for the recorder otherwise. The plant's
``end_effector`` and the controller's monitoring streams are also *transient
local* (the writer keeps its newest samples, 5000 with Fast DDS, for readers that
join late), so a recorder matched after the first state still gets it.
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
    """The QoS profile of every topic for one clock mode.

    Parameters
    ----------
    clock_mode : str
        ``"realtime"`` or ``"lockstep"`` (validated by the schema).

    Attributes
    ----------
    joint_states, end_effector, force_command, trajectory, monitor, diagnostics, clock : QoSProfile
        ``monitor`` is used for ``desired_end_effector``, ``actual_end_effector``
        and ``tracking_error``.
    answered_state : QoSProfile
        The controller's ``answered_state`` (for the live view): best effort, depth 1, in both modes.
    markers, view_input : QoSProfile
        The plant's ``markers`` and its subscription to ``desired_end_effector``.
    """

    def __init__(self, clock_mode: str):
        lockstep = clock_mode == "lockstep"
        # State: best effort depth 1 in real time (only the newest sample matters);
        # reliable keep-all in lockstep (each sample is one step of the exchange, and is recorded).
        self.joint_states = _profile(reliable=lockstep, depth=10 if lockstep else 1, keep_all=lockstep)
        # Commands: reliable so they can be recorded and are never silently lost; depth 1 in
        # real time because the plant only ever applies the newest one.
        self.force_command = _profile(reliable=True, depth=10 if lockstep else 1, keep_all=lockstep)
        # Setpoint windows: reliable + transient local so a late-joining controller gets the
        # current window; depth 2 keeps the window being played and the next one.
        self.trajectory = _profile(reliable=True, depth=2, transient_local=True)
        # Monitoring streams: best effort (plots, bags) in real time. In lockstep: reliable keep-all
        # and transient local, so a recorder (or a test) that joins while discovery is still going
        # on receives the first samples too (the plant's t = 0 state is published at once).
        self.end_effector = _profile(reliable=lockstep, depth=10 if lockstep else 1,
                                     transient_local=lockstep, keep_all=lockstep)
        self.monitor = _profile(reliable=lockstep, depth=10, transient_local=lockstep, keep_all=lockstep)
        # The live view's state: only its newest sample matters, and it must never hold a lockstep writer back.
        self.answered_state = _profile(reliable=False, depth=1)
        # Diagnostics at 1 Hz: reliable, as the diagnostic aggregator expects.
        self.diagnostics = _profile(reliable=True, depth=10)
        # /clock in lockstep: reliable keep-all, every tick counts for the nodes using sim time.
        self.clock = _profile(reliable=True, depth=10, keep_all=True)
        # The plant's live view (markers, ~30 Hz): reliable as RViz and ros2 bag expect. Its input
        # desired_end_effector is read best effort: the view never makes the controller wait.
        self.markers = _profile(reliable=True, depth=10)
        self.view_input = _profile(reliable=False, depth=10)


def topic_qos(clock_mode: str) -> TopicQoS:
    """Return the :class:`TopicQoS` of ``clock_mode``."""
    return TopicQoS(clock_mode)
