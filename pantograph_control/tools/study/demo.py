"""The short demo: one representative case through the nodes, recorded to a bag and reported."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from pantograph_control.tools.study.outputs import mm as _mm
from pantograph_control.tools.study.plan import PAPER_CONTROLLER, Case, load_paper_table, paper_value
from pantograph_control.tools.study.nodes import run_through_nodes
from pantograph_control.tools.study.runners import StudySettings, load_study_settings, simulate_case

__all__ = ["DEMO_CASE", "run_demo", "write_series_bag"]

DEMO_CASE = Case(PAPER_CONTROLLER, "sine_20", 4.0)


def run_demo(out_dir, study: StudySettings | None = None) -> int:
    """One representative case (FFOPID, sine_20, 4 kg): run, record, report; print where things are."""
    study = study if study is not None else load_study_settings()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    print(f"demo: {DEMO_CASE.run_id}, output in {out}", file=sys.stderr)
    try:
        print("demo: starting the recorder, then the plant, controller and trajectory nodes (lockstep)",
              file=sys.stderr)
        output = run_through_nodes(DEMO_CASE, study, bag_dir=out / "bag", progress=True)
        if output.record.status != "ok":
            print(f"demo: the run through the nodes did not complete: {output.record.message}", file=sys.stderr)
        how = "through the nodes in lockstep"
    except Exception as exc:  # noqa: BLE001 - a demo shows something rather than nothing
        # No rclpy, or the nodes failed: the same case in-process, written as the node topics.
        print(f"demo: the run through the nodes failed ({exc}); running in-process instead", file=sys.stderr)
        output = simulate_case(DEMO_CASE, study)
        write_series_bag(out / "bag", output.series, study.config_files)
        how = "in-process (PyBullet plant), written to a bag of the node topics"
    r = output.record
    r.paper_max_ee_error_m = paper_value(load_paper_table(), DEMO_CASE)
    from pantograph_control.tools.report import main as report_main

    status = report_main([str(out / "bag"), "--out", str(out / "report"), "--labels", DEMO_CASE.controller,
                          "--title", DEMO_CASE.run_id, "--end-s", f"{r.duration_s:.6f}", "--animation"])
    if status:
        return status
    print(f"\n{r.run_id} ({how}): max |e| = {_mm(r.max_ee_error_m)} mm "
          f"(paper: {_mm(r.paper_max_ee_error_m)} mm), RMS {_mm(r.rms_ee_error_m)} mm, "
          f"peak force {' / '.join(f'{v:.0f}' for v in r.peak_force_N)} N")
    print(f"bag:    {out / 'bag'}")
    print(f"table:  {out / 'report' / 'report.md'}")
    print(f"plots:  {out / 'report'}/ee_path.png, joint_error.png, forces.png")
    print(f"movie:  {out / 'report' / 'animation.gif'} (the mechanism moving, no viewer needed)")
    return 0


def write_series_bag(bag, series: dict, params_files=()) -> None:
    """Write a run's time series as the node topics would carry them (rosbag2, MCAP), stamped with the
    simulated times as a lockstep bag is; ``params_files`` (layered; none: the package's) are written beside it as
    ``params.yaml``, one document of the parameters the run used."""
    import shutil

    import yaml
    from rosbags.typesys import Stores, get_typestore

    from pantograph_control.core.kinematics import SLIDER_JOINTS
    from pantograph_control.core.parameter_file import read_parameter_files
    from pantograph_control.tools.recording import bag_writer

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    keep = np.asarray(series["t_s"]) >= 0
    t, E_des, E, f, q = (np.asarray(series[k])[keep] for k in ("t_s", "ee_desired_m", "ee_actual_m", "force_N", "q_m"))
    bag = Path(bag)
    if bag.exists():
        shutil.rmtree(bag)
    joints, point = "sensor_msgs/msg/JointState", "geometry_msgs/msg/PointStamped"
    vector = "geometry_msgs/msg/Vector3Stamped"
    kinds = {"joint_states": joints, "force_command": joints, "desired_end_effector": point,
             "actual_end_effector": point, "tracking_error": vector}
    empty = np.zeros(0)
    with bag_writer(bag, "mcap") as writer:
        conns = {k: writer.add_connection(f"/pantograph/{k}", v, typestore=ts) for k, v in kinds.items()}
        for i in range(len(t)):
            ns = int(round(t[i] * 1e9))
            header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                              frame_id="world")
            msgs = {
                "joint_states": T[joints](header=header, name=list(SLIDER_JOINTS), position=q[i], velocity=empty,
                                          effort=f[i]),
                "force_command": T[joints](header=header, name=list(SLIDER_JOINTS), position=empty, velocity=empty,
                                           effort=f[i]),
                "desired_end_effector": T[point](header=header, point=T["geometry_msgs/msg/Point"](*E_des[i])),
                "actual_end_effector": T[point](header=header, point=T["geometry_msgs/msg/Point"](*E[i])),
                "tracking_error": T[vector](header=header, vector=T["geometry_msgs/msg/Vector3"](*(E_des[i] - E[i]))),
            }
            for k, v in kinds.items():
                writer.write(conns[k], ns, ts.serialize_cdr(msgs[k], v))
    merged = read_parameter_files(list(params_files) or [None])
    (bag / "params.yaml").write_text(yaml.safe_dump({"/**": {"ros__parameters": merged}}, sort_keys=False))
