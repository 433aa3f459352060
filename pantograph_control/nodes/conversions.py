"""Message <-> numpy conversions of the pantograph topics (times in integer ns, so grid ticks compare exactly)."""

from __future__ import annotations

from array import array
from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, PointStamped, Vector3Stamped
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from pantograph_control.core.kinematics import SLIDER_JOINTS
from pantograph_control.core.setpoints import SetpointWindow
from pantograph_sim.live_view import PART_STYLES

__all__ = ["WORLD_FRAME", "ConversionError", "time_to_ns", "ns_to_time", "joint_state_msg",
           "parse_joint_state", "force_command_msg", "JointStateWriter", "PointWriter",
           "point_msg", "vector_msg", "window_to_msg",
           "msg_to_window", "MechanismMarkers", "JointMap"]

#: Frame of every end-effector point.
WORLD_FRAME = "world"


class ConversionError(ValueError):
    """A message lacks the expected names, sizes or finite values; ``kind`` (``"names"``, ``"size"``,
    ``"nonfinite"``, ``"other"``) is what receivers count refusals by."""

    def __init__(self, message: str, kind: str = "other"):
        super().__init__(message)
        self.kind = kind


def time_to_ns(stamp: Time | Duration) -> int:
    """Return ``builtin_interfaces/Time`` (or ``Duration``) as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_time(ns: int) -> Time:
    """Return integer nanoseconds as ``builtin_interfaces/Time`` (``ns >= 0``)."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def duration_to_s(duration: Duration) -> float:
    """Return ``builtin_interfaces/Duration`` in seconds."""
    return time_to_ns(duration) * 1e-9


def s_to_duration(seconds: float) -> Duration:
    """Return ``seconds`` (>= 0; a negative value becomes 0) as ``builtin_interfaces/Duration``."""
    sec, nanosec = divmod(max(0, int(round(seconds * 1e9))), 1_000_000_000)
    return Duration(sec=sec, nanosec=nanosec)


def _vector3(values, what: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.shape != (3,):
        raise ConversionError(f"{what} must have 3 entries (x, y, z), got {array.size}", "size")
    if not np.all(np.isfinite(array)):
        raise ConversionError(f"{what} must be finite, got {array.tolist()}", "nonfinite")
    return array


def _check_names(names: Sequence[str], what: str) -> None:
    if tuple(names) != SLIDER_JOINTS:  # another order means a wrong producer (docs/reliability.md)
        raise ConversionError(f"{what} names must be {list(SLIDER_JOINTS)} in this order, got {list(names)}",
                              "names")


def joint_state_msg(stamp_ns: int, q, qd, effort) -> JointState:
    """A new ``joint_states`` message: slider positions [m], velocities [m/s], applied forces [N] at ``stamp_ns``."""
    return JointStateWriter().state(stamp_ns, q, qd, effort)


def parse_joint_state(msg: JointState) -> tuple[int, np.ndarray, np.ndarray]:
    """``(stamp_ns, q [m], qd [m/s])`` of a ``joint_states`` message; :class:`ConversionError` if the names
    are not ``slider_x/y/z`` in order, or a field is missing or not finite."""
    _check_names(msg.name, "joint_states")
    return (
        time_to_ns(msg.header.stamp),
        _vector3(msg.position, "joint_states.position"),
        _vector3(msg.velocity, "joint_states.velocity"),
    )


def force_command_msg(stamp_ns: int, force) -> JointState:
    """A new ``force_command`` message (names + ``effort`` [N], stamped)."""
    return JointStateWriter().command(stamp_ns, force)


class JointStateWriter:
    """One ``joint_states`` / ``force_command`` message, refilled per publication (``publish`` serialises at once)."""

    def __init__(self):
        self.msg = JointState()
        self.msg.name = list(SLIDER_JOINTS)

    def state(self, stamp_ns: int, q, qd, effort) -> JointState:
        """The plant's state [ns, m, m/s, N]."""
        msg = self._stamped(stamp_ns)
        msg.position = _doubles(q)
        msg.velocity = _doubles(qd)
        msg.effort = _doubles(effort)
        return msg

    def command(self, stamp_ns: int, force) -> JointState:
        """A force command [ns, N]."""
        msg = self._stamped(stamp_ns)
        msg.effort = _doubles(force)
        return msg

    def answered(self, stamp_ns: int, q, force) -> JointState:
        """The controller's ``answered_state``: the measured sliders [m] and the command answering them [N]."""
        return self.state(stamp_ns, q, (), force)

    def _stamped(self, stamp_ns: int) -> JointState:
        _set_stamp(self.msg.header.stamp, stamp_ns)
        return self.msg


def _doubles(values) -> array:
    """``array('d')`` of a vector (the float64[] setters' fast path)."""
    return array("d", values.tolist() if isinstance(values, np.ndarray) else values)


def _set_stamp(stamp: Time, stamp_ns: int) -> None:
    stamp.sec, stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)


class PointWriter:
    """One ``PointStamped`` or ``Vector3Stamped`` (``message_type``) in frame ``world``, refilled per publication."""

    def __init__(self, message_type=PointStamped):
        self.msg = message_type()
        self.msg.header.frame_id = WORLD_FRAME
        self._xyz = self.msg.point if message_type is PointStamped else self.msg.vector

    def write(self, stamp_ns: int, values):
        """The message stamped ``stamp_ns`` [ns] holding the 3-vector ``values``."""
        _set_stamp(self.msg.header.stamp, stamp_ns)
        xyz = self._xyz
        xyz.x, xyz.y, xyz.z = values.tolist() if isinstance(values, np.ndarray) else (float(v) for v in values)
        return self.msg


def point_msg(stamp_ns: int, point) -> PointStamped:
    """A new ``PointStamped`` in the ``world`` frame of a 3-vector [m]."""
    return PointWriter(PointStamped).write(stamp_ns, point)


def vector_msg(stamp_ns: int, vector) -> Vector3Stamped:
    """A new ``Vector3Stamped`` in the ``world`` frame of a 3-vector [m]."""
    return PointWriter(Vector3Stamped).write(stamp_ns, vector)


def window_to_msg(window: SetpointWindow) -> JointTrajectory:
    """The ``trajectory`` message of a window: stamped at its first point, ``time_from_start`` the offsets [ns]."""
    start = int(window.times_ns[0])
    msg = JointTrajectory(joint_names=list(SLIDER_JOINTS))
    msg.header.stamp = ns_to_time(start)
    msg.header.frame_id = WORLD_FRAME
    # Bulk conversion (tolist once per field): this runs at the window rate with ~200 points.
    msg.points = [JointTrajectoryPoint(positions=q, velocities=qd, accelerations=qdd,
                                       time_from_start=Duration(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000))
                  for t, q, qd, qdd in zip((window.times_ns - start).tolist(), window.q.tolist(), window.qd.tolist(),
                                           window.qdd.tolist())]
    return msg


def msg_to_window(msg: JointTrajectory) -> SetpointWindow:
    """The :class:`SetpointWindow` of a ``trajectory`` message; :class:`ConversionError` if the names are wrong,
    a point lacks 3 positions, velocities or accelerations, a value is not finite or the times do not increase."""
    _check_names(msg.joint_names, "trajectory")
    points = msg.points
    if not points:
        raise ConversionError("trajectory has no points")
    start = time_to_ns(msg.header.stamp)
    fields = []
    for name in ("positions", "velocities", "accelerations"):
        rows = [getattr(p, name) for p in points]
        bad = next((k for k, row in enumerate(rows) if len(row) != 3), None)
        if bad is not None:
            raise ConversionError(f"trajectory.points[{bad}].{name} must have 3 entries (x, y, z), "
                                  f"got {len(rows[bad])}")
        finite = np.isfinite(values := np.array(rows, dtype=float))
        if not finite.all():
            raise ConversionError(f"trajectory.points[{np.argwhere(~finite)[0][0]}].{name} must be finite")
        fields.append(values)
    try:
        return SetpointWindow(np.array([start + time_to_ns(p.time_from_start) for p in points], np.int64), *fields)
    except ValueError as exc:
        raise ConversionError(f"trajectory: {exc}") from None


class JointMap:
    """The sliders under a robot's joint names (validated ``interop`` settings; ros2_control's topics,
    docs/ros_interface.md): a ``JointState`` read by name (any order, other joints ignored), a command
    ``Float64MultiArray`` in ``interop.command_order``."""

    def __init__(self, interop):
        self.names = tuple(interop.names)
        self._order = list(interop.command_order)
        self._cache: tuple[tuple, list[int]] = ((), [])
        self._state = JointStateWriter()
        self._state.msg.name = list(self.names)
        self.last_commands = Float64MultiArray()

    def _indices(self, msg_names: Sequence[str], what: str) -> list[int]:
        key = tuple(msg_names)
        if key != self._cache[0]:
            missing = [name for name in self.names if name not in key]
            if missing:
                raise ConversionError(f"{what} lacks joint(s) {missing} (interop.joint_names)", "names")
            self._cache = (key, [key.index(name) for name in self.names])
        return self._cache[1]

    def _pick(self, values, indices: list[int], what: str) -> np.ndarray:
        if len(values) <= max(indices):
            raise ConversionError(f"{what} has {len(values)} entries for the joints named", "size")
        return _vector3([values[k] for k in indices], what)

    def parse_state(self, msg: JointState) -> tuple[int, np.ndarray, np.ndarray]:
        """``(stamp_ns, q [m], qd [m/s])`` of the sliders in a robot's joint state (as :func:`parse_joint_state`)."""
        indices = self._indices(msg.name, "joint state")
        return (time_to_ns(msg.header.stamp), self._pick(msg.position, indices, "joint state position"),
                self._pick(msg.velocity, indices, "joint state velocity"))

    def parse_efforts(self, msg: JointState) -> np.ndarray:
        """The sliders' forces [N] of a ``JointState`` command (field ``effort``), by name."""
        return self._pick(msg.effort, self._indices(msg.name, "joint command"), "joint command effort")

    def state(self, stamp_ns: int, q, qd, effort) -> JointState:
        """The sliders' state under the robot's names (one message, refilled)."""
        return self._state.state(stamp_ns, q, qd, effort)

    def commands(self, force) -> Float64MultiArray:
        """The forces [N] as a ``Float64MultiArray`` in the effort controller's joint order (one message, refilled)."""
        self.last_commands.data = array("d", [float(force[k]) for k in self._order])
        return self.last_commands


#: The live view's markers: (namespace, type, scale [m], colour RGBA) in the order of MechanismMarkers.fill.
_MARKERS = tuple(
    (name, kind, *PART_STYLES[name])
    for name, kind in (("links", Marker.LINE_LIST), ("sliders", Marker.CUBE_LIST), ("end_effector", Marker.SPHERE),
                       ("actual_path", Marker.LINE_STRIP), ("desired_path", Marker.LINE_STRIP))
)


class MechanismMarkers:
    """The live view's ``MarkerArray``, built once; :meth:`fill` puts a picture in it (its ``Point`` objects reused)."""

    def __init__(self):
        markers = []
        for index, (namespace, kind, scale, rgba) in enumerate(_MARKERS):
            marker = Marker(ns=namespace, id=index, type=kind, action=Marker.ADD)
            marker.header.frame_id = WORLD_FRAME
            marker.pose.orientation.w = 1.0
            marker.scale.x, marker.scale.y, marker.scale.z = scale
            marker.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
            markers.append(marker)
        self.msg = MarkerArray(markers=markers)
        self._pools: list[list[Point]] = [[] for _ in markers]

    def _points(self, index: int, rows) -> list[Point]:
        pool = self._pools[index]
        values = rows.tolist()
        pool.extend(Point() for _ in range(len(values) - len(pool)))
        for point, (x, y, z) in zip(pool, values):
            point.x, point.y, point.z = x, y, z
        return pool[: len(values)]

    def fill(self, stamp_ns: int, frame) -> MarkerArray:
        """The message of a :class:`pantograph_sim.live_view.MechanismFrame` stamped ``stamp_ns``: links as a
        LINE_LIST, sliders as cubes, E as a sphere, its recent actual and desired paths as LINE_STRIPs [m]."""
        stamp = ns_to_time(stamp_ns)
        links, sliders, end_effector, actual, desired = self.msg.markers
        for marker in self.msg.markers:
            marker.header.stamp = stamp
        links.points = self._points(0, frame.segments)
        sliders.points = self._points(1, frame.sliders)
        position = end_effector.pose.position
        position.x, position.y, position.z = (float(v) for v in frame.end_effector)
        # A LINE_STRIP needs two points: empty until there are two.
        actual.points = self._points(3, frame.actual_path) if len(frame.actual_path) > 1 else []
        desired.points = self._points(4, frame.desired_path) if len(frame.desired_path) > 1 else []
        return self.msg
