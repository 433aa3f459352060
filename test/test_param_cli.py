"""pantograph_param (tools/param.py): the nodes' parameter services from the command line, as ``ros2 param``."""

from __future__ import annotations

import threading

import pytest
import yaml

from ros_harness import *  # noqa: F401,F403
from pantograph_control.tools import param

pytestmark = pytest.mark.ros


@pytest.fixture
def controller(ros_context):
    """A lockstep controller node (/pantograph/controller_node) spinning on a thread of its own."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from pantograph_control.nodes.controller_node import ControllerNode

    node = ControllerNode(parameter_overrides=[Parameter("clock_mode", value="lockstep")], context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield node
    finally:
        executor.shutdown(timeout_sec=2.0)
        thread.join(2.0)
        node.destroy_node()


def run(ros_context, capsys, *argv):
    code = param.main(["--wait", "10", *argv], context=ros_context)
    out, err = capsys.readouterr()
    return code, out, err


def test_names_and_values_are_read_as_ros2_param_reads_them():
    assert param.node_path("controller_node", "/pantograph") == "/pantograph/controller_node"
    assert param.node_path("/arm2/controller_node", "/pantograph") == "/arm2/controller_node"
    with pytest.raises(ValueError, match="a node name is expected"):
        param.node_path("", "/pantograph")
    assert param.parse_value("[80, 80, 80]", [78.0, 78.0, 78.0]) == [80.0, 80.0, 80.0]  # a double array
    assert param.parse_value("80", 78.0) == 80.0 and isinstance(param.parse_value("80", 78.0), float)
    assert param.parse_value("5", 3) == 5 and param.parse_value("nric", "ffopid") == "nric"
    assert param.parse_value("true", False) is True


def test_get_set_and_dump_go_through_the_node_and_its_validation(ros_context, capsys, controller):
    kp = list(controller.get_parameter("controller.ffopid.Kp").value)
    code, out, _ = run(ros_context, capsys, "get", "controller_node", "controller.type", "controller.ffopid.Kp")
    assert code == 0 and f"controller.ffopid.Kp: {kp}" in out and "controller.type: ffopid" in out

    # Kp and Ki in one request, Ki first: Ki alone breaks Choi's condition (Kp^2 > 2 Ki) at the current Kp,
    # and the node's retry after the other values of the request accepts it.
    new_kp = [round(1.5 * v, 3) for v in kp]
    new_ki = [round(0.45 * v * v, 3) for v in new_kp]
    assert any(2 * i >= p * p for i, p in zip(new_ki, kp))  # refused if it were set alone
    code, out, err = run(ros_context, capsys, "set", "controller_node", "controller.ffopid.Ki", str(new_ki),
                         "controller.ffopid.Kp", str(new_kp))
    assert code == 0, err
    assert list(controller.get_parameter("controller.ffopid.Kp").value) == new_kp
    assert list(controller.get_parameter("controller.ffopid.Ki").value) == new_ki

    # A refused value: the node's reason, exit 2, nothing changed.
    code, _, err = run(ros_context, capsys, "set", "controller_node", "controller.ffopid.Kp", "[1.0, 1.0]")
    assert code == param.REFUSED and "refused" in err and "3 entries" in err
    assert list(controller.get_parameter("controller.ffopid.Kp").value) == new_kp
    code, _, err = run(ros_context, capsys, "set", "controller_node", "controller.ffopid.Kq", "1.0")
    assert code == param.REFUSED and "unknown parameter(s) ['controller.ffopid.Kq']" in err
    code, _, err = run(ros_context, capsys, "set", "controller_node", "controller.ffopid.Kp")
    assert code == param.REFUSED and "NAME VALUE pairs" in err

    code, out, _ = run(ros_context, capsys, "dump", "controller_node")
    document = yaml.safe_load(out)["/pantograph/controller_node"]["ros__parameters"]
    assert code == 0 and document["controller"]["ffopid"]["Kp"] == new_kp and document["clock_mode"] == "lockstep"
    code, out, _ = run(ros_context, capsys, "list", "controller_node")
    assert code == 0 and "controller.ffopid.Kp  (double_array)" in out


def test_a_node_that_does_not_answer_is_exit_1(ros_context, capsys):
    code = param.main(["--wait", "0.3", "get", "no_such_node", "x"], context=ros_context)
    assert code == param.NO_ANSWER and "no node /pantograph/no_such_node answers" in capsys.readouterr().err
