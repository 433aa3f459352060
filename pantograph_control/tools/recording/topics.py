"""The architecture's topics, their names in a namespace and the QoS the recorder subscribes with."""

from __future__ import annotations

from typing import Iterable


#: Every topic of docs/architecture.md, relative to the namespace (absolute ones start with '/').
ARCHITECTURE_TOPICS = ("joint_states", "end_effector", "force_command", "trajectory", "desired_end_effector",
                       "actual_end_effector", "tracking_error", "markers", "/diagnostics", "/clock")


#: Topics published once per control period; their header-stamp gaps are counted as lost samples.
CONTROL_RATE_TOPICS = ("joint_states", "end_effector", "force_command", "desired_end_effector",
                       "actual_end_effector", "tracking_error", "/clock")


def instance_topics(namespace: str, known: dict | None = None,
                    topics: Iterable[str] = ARCHITECTURE_TOPICS) -> tuple[list[str], dict | None]:
    """``topics`` and ``known`` subscriptions of the instance in ``namespace``, as the launchers remap them:
    :data:`~pantograph_control.tools.launcher.GLOBAL_TOPICS` are global in ``/pantograph``, else inside it."""
    if namespace.strip("/") == "pantograph":
        return list(topics), known
    from pantograph_control.tools.launcher import GLOBAL_TOPICS  # the topics the launchers move into a namespace

    inside = lambda topic: topic.lstrip("/") if topic in GLOBAL_TOPICS else topic  # noqa: E731
    return [inside(t) for t in topics], ({inside(k): v for k, v in known.items()} if known else known)


def resolve_topics(topics: Iterable[str], namespace: str = "/pantograph") -> list[str]:
    """Absolute topic names: relative names are put under ``namespace``."""
    namespace = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return list(dict.fromkeys(topic if topic.startswith("/") else f"{namespace}/{topic}" for topic in topics))


def reader_qos(offered: list, depth: int):
    """The recorder's request for publishers offering ``offered`` (rosbag2's adaptation): reliable and keep all
    if all offer reliable, else best effort of ``depth``; transient local if all offer it."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if reliable else HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def architecture_subscriptions(clock_mode: str) -> dict[str, tuple]:
    """``{topic: (type, QoS)}`` of every topic of docs/architecture.md in ``clock_mode``, with the nodes' own
    QoS (:mod:`pantograph_control.nodes.qos`), so the subscriptions match before the first message."""
    from pantograph_control.nodes.qos import topic_qos

    qos = topic_qos(clock_mode)
    known = {
        "joint_states": ("sensor_msgs/msg/JointState", qos.joint_states),
        "end_effector": ("geometry_msgs/msg/PointStamped", qos.end_effector),
        "force_command": ("sensor_msgs/msg/JointState", qos.force_command),
        "trajectory": ("trajectory_msgs/msg/JointTrajectory", qos.trajectory),
        "desired_end_effector": ("geometry_msgs/msg/PointStamped", qos.monitor),
        "actual_end_effector": ("geometry_msgs/msg/PointStamped", qos.monitor),
        "tracking_error": ("geometry_msgs/msg/Vector3Stamped", qos.monitor),
        "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", qos.diagnostics),
    }
    if clock_mode == "lockstep":
        known["/clock"] = ("rosgraph_msgs/msg/Clock", qos.clock)
    return known
