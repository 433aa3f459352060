"""The report reads a synthetic bag, writes the plots and the right numbers, and refuses incomplete bags."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from pantograph_control.tools.report import ReportError, main, read_bag

MAG = np.array([5.75, -4.75, -4.75])
RATE_HZ = 1000.0
N = 400


def _synthetic_run(phase: float = 0.0):
    """Known series: desired path, actual = desired - error, forces with a known step."""
    t = np.arange(N) / RATE_HZ
    desired = np.column_stack([0.855 + 0.01 * np.sin(2 * t), -0.0145 + 0.02 * np.sin(6 * t), 0.03 * np.cos(20 * t)])
    error = np.column_stack([1e-3 * np.exp(-t / 0.02) + 1e-4 * np.sin(50 * t + phase),
                             -2e-4 * np.cos(30 * t), 5e-5 * np.ones(N)])
    actual = desired - error
    force = np.column_stack([-165.0 + 10 * np.sin(5 * t), -198.0 + 0 * t, 0.03 + 1500.0 * (t > 0.35)])
    return t, desired, actual, error, force


def _write_bag(path, topics=("joint_states", "force_command", "desired_end_effector",
                             "actual_end_effector", "tracking_error"), storage="mcap", phase=0.0,
               true_offset_m=None, drop=None, clock_mode=None):
    """A bag of the synthetic run; ``drop={topic: indices}`` leaves samples out, ``clock_mode`` is noted."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    Time = ts.types["builtin_interfaces/msg/Time"]
    Header = ts.types["std_msgs/msg/Header"]
    JointState = ts.types["sensor_msgs/msg/JointState"]
    PointStamped = ts.types["geometry_msgs/msg/PointStamped"]
    Point = ts.types["geometry_msgs/msg/Point"]
    Vector3Stamped = ts.types["geometry_msgs/msg/Vector3Stamped"]
    Vector3 = ts.types["geometry_msgs/msg/Vector3"]
    t, desired, actual, error, force = _synthetic_run(phase)
    names = ["slider_x", "slider_y", "slider_z"]
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    drop = drop or {}
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        if clock_mode:
            writer.set_custom_data("pantograph.clock_mode", clock_mode)
        types = {"joint_states": JointState, "force_command": JointState, "desired_end_effector": PointStamped,
                 "actual_end_effector": PointStamped, "tracking_error": Vector3Stamped,
                 "end_effector": PointStamped}
        if true_offset_m is not None:  # the plant's true E: the measured one minus a known offset
            topics = (*topics, "end_effector")
        conns = {k: writer.add_connection(f"/pantograph/{k}", types[k].__msgtype__, typestore=ts) for k in topics}
        for i in range(N):
            ns = 5 * 10**9 + int(round(t[i] * 1e9))  # the run starts at t = 5 s (sim time)
            header = Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="world")
            msgs = {
                "joint_states": JointState(header=header, name=names, position=actual[i] / MAG,
                                           velocity=np.zeros(3), effort=force[i]),
                # Reversed joint order: the report must order by name.
                "force_command": JointState(header=header, name=names[::-1], position=np.zeros(0),
                                            velocity=np.zeros(0), effort=force[i][::-1].copy()),
                "desired_end_effector": PointStamped(header=header, point=Point(*desired[i])),
                "actual_end_effector": PointStamped(header=header, point=Point(*actual[i])),
                "tracking_error": Vector3Stamped(header=header, vector=Vector3(*error[i])),
                "end_effector": PointStamped(
                    header=header, point=Point(*(actual[i] - (0.0 if true_offset_m is None else true_offset_m)))),
            }
            for k in topics:
                if i not in drop.get(k, ()):
                    writer.write(conns[k], ns + 1000, ts.serialize_cdr(msgs[k], types[k].__msgtype__))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_report_numbers_and_files(tmp_path, storage):
    bag = tmp_path / "ffopid"
    _write_bag(bag, storage=storage)
    out = tmp_path / "report"
    assert main([str(bag), "--out", str(out), "--transient-s", "0.1"]) == 0
    for name in ("ee_path.png", "joint_error.png", "forces.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    text = (out / "report.md").read_text()

    # Independent expectation, by plain loops.
    t, _, _, error, force = _synthetic_run()
    norms = [math.sqrt(sum(c * c for c in row)) for row in error]
    want_max = max(norms)
    want_rms = math.sqrt(sum(v * v for v in norms) / len(norms))
    want_steady_max = max(v for v, ti in zip(norms, t) if ti >= 0.1)
    want_peak = [max(abs(row[i]) for row in force) for i in range(3)]
    row = next(line for line in text.splitlines() if line.startswith("| ffopid"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert float(cells[1]) == pytest.approx(want_max, rel=2e-3)
    assert float(cells[2]) == pytest.approx(want_rms, rel=2e-3)
    assert float(cells[4]) == pytest.approx(want_steady_max, rel=2e-3)
    peaks = [float(v) for v in cells[6].split("/")]
    assert peaks == pytest.approx(want_peak, abs=0.06)
    saturated = sum(1 for ti in t if ti > 0.35) / len(t)
    assert float(cells[8]) == pytest.approx(100 * saturated, abs=0.06)

    run = read_bag(bag)
    assert run.t_s[0] == 0.0 and run.t_s[-1] == pytest.approx((N - 1) / RATE_HZ)
    assert run.info["time_base"] == "header.stamp"
    # slider-space error = q_des - q, computed two ways
    q_des = run.ee_desired_m / MAG
    np.testing.assert_allclose(run.joint_error_m, q_des - run.joint_q_m, atol=1e-12)


def test_report_overlays_several_bags(tmp_path):
    _write_bag(tmp_path / "ipid", phase=1.0)
    _write_bag(tmp_path / "nric", phase=2.0)
    out = tmp_path / "out"
    assert main([str(tmp_path / "ipid"), str(tmp_path / "nric"), "--out", str(out),
                 "--labels", "IPID", "NRIC"]) == 0
    text = (out / "report.md").read_text()
    assert re.search(r"^\| IPID \|", text, re.M) and re.search(r"^\| NRIC \|", text, re.M)


def test_report_refuses_bag_without_topics(tmp_path, capsys):
    bag = tmp_path / "partial"
    _write_bag(bag, topics=("joint_states", "desired_end_effector"))
    with pytest.raises(ReportError) as info:
        read_bag(bag)
    message = str(info.value)
    for topic in ("/pantograph/force_command", "/pantograph/actual_end_effector", "/pantograph/tracking_error"):
        assert topic in message.split("the report needs")[0]
    assert "/pantograph/joint_states (sensor_msgs/msg/JointState" in message  # what it found
    assert main([str(bag), "--out", str(tmp_path / "o")]) == 2
    assert "missing topic" in capsys.readouterr().err
    assert not (tmp_path / "o" / "report.md").exists()


def test_lockstep_bag_with_a_gap_is_refused_with_the_reason(tmp_path, capsys):
    bag = tmp_path / "lockstep"
    _write_bag(bag, drop={"force_command": range(100, 105)}, clock_mode="lockstep")
    with pytest.raises(ReportError) as info:
        read_bag(bag)
    message = str(info.value)
    assert "/pantograph/force_command misses 5 of 400 samples" in message
    assert "t = 0.1000 s" in message
    assert main([str(bag), "--out", str(tmp_path / "o")]) == 2
    assert "lockstep bag must hold every control period" in capsys.readouterr().err
    assert not (tmp_path / "o" / "report.md").exists()


def test_gaps_are_left_out_and_flagged_never_interpolated(tmp_path):
    """Real time (or --allow-gaps): the missing instants are dropped from every series and listed."""
    bag = tmp_path / "realtime"
    dropped = set(range(100, 105)) | {250}
    _write_bag(bag, drop={"force_command": range(100, 105), "desired_end_effector": [250]})
    run = read_bag(bag)
    assert len(run.t_s) == N - len(dropped)
    assert run.gaps_s == [(pytest.approx(0.100), pytest.approx(0.104)), (pytest.approx(0.250), pytest.approx(0.250))]
    checks = {c.topic: c for c in run.checks}
    assert checks["/pantograph/force_command"].missing == 5
    assert checks["/pantograph/desired_end_effector"].missing == 1
    assert checks["/pantograph/tracking_error"].missing == 0

    # The metrics are over the recorded instants only, against an independent loop.
    _, _, _, error, force = _synthetic_run()
    kept = [i for i in range(N) if i not in dropped]
    np.testing.assert_allclose(run.ee_error_m, error[kept], rtol=0, atol=1e-15)
    assert np.array_equal(run.force_N, force[kept])
    out = tmp_path / "report"
    assert main([str(bag), "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| realtime |"))
    assert "2 gaps, 6 samples missing" in row
    assert "| realtime | /pantograph/force_command | 395 | 395 | 400 | 5 | 0.100-0.104 |" in text
    norms = [math.sqrt(sum(c * c for c in error[i])) for i in kept]
    assert float(row.split("|")[2]) == pytest.approx(max(norms), rel=2e-3)
    # --allow-gaps reports a lockstep bag the same way.
    _write_bag(tmp_path / "lockstep", drop={"force_command": range(100, 105)}, clock_mode="lockstep")
    assert main([str(tmp_path / "lockstep"), "--out", str(tmp_path / "o2"), "--allow-gaps"]) == 0


def test_decimated_monitoring_topics_are_checked_on_their_own_period(tmp_path):
    """``monitor_decimation: 10``: the monitors every 10th period are complete, not 90 % missing."""
    off = [i for i in range(N) if i % 10]
    bag = tmp_path / "decimated"
    _write_bag(bag, drop={k: off for k in ("desired_end_effector", "actual_end_effector", "tracking_error")},
               clock_mode="lockstep")
    run = read_bag(bag)  # a lockstep bag: it would be refused if a sample were taken as missing
    assert run.gaps_s == [] and all(c.missing == 0 for c in run.checks)
    assert {c.topic: c.expected for c in run.checks}["/pantograph/tracking_error"] == N // 10
    assert run.period_s == pytest.approx(0.01) and len(run.t_s) == N // 10


def _realtime_decimated_keep(steps):
    """Indices (ms) of a decimated monitor in real time: one every ``steps[i % len(steps)]`` periods."""
    keep, i, k = [], 0, 0
    while i < N:
        keep.append(i)
        i += steps[k % len(steps)]
        k += 1
    return keep


def test_realtime_decimated_topics_are_checked_on_their_spacing_not_a_grid(tmp_path):
    """Real time skips states: monitors 10-14 ms apart are complete; a 30 ms step is a gap of 2."""
    monitors = ("desired_end_effector", "actual_end_effector", "tracking_error")
    keep = _realtime_decimated_keep([10, 11, 12, 13, 14])
    bag = tmp_path / "rt_complete"
    _write_bag(bag, drop={k: [i for i in range(N) if i not in keep] for k in monitors}, clock_mode="realtime")
    run = read_bag(bag)
    checks = {c.topic: c for c in run.checks}
    assert checks["/pantograph/tracking_error"].samples == len(keep)
    assert all(c.missing == 0 and c.gaps_s == [] for c in run.checks)
    assert run.gaps_s == [] and run.period_s == pytest.approx(0.010) and len(run.t_s) == len(keep)

    # The same stamps but one 30 ms step (two monitor samples lost), and 3 force commands lost.
    holey = [i for i in keep if not 100 < i < 130]
    step = next(b - a for a, b in zip(holey, holey[1:]) if b - a > 20)
    bag = tmp_path / "rt_holes"
    drop = {k: [i for i in range(N) if i not in holey] for k in monitors} | {"force_command": [300, 301, 302]}
    _write_bag(bag, drop=drop, clock_mode="realtime")
    run = read_bag(bag)
    checks = {c.topic: c for c in run.checks}
    assert checks["/pantograph/tracking_error"].missing == round(step / 10) - 1
    assert len(checks["/pantograph/tracking_error"].gaps_s) == 1
    assert checks["/pantograph/force_command"].missing == 3
    assert checks["/pantograph/force_command"].gaps_s == [(pytest.approx(0.300), pytest.approx(0.302))]
    assert checks["/pantograph/joint_states"].missing == 0
    # Lockstep would refuse exactly these stamps: they are off every grid.
    bag = tmp_path / "ls_shifted"
    _write_bag(bag, drop={k: [i for i in range(N) if i not in keep] for k in monitors}, clock_mode="lockstep")
    with pytest.raises(ReportError, match="off the"):
        read_bag(bag)


def test_plot_lines_break_at_a_gap():
    from pantograph_control.tools.report.plots import _broken

    t = np.array([0.0, 0.001, 0.002, 0.005, 0.006])
    v = np.arange(15.0).reshape(5, 3)
    tb, vb = _broken(t, v, period_s=0.001)
    assert np.isnan(tb[3]) and np.isnan(vb[3]).all() and len(tb) == 6
    np.testing.assert_array_equal(vb[[0, 1, 2, 4, 5]], v)


def test_magnification_follows_the_bags_geometry(tmp_path):
    """The slider-space error uses the kinematics' Jacobian of the run's own link lengths."""
    bag = tmp_path / "long_links"
    _write_bag(bag)
    a, b = 0.2, 0.9
    (bag / "params.yaml").write_text(f"/**:\n  ros__parameters:\n    geometry:\n      a_m: {a}\n      b_m: {b}\n")
    run = read_bag(bag)
    np.testing.assert_allclose(run.magnification, [1 + b / a, -b / a, -b / a], rtol=1e-15)
    np.testing.assert_allclose(run.joint_error_m * run.magnification, run.ee_error_m, rtol=1e-15)


def test_animation_draws_the_mechanism_frames(tmp_path):
    from PIL import Image

    from pantograph_control.tools.report.plots import animate_run

    _write_bag(tmp_path / "bag")
    path = animate_run(read_bag(tmp_path / "bag"), tmp_path / "run.gif", max_frames=8)
    with Image.open(path) as gif:
        assert gif.format == "GIF" and gif.n_frames == 8
        first = np.asarray(gif.convert("RGB")).copy()
        gif.seek(7)
        last = np.asarray(gif.convert("RGB"))
    assert (first != last).any()  # the mechanism moved


def test_error_is_measured_against_the_plants_true_end_effector_when_recorded(tmp_path):
    """With noise, the controller's actual_end_effector is noisy; the plant's end_effector is the truth."""
    offset = np.array([2e-3, 0.0, 0.0])  # the measured E is off the true one by 2 mm in x
    _write_bag(tmp_path / "with_truth", true_offset_m=offset)
    _write_bag(tmp_path / "without")
    truth = read_bag(tmp_path / "with_truth")
    plain = read_bag(tmp_path / "without")
    _, desired, actual, error, _ = _synthetic_run()
    np.testing.assert_allclose(plain.ee_error_m, error, atol=1e-15)
    np.testing.assert_allclose(truth.ee_actual_m, actual - offset, atol=1e-15)
    np.testing.assert_allclose(truth.ee_error_m, error + offset, atol=1e-12)
    assert truth.info["error_against"].startswith("plant") and not plain.info["error_against"].startswith("plant")


def test_a_bag_of_another_namespace_is_refused_with_the_namespace_to_use(tmp_path):
    """The nodes ran in /pantograph, the reader was told /arm2: the error names --namespace /pantograph."""
    bag = tmp_path / "bag"
    _write_bag(bag)
    with pytest.raises(ReportError, match=r"try --namespace /pantograph\)"):
        read_bag(bag, namespace="/arm2")
    assert read_bag(bag, namespace="/pantograph").t_s.size  # and that namespace reads
