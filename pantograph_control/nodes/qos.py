"""QoS profiles of every topic of the pantograph nodes, chosen in one place.

Real time (``clock_mode: realtime``): high-rate state is *best effort, depth 1*
(the usual sensor-data choice: a late sample is worth less than the next one,
and retransmissions would add latency at 1 kHz). Commands and setpoints are
*reliable* so that ``ros2 bag record`` (which subscribes reliably by default
and matches only reliable publishers with a reliable request) records them and
a lost command cannot go unnoticed. The trajectory window is also *transient
local* so a controller that starts late still receives the current window.

Lockstep (``clock_mode: lockstep``): every topic is *reliable, depth 10*: a lost
state or command would either stall the lockstep exchange or change the run,
and the run must be deterministic.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from pantograph_control.core.settings import CLOCK_MODES  # the schema's choices of clock_mode

__all__ = ["CLOCK_MODES", "TopicQoS", "topic_qos"]

#: Lockstep: samples of each monitoring topic kept for late-joining subscribers.
MONITOR_HISTORY = 1000


def _profile(reliable: bool, depth: int, transient_local: bool = False) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE,
    )


class TopicQoS:
    """The QoS profile of every topic for one clock mode.

    Parameters
    ----------
    clock_mode : str
        ``"realtime"`` or ``"lockstep"``.

    Attributes
    ----------
    joint_states, end_effector, force_command, trajectory, monitor, diagnostics, clock : QoSProfile
        ``monitor`` is used for ``desired_end_effector``, ``actual_end_effector``
        and ``tracking_error``.
    """

    def __init__(self, clock_mode: str):
        if clock_mode not in CLOCK_MODES:
            raise ValueError(f"clock_mode must be one of {CLOCK_MODES}, got {clock_mode!r}")
        lockstep = clock_mode == "lockstep"
        # State: best effort depth 1 in real time (only the newest sample matters);
        # reliable in lockstep (each sample is one step of the exchange).
        self.joint_states = _profile(reliable=lockstep, depth=10 if lockstep else 1)
        # Commands: reliable so they can be recorded and are never silently lost; depth 1 in
        # real time because the plant only ever applies the newest one.
        self.force_command = _profile(reliable=True, depth=10 if lockstep else 1)
        # Setpoint windows: reliable + transient local so a late-joining controller gets the
        # current window; depth 2 keeps the window being played and the next one.
        self.trajectory = _profile(reliable=True, depth=2, transient_local=True)
        # Monitoring streams: best effort (plots, bags) in real time. In lockstep: reliable and
        # transient local with a 1000-sample history, so a recorder (or a test) that joins while
        # discovery is still going on receives the first samples too and can compare runs.
        self.end_effector = _profile(reliable=lockstep, depth=10 if lockstep else 1)
        self.monitor = _profile(reliable=lockstep, depth=MONITOR_HISTORY if lockstep else 10,
                                transient_local=lockstep)
        # Diagnostics at 1 Hz: reliable, as the diagnostic aggregator expects.
        self.diagnostics = _profile(reliable=True, depth=10)
        # /clock in lockstep: reliable, every tick counts for the nodes using sim time.
        self.clock = _profile(reliable=True, depth=10)


def topic_qos(clock_mode: str) -> TopicQoS:
    """Return the :class:`TopicQoS` of ``clock_mode``."""
    return TopicQoS(clock_mode)
