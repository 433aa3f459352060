"""Per-message cost of the interop paths and the one-source rule, in thread CPU and nominal ID calls.

``ExclusiveSource.admit`` (the plant's check of each force command), ``JointMap.parse_state`` of a
four-joint joint_state_broadcaster message against the package's ``parse_joint_state``,
``JointMap.commands`` and ``NominalModel.inverse_dynamics(list, out=buf)``. Writes ``bench/results/interop.json``.
"""

from __future__ import annotations

import numpy as np

from _common import bench_parser, median_thread_cpu_ns, write_result
from pantograph_control.core.settings import TABLE1_MASSES
from pantograph_control.core.dynamics import NominalModel
from pantograph_control.core.loop_health import measure_nominal_id_call_ns
from pantograph_control.core.node_settings import InteropSettings


def main(argv=None) -> dict:
    parser = bench_parser(__doc__, "interop.json", no_write=True)
    parser.add_argument("--repeats", type=int, default=200, help="timed batches per case")
    parser.add_argument("--inner", type=int, default=50, help="calls per timed batch")
    args = parser.parse_args(argv)

    from sensor_msgs.msg import JointState

    from pantograph_control.nodes import conversions as cv
    from pantograph_sim.command_source import ExclusiveSource

    model = NominalModel(TABLE1_MASSES, payload=4.0)
    q, qd, qdd, out = [0.15, 0.0, 0.0], [0.1, 0.2, 0.3], [1.0, 2.0, 3.0], np.empty(3)
    rule = ExclusiveSource(500_000_000)
    owner = "/pantograph/controller_node#0123abcd"
    rule.admit(owner, 0)
    names = cv.JointMap(InteropSettings(joint_names="rail_x, rail_y, rail_z", command_joints="rail_z, rail_x, rail_y"))
    broadcast = JointState(name=["gripper", "rail_z", "rail_y", "rail_x"], position=[0.0, 0.0, 0.0, 0.15],
                           velocity=[0.0, 0.3, 0.2, 0.1], effort=[0.0] * 4)
    own = cv.joint_state_msg(0, q, qd, [0.0] * 3)
    force = np.array([-165.0, -198.0, 0.0])
    cases = {
        "inverse_dynamics(list, out=buf)": lambda: model.inverse_dynamics(q, qd, qdd, out),
        "ExclusiveSource.admit (owner)": lambda: rule.admit(owner, 1),
        "JointMap.parse_state (4 joints, by name)": lambda: names.parse_state(broadcast),
        "parse_joint_state (package's own)": lambda: cv.parse_joint_state(own),
        "JointMap.commands (Float64MultiArray)": lambda: names.commands(force),
    }
    medians = {name: median_thread_cpu_ns(fn, args.repeats, args.inner) for name, fn in cases.items()}
    unit = measure_nominal_id_call_ns()
    result = {name: {"thread_cpu_us": ns * 1e-3, "id_calls": ns / unit} for name, ns in medians.items()}
    for name, figures in result.items():
        print(f"{name:45s} {figures['thread_cpu_us']:7.2f} us  {figures['id_calls']:6.2f} ID calls")
    write_result(args.out, result)
    return result


if __name__ == "__main__":
    main()
