"""``pantograph_goal X Y Z [--duration D]``: send the arm's end-effector to a point (the pip install's ``ros2 topic pub``).

Publishes a ``PointStamped`` on ``<namespace>/goal`` (as fast as ``motion.*`` allows) or, with
``--duration``, a one-point ``MultiDOFJointTrajectory`` on ``<namespace>/cartesian_trajectory``; then
prints whether ``motion_state`` counted it accepted (exit 0) or refused and why (exit 2); exit 1 if no
trajectory node answers within ``--wait`` seconds.
"""

from __future__ import annotations

import argparse
import sys
import time


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pantograph_goal", description=__doc__.split("\n\n")[0])
    for axis in "xyz":
        p.add_argument(axis, type=float, help=f"end-effector {axis} in frame world [m]")
    p.add_argument("--duration", type=float, default=None,
                   help="reach the point this long from now [s] (default: as fast as motion.* allows)")
    p.add_argument("--namespace", default="/pantograph", help="namespace of the trajectory node (default %(default)s)")
    p.add_argument("--wait", type=float, default=5.0,
                   help="how long to wait for the trajectory node and its answer [s] (default %(default)s)")
    return p


def goal_message(x: float, y: float, z: float, duration_s: float | None):
    """``(topic, message)``: the goal point, or a one-point Cartesian trajectory reached after ``duration_s``."""
    from builtin_interfaces.msg import Duration
    from geometry_msgs.msg import PointStamped, Transform
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    if duration_s is None:
        msg = PointStamped()
        msg.header.frame_id = "world"
        msg.point.x, msg.point.y, msg.point.z = x, y, z
        return "goal", msg
    if not duration_s > 0.0:
        raise ValueError(f"--duration must be > 0 s, got {duration_s}")
    transform = Transform()
    transform.translation.x, transform.translation.y, transform.translation.z = x, y, z
    sec, nanosec = divmod(int(round(duration_s * 1e9)), 1_000_000_000)
    point = MultiDOFJointTrajectoryPoint(transforms=[transform], time_from_start=Duration(sec=sec, nanosec=nanosec))
    msg = MultiDOFJointTrajectory(joint_names=["end_effector"], points=[point])
    msg.header.frame_id = "world"
    return "cartesian_trajectory", msg


def accepted_text(state: dict) -> str:
    """The line for an accepted command, from ``motion_state``'s values (strings); the goal rounded to 1 um
    as the trajectory node logs it."""
    import ast

    def parsed(key: str, read):
        try:
            return read(state[key])
        except (KeyError, TypeError, ValueError, SyntaxError):
            return None

    goal = parsed("goal_m", lambda v: [round(float(x), 6) for x in ast.literal_eval(str(v))])
    goal = state.get("goal_m") if goal is None else goal
    remaining, end = parsed("remaining_s", float), parsed("end_s", float)
    when = "" if remaining is None else f", arrives in {remaining:.2f} s"
    clock = "" if end is None else f" (t = {end:.3f} s on the trajectory clock)"
    return f"accepted: {state.get('state')}, goal {goal} m{when}{clock}"


def main(argv=None) -> int:
    """Entry point of ``pantograph_goal``."""
    args = _parser().parse_args(argv)
    try:
        topic, msg = goal_message(args.x, args.y, args.z, args.duration)
    except ValueError as exc:
        print(f"pantograph_goal: {exc}", file=sys.stderr)
        return 1
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    rclpy.init()
    node = rclpy.create_node("pantograph_goal", namespace=args.namespace)
    states: list[dict] = []
    node.create_subscription(DiagnosticArray, "motion_state", lambda m: states.append(
        {"state": m.status[0].message, **{kv.key: kv.value for kv in m.status[0].values}}), 10)
    publisher = node.create_publisher(type(msg), topic, 10)
    deadline = time.monotonic() + args.wait

    def spin_until(predicate) -> bool:
        while not predicate():
            if time.monotonic() > deadline:
                return False
            rclpy.spin_once(node, timeout_sec=0.05)
        return True

    try:
        if not spin_until(lambda: publisher.get_subscription_count() > 0 and states):
            print(f"pantograph_goal: no trajectory node answers on {node.get_namespace()}/{topic} "
                  f"and motion_state within {args.wait} s", file=sys.stderr)
            return 1
        before = (states[-1].get("accepted"), states[-1].get("refused"))
        publisher.publish(msg)
        if not spin_until(lambda: (states[-1].get("accepted"), states[-1].get("refused")) != before):
            print(f"pantograph_goal: sent on {topic}; no answer on motion_state within {args.wait} s", file=sys.stderr)
            return 1
        state = states[-1]
        if state.get("refused") != before[1]:
            print(f"refused: {state.get('last_refusal')}")
            return 2
        print(accepted_text(state))
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
