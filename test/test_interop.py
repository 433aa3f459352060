"""ros2_control interop and the one-source rule, without nodes (milliseconds).

The rule (:class:`pantograph_sim.command_source.ExclusiveSource`) and the name mapping
(:class:`pantograph_control.nodes.conversions.JointMap`); test_interop_nodes.py runs them
through the real nodes against peers written to ros2_control's message types and topics.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pantograph_control.core.node_settings import InteropSettings
from pantograph_control.core.schema import ConfigError
from pantograph_sim.command_source import ExclusiveSource, source_node

MS = 1_000_000
A, B = "/pantograph/controller_node#aaaa", "/other/controller_node#bbbb"


def test_the_first_source_keeps_control_and_the_second_is_refused_and_counted():
    rule = ExclusiveSource(release_after_ns=500 * MS)
    assert rule.admit(A, 0)
    assert not rule.admit(B, 1 * MS) and rule.first_refusal(B)
    assert not rule.admit(B, 2 * MS) and not rule.first_refusal(B)  # warned once
    assert rule.admit(A, 3 * MS)
    assert not rule.admit("", 4 * MS)  # an unnamed source is another source too
    assert rule.owner == A and rule.refused == {B: 2, "": 1} and rule.refused_total == 3
    report = rule.report()
    assert report["command_source"] == "/pantograph/controller_node"
    assert report["refused_other_source"] == "3" and "/other/controller_node: 2" in report["refused_sources"]


def test_a_silent_owner_has_gone_away_and_the_next_source_takes_over():
    rule = ExclusiveSource(release_after_ns=500 * MS)
    assert rule.admit(A, 0)
    assert not rule.admit(B, 500 * MS)  # exactly the release time: still the owner's
    assert rule.admit(B, 501 * MS) and rule.owner == B and rule.takeovers == 1
    assert not rule.admit(A, 502 * MS)  # the old owner, back, is now the second source


def test_an_owner_whose_node_left_the_graph_has_gone_away_at_once():
    present = {"/pantograph/controller_node": True}
    asked = []

    def owner_present(node):
        asked.append(node)
        return present[node]

    rule = ExclusiveSource(release_after_ns=10_000 * MS, owner_present=owner_present, recheck_ns=100 * MS)
    assert rule.admit(A, 0)
    assert not rule.admit(B, 1 * MS) and asked == ["/pantograph/controller_node"]
    present["/pantograph/controller_node"] = False
    assert not rule.admit(B, 50 * MS)  # not asked again within recheck_ns
    assert len(asked) == 1
    assert rule.admit(B, 101 * MS) and rule.owner == B and len(asked) == 2


def test_an_unnamed_owner_goes_away_by_silence_only():
    rule = ExclusiveSource(release_after_ns=100 * MS, owner_present=lambda node: pytest.fail("asked"))
    assert rule.admit("", 0)
    assert not rule.admit(B, 50 * MS)
    assert rule.admit(B, 151 * MS)


def test_bad_rule_parameters_are_refused():
    with pytest.raises(ValueError, match="release_after_ns"):
        ExclusiveSource(0)
    with pytest.raises(ValueError, match="recheck_ns"):
        ExclusiveSource(1, recheck_ns=-1)
    assert source_node(A) == "/pantograph/controller_node" and source_node("") == ""


# ---------------------------------------------------------------- JointMap (messages, no node)
def _state(names, position, velocity, effort=()):
    from sensor_msgs.msg import JointState

    msg = JointState(name=list(names), position=list(position), velocity=list(velocity), effort=list(effort))
    msg.header.stamp.sec, msg.header.stamp.nanosec = 2, 5
    return msg


def test_a_joint_state_is_read_by_name_in_any_order_and_other_joints_are_ignored():
    from pantograph_control.nodes import conversions as cv

    names = cv.JointMap(InteropSettings(joint_names="rail_x, rail_y, rail_z"))
    msg = _state(["gripper", "rail_z", "rail_x", "rail_y"], [9.0, 0.3, 0.1, 0.2], [9.0, 3.0, 1.0, 2.0])
    stamp, q, qd = names.parse_state(msg)
    assert stamp == 2_000_000_005
    np.testing.assert_array_equal(q, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(qd, [1.0, 2.0, 3.0])
    command = _state(["rail_y", "rail_z", "rail_x"], [], [], [20.0, 30.0, 10.0])
    np.testing.assert_array_equal(names.parse_efforts(command), [10.0, 20.0, 30.0])


@pytest.mark.parametrize("names, position, velocity, kind", [
    (["rail_x", "rail_y"], [0.0, 0.0], [0.0, 0.0], "names"),  # a joint missing
    (["rail_x", "rail_y", "rail_z"], [0.0, 0.0, 0.0], [], "size"),  # no velocities
    (["rail_x", "rail_y", "rail_z"], [0.0, math.nan, 0.0], [0.0, 0.0, 0.0], "nonfinite"),
])
def test_a_joint_state_that_does_not_carry_the_sliders_is_refused_with_its_kind(names, position, velocity, kind):
    from pantograph_control.nodes import conversions as cv

    with pytest.raises(cv.ConversionError) as refused:
        cv.JointMap(InteropSettings(joint_names="rail_x, rail_y, rail_z")).parse_state(
            _state(names, position, velocity))
    assert refused.value.kind == kind


def test_effort_commands_follow_the_effort_controllers_joint_order():
    from pantograph_control.nodes import conversions as cv

    names = cv.JointMap(InteropSettings(joint_names="rail_x, rail_y, rail_z", command_joints="rail_z, rail_x, rail_y"))
    assert list(names.commands(np.array([1.0, 2.0, 3.0])).data) == [3.0, 1.0, 2.0]
    state = names.state(7, [0.1, 0.2, 0.3], [0.0] * 3, [1.0, 2.0, 3.0])
    assert list(state.name) == ["rail_x", "rail_y", "rail_z"] and list(state.effort) == [1.0, 2.0, 3.0]


@pytest.mark.parametrize("joint_names, command_joints, match", [
    ("a, b", "", "3 joints"),
    ("a, a, b", "", "twice"),
    ("a, b, c", "a, b, d", "any order"),
    ("a, , c", "", "separated by commas"),
])
def test_bad_interop_names_are_refused_with_the_key(joint_names, command_joints, match):
    from pantograph_control.nodes import conversions as cv

    with pytest.raises(ConfigError, match=match):
        cv.JointMap(InteropSettings(joint_names=joint_names, command_joints=command_joints))
