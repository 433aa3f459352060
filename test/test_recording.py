"""The recorder writes a standard rosbag2 that an independent reader (mcap + mcap_ros2) reads back.

The publishers run in the test process in their own rclpy context; the recorder
in another; the messages go over real DDS. Nothing here waits on a clock:
the test waits (with a generous bound) for the recorder to have seen what was sent.
The domain is the suite's (conftest.py: derived from the pid, or ``$ROS_DOMAIN_ID``).
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
# The suite's own domain (conftest.py derives it from the pid), so concurrent runs never meet.
DOMAIN = int(os.environ.get("ROS_DOMAIN_ID", 1 + os.getpid() % 100))


def _wait(predicate, bound_s: float = 30.0) -> bool:
    end = time.monotonic() + bound_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


@pytest.fixture
def publisher_node():
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("test_publisher", context=context, namespace="/pantograph",
                           start_parameter_services=False)  # nobody spins it: it could not answer
    yield node
    node.destroy_node()
    context.try_shutdown()


def _joint_state(i: int):
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.header.stamp.sec = 100 + i
    msg.header.stamp.nanosec = 1000 * i
    msg.header.frame_id = "world"
    msg.name = ["slider_x", "slider_y", "slider_z"]
    msg.position = [0.1 + 1e-3 * i, -0.05 * i, 0.02]
    msg.velocity = [0.0, 1.5 * i, -2.0]
    msg.effort = [-165.0 + i, -198.0, 0.03 * i]
    return msg


def _point(i: int):
    from geometry_msgs.msg import PointStamped

    msg = PointStamped()
    msg.header.stamp.sec = 100 + i
    msg.header.frame_id = "world"
    msg.point.x, msg.point.y, msg.point.z = 0.5 + i, -0.25, 1e-4 * i
    return msg


def _trajectory():
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory()
    msg.header.stamp.sec = 7
    msg.joint_names = ["slider_x", "slider_y", "slider_z"]
    for k in range(3):
        point = JointTrajectoryPoint()
        point.positions = [0.1, 0.01 * k, 0.02]
        point.velocities = [0.0, 0.1, 0.0]
        point.accelerations = [0.0, 0.0, 1.0 * k]
        point.time_from_start.nanosec = 1_000_000 * k
        msg.points.append(point)
    return msg


@pytest.mark.ros
def test_recorded_bag_reads_back_with_mcap(tmp_path, publisher_node):
    from geometry_msgs.msg import PointStamped
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from pantograph_control.tools.recording import BagRecorder

    node = publisher_node
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    best_effort = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub_js = node.create_publisher(JointState, "joint_states", reliable)
    pub_ee = node.create_publisher(PointStamped, "actual_end_effector", best_effort)
    pub_traj = node.create_publisher(JointTrajectory, "trajectory", latched)
    # The latched window goes out before the recorder exists: transient local must bring it.
    pub_traj.publish(_trajectory())

    params = tmp_path / "params.yaml"
    params.write_text("/**:\n  ros__parameters:\n    payload_kg: 4.0\n")
    bag = tmp_path / "bag"
    recorder = BagRecorder(bag, ["joint_states", "actual_end_effector", "trajectory"],
                           params_file=params, domain_id=DOMAIN, stamp="header")
    recorder.start()
    try:
        assert recorder.wait_for_topics(timeout_s=30.0), "recorder never subscribed to every topic"
        # Wait until the publishers have matched the recorder's subscriptions, so nothing is lost.
        assert _wait(lambda: pub_js.get_subscription_count() > 0 and pub_ee.get_subscription_count() > 0)
        assert _wait(lambda: recorder.message_count("/pantograph/trajectory") == 1)
        n = 20
        for i in range(n):
            pub_js.publish(_joint_state(i))
            pub_ee.publish(_point(i))
            time.sleep(0.002)  # best effort on localhost: pace it so no sample is overwritten
        assert _wait(lambda: recorder.message_count("/pantograph/joint_states") == n)
        assert _wait(lambda: recorder.message_count("/pantograph/actual_end_effector") == n)
    finally:
        stats = recorder.stop()
    assert stats.message_counts["/pantograph/joint_states"] == n

    # --- the bag directory: standard rosbag2 v9 layout plus the run's parameters
    assert (bag / "metadata.yaml").is_file()
    assert (bag / "params.yaml").read_text() == params.read_text()
    import yaml

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in meta["topics_with_message_count"]}
    assert qos["/pantograph/trajectory"][0]["durability"] == "transient_local"
    assert qos["/pantograph/actual_end_effector"][0]["reliability"] == "best_effort"

    # --- read back with the independent mcap reader
    files = list(bag.glob("*.mcap"))
    assert len(files) == 1
    got: dict[str, list] = {}
    log_times: dict[str, list] = {}
    with open(files[0], "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            got.setdefault(channel.topic, []).append(decoded)
            log_times.setdefault(channel.topic, []).append(message.log_time)

    assert len(got["/pantograph/joint_states"]) == n
    for i, msg in enumerate(got["/pantograph/joint_states"]):
        want = _joint_state(i)
        assert list(msg.name) == list(want.name)
        assert list(msg.position) == list(want.position)
        assert list(msg.velocity) == list(want.velocity)
        assert list(msg.effort) == list(want.effort)
        assert msg.header.frame_id == "world"
        # stamp="header": the bag time is the header stamp
        assert log_times["/pantograph/joint_states"][i] == (100 + i) * 10**9 + 1000 * i
    for i, msg in enumerate(got["/pantograph/actual_end_effector"]):
        assert (msg.point.x, msg.point.y, msg.point.z) == (0.5 + i, -0.25, 1e-4 * i)
    (traj,) = got["/pantograph/trajectory"]
    assert [list(p.accelerations) for p in traj.points] == [[0.0, 0.0, 1.0 * k] for k in range(3)]

    # --- and rosbags' AnyReader (the report's reader) agrees
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as any_reader:
        counts = {c.topic: c.msgcount for c in any_reader.connections}
    assert counts["/pantograph/joint_states"] == n


def test_header_stamp_is_read_from_cdr():
    from rclpy.serialization import serialize_message

    from pantograph_control.tools.recording.lost import header_stamp_ns

    data = serialize_message(_joint_state(3))
    assert header_stamp_ns(data) == 103 * 10**9 + 3000
    assert header_stamp_ns(b"\x00") is None


@pytest.mark.parametrize("kwargs, message", [({"storage": "zip"}, "storage must be 'mcap' or 'sqlite3'"),
                                             ({"period_s": 0.0}, "period_s must be a positive")])
def test_recorder_refuses_an_unknown_storage_and_a_non_positive_period(tmp_path, kwargs, message):
    from pantograph_control.tools.recording.recorder import BagRecorder

    with pytest.raises(ValueError, match=message):
        BagRecorder(tmp_path / "bag", **kwargs)


def test_recover_unclosed_bag(tmp_path):
    """A bag whose writer never closed (SIGKILL) is rewritten from its complete chunks."""
    from rclpy.serialization import serialize_message
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from pantograph_control.tools.recording.writer import recover_bag

    typestore = get_typestore(Stores.ROS2_JAZZY)
    writer = Writer(tmp_path / "broken", version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conn = writer.add_connection("/pantograph/joint_states", "sensor_msgs/msg/JointState",
                                 typestore=typestore)
    for i in range(5):
        writer.write(conn, i + 1, serialize_message(_joint_state(i)))
    writer.storage.close_chunk()  # one complete chunk on disk, then "killed": no summary
    writer.storage.bio.flush()
    writer.write(conn, 99, serialize_message(_joint_state(9)))  # lost with the killed process
    assert recover_bag(tmp_path / "broken", tmp_path / "fixed") == 5
    with AnyReader([tmp_path / "fixed"]) as reader:
        assert sum(c.msgcount for c in reader.connections) == 5
    writer.storage.bio.close()


@pytest.mark.ros
def test_cli_closes_the_bag_on_sigterm(tmp_path):
    """``pantograph_record`` in a subprocess, stopped by SIGTERM: a complete, readable bag."""
    import signal
    import subprocess
    import sys
    from pathlib import Path

    from rosbags.highlevel import AnyReader
    from sensor_msgs.msg import JointState

    import rclpy
    import rclpy.duration
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    domain = DOMAIN
    root = Path(__file__).resolve().parent.parent
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    bag = tmp_path / "bag"
    process = subprocess.Popen(
        [sys.executable, "-m", "pantograph_control.tools.recording", "-o", str(bag), "joint_states"],
        env=env, stderr=subprocess.PIPE, text=True,
    )
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("test_cli_publisher", context=context, namespace="/pantograph",
                             start_parameter_services=False)  # nobody spins it: it could not answer
    try:
        assert "recording" in process.stderr.readline()  # started (blocks until it prints)
        pub = node.create_publisher(JointState, "joint_states", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        assert _wait(lambda: pub.get_subscription_count() > 0), "the recorder never subscribed"
        for i in range(5):
            pub.publish(_joint_state(i))
        # Reliable: once acknowledged, the recorder holds them (a bound, not a timing assertion).
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=30.0))
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        node.destroy_node()
        context.try_shutdown()
    assert process.returncode == 0, err
    assert "closed" in err
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts == {"/pantograph/joint_states": 5}


def test_gap_counter_counts_missing_stamps_and_ignores_resends():
    from pantograph_control.tools.recording.lost import _GapCounter

    gaps = _GapCounter(period_ns=1_000_000)
    for k in (0, 1, 2, 2, 5, 5, 1, 6, 10):  # 3, 4 and 7, 8, 9 missing; 2, 5 re-sent; 1 late
        gaps.add(k * 1_000_000)
    assert gaps.grid_lost == gaps.spacing_lost == gaps.lost("lockstep") == gaps.lost("realtime") == 5
    assert gaps.newest_ns == 10_000_000
    # A topic published every 10th period (monitor_decimation) is checked on its own 10-period grid.
    decimated = _GapCounter(period_ns=1_000_000)
    for k in (0, 10, 20, 50, 60):
        decimated.add(k * 1_000_000)
    assert decimated.grid_lost == decimated.spacing_lost == 2


def test_spacing_count_judges_early_steps_again_on_a_smaller_own_period():
    """The own period is learned: steps of 2 periods before the first 1-period step are gaps after all."""
    from pantograph_control.tools.recording.lost import _GapCounter

    gaps = _GapCounter(period_ns=1_000_000)
    for k in (0, 2, 4):
        gaps.add(k * 1_000_000)
    assert gaps.spacing_lost == 0  # so far the stream looks published every 2nd period
    for k in (5, 6):
        gaps.add(k * 1_000_000)
    assert gaps.spacing_lost == 2  # own period 1: 1 and 3 are missing
    # Steps in one half-period class share an entry; each is still counted.
    jittered = _GapCounter(period_ns=1_000_000)
    for t in (0, 1_100_000, 2_050_000, 4_990_000, 5_900_000):  # 2.94 periods: 2 missing
        jittered.add(t)
    assert jittered.spacing_lost == 2 and sum(n for _, n in jittered._steps.values()) == 4


def _realtime_stamps(seed: int = 7):
    """Header stamps [ns] of a loaded real-time run at 1 kHz, and what was really lost on each topic.

    ``joint_states``: every period, jittered by up to 0.2 period (a step of 0.6 to 1.4), the plant skipping
    single states (never published: missing) and 3 states lost on the way.
    ``tracking_error``: every 10th state the controller answered (``monitor_decimation``),
    so each skipped state shifts its phase by a period; 2 of its messages lost on the way.
    """
    rng = np.random.default_rng(seed)
    period = 1_000_000
    ticks = np.arange(3000)
    skipped = set(rng.choice(np.arange(20, 2900), size=60, replace=False).tolist())
    skipped |= {1}  # the very first step is 2 periods: the learned own period shrinks after it
    published = [k for k in ticks if k not in skipped]
    stamps = {k: 5 * 10**9 + k * period + int(rng.uniform(-0.2, 0.2) * period) for k in published}
    lost_js = {1500, 1501, 1502} - skipped
    joint_states = [stamps[k] for k in published if k not in lost_js]
    monitor = [stamps[k] for k in published[::10]]
    monitor = monitor[:100] + monitor[102:]  # 2 lost in the middle
    truth = {"/pantograph/joint_states": len(skipped) + len(lost_js), "/pantograph/tracking_error": 2}
    return {"/pantograph/joint_states": joint_states, "/pantograph/tracking_error": monitor}, truth, period


def test_recorder_and_report_count_the_same_real_time_losses_and_the_grid_overcounts():
    """One jittered real-time stamp sequence: the recorder's live count equals the report's check and the truth."""
    from pantograph_control.tools.recording.lost import _GapCounter
    from pantograph_control.tools.report.bag import check_stamps

    stamps, truth, period = _realtime_stamps()
    counters = {topic: _GapCounter(period) for topic in stamps}
    for topic, values in stamps.items():
        for stamp in values:
            counters[topic].add(stamp)
    checks, _, _ = check_stamps({t: np.array(v, dtype=np.int64) for t, v in stamps.items()},
                                {t: len(v) for t, v in stamps.items()}, period, "realtime")
    report = {c.topic: c.missing for c in checks}
    recorder = {topic: counter.lost("realtime") for topic, counter in counters.items()}
    assert recorder == report == truth
    monitor = counters["/pantograph/tracking_error"]
    assert monitor.grid_lost > truth["/pantograph/tracking_error"] + 2  # the shifted phase off a fixed grid
    assert monitor.lost("lockstep") == monitor.grid_lost


def test_the_recorder_counts_by_the_clock_mode_the_report_reads(tmp_path):
    """The noted clock mode, else the plant's parameter, else a clock topic: one rule for both tools."""
    from pantograph_control.tools.recording import BagRecorder
    from pantograph_control.tools.recording.lost import run_clock_mode

    assert run_clock_mode("realtime", "lockstep", {"/clock": 5}) == "realtime"
    assert run_clock_mode(None, "lockstep", {}) == "lockstep"
    assert run_clock_mode("fast", None, {"/arm2/clock": 3}) == "lockstep"
    assert run_clock_mode(None, None, {"/clock": 0, "/pantograph/joint_states": 9}) == "realtime"
    noted = BagRecorder(tmp_path / "bag", custom_data={"pantograph.clock_mode": "lockstep"}, period_s=1e-3)
    assert noted.clock_mode() == "lockstep"
    plain = BagRecorder(tmp_path / "bag2", period_s=1e-3)
    plain._parameters.at_start["/pantograph/plant_node"] = {"clock_mode": "realtime"}
    assert plain.clock_mode() == "realtime"


def test_lockstep_topics_keep_every_unacknowledged_sample():
    """A keep-last writer drops what a lagging recorder has not acknowledged; lockstep must keep all."""
    from rclpy.qos import HistoryPolicy, ReliabilityPolicy

    from pantograph_control.nodes.qos import topic_qos
    from pantograph_control.tools.recording.topics import CONTROL_RATE_TOPICS, architecture_subscriptions

    known = architecture_subscriptions("lockstep")
    for topic in CONTROL_RATE_TOPICS:
        _, qos = known[topic]
        assert qos.history == HistoryPolicy.KEEP_ALL and qos.reliability == ReliabilityPolicy.RELIABLE, topic
    assert topic_qos("realtime").joint_states.history == HistoryPolicy.KEEP_LAST  # real time: newest only


@pytest.mark.ros
def test_sqlite3_bag_reads_back_with_plain_sqlite3_and_counts_lost_samples(tmp_path, publisher_node):
    """``-s sqlite3``: the .db3 holds every message (plain sqlite3 + rosbags' CDR reader), a gap is counted."""
    import json
    import sqlite3

    import rclpy.duration
    import yaml
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import JointState

    from pantograph_control.tools.recording import BagRecorder

    pub = publisher_node.create_publisher(JointState, "joint_states",
                                          QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    bag = tmp_path / "bag"
    recorder = BagRecorder(bag, ["joint_states"], storage="sqlite3", domain_id=DOMAIN, stamp="header",
                           period_s=1.0)  # _joint_state(i) is stamped 100 + i s
    recorder.start()
    sent = [i for i in range(12) if i not in (4, 5, 9)]  # three samples "lost" on the way
    try:
        assert _wait(lambda: pub.get_subscription_count() > 0), "the recorder never subscribed"
        for i in sent:
            pub.publish(_joint_state(i))
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=30.0))
        assert _wait(lambda: recorder.message_count("/pantograph/joint_states") == len(sent))
    finally:
        stats = recorder.stop()
    assert stats.lost_counts == {"/pantograph/joint_states": 3}

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "sqlite3" and meta["ros_distro"] == "jazzy"
    assert json.loads(meta["custom_data"]["pantograph.lost_messages"]) == {"/pantograph/joint_states": 3}
    assert meta["custom_data"]["pantograph.lost_total"] == "3"

    typestore = get_typestore(Stores.ROS2_JAZZY)
    (db,) = bag.glob("*.db3")
    with sqlite3.connect(db) as connection:
        assert connection.execute("SELECT ros_distro FROM schema").fetchone() == ("jazzy",)
        ((topic_id, type_name),) = connection.execute(
            "SELECT id, type FROM topics WHERE name = '/pantograph/joint_states'").fetchall()
        rows = connection.execute("SELECT timestamp, data FROM messages WHERE topic_id = ? ORDER BY timestamp",
                                  (topic_id,)).fetchall()
    assert type_name == "sensor_msgs/msg/JointState"
    assert len(rows) == len(sent)
    for i, (timestamp, data) in zip(sent, rows):
        msg = typestore.deserialize_cdr(data, type_name)
        want = _joint_state(i)
        assert timestamp == (100 + i) * 10**9 + 1000 * i
        assert list(msg.name) == list(want.name)
        assert msg.position.tolist() == list(want.position)
        assert msg.effort.tolist() == list(want.effort)


@pytest.mark.ros
def test_effective_parameters_at_start_and_end_name_a_silent_node(tmp_path):
    """A gain changed mid-run is in the end record and in ``changed``; a node that never answers is named."""
    import threading

    import rclpy
    import yaml
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from pantograph_control.tools.recording import BagRecorder

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN, signal_handler_options=SignalHandlerOptions.NO)
    controller = rclpy.create_node("controller_node", context=context, namespace="/pantograph")
    controller.declare_parameter("controller.ffopid.Kp", [68.4, 68.4, 68.4])
    controller.declare_parameter("payload_kg", 4.0)
    silent = rclpy.create_node("silent_node", context=context, namespace="/pantograph")  # never spun
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(controller)
    spinning = threading.Event()
    spinning.set()
    thread = threading.Thread(target=lambda: [executor.spin_once(timeout_sec=0.05) for _ in iter(spinning.is_set, False)])
    thread.start()
    bag = tmp_path / "bag"
    recorder = BagRecorder(bag, ["joint_states"], domain_id=DOMAIN, parameter_timeout_s=0.5, parameter_attempts=2)
    try:
        recorder.start()
        assert recorder.wait_for_parameters(["/pantograph/controller_node"], timeout_s=30.0)
        controller.set_parameters([Parameter("controller.ffopid.Kp", value=[70.0, 68.4, 68.4])])
        recorder.snapshot_parameters()
    finally:
        recorder.stop()
        spinning.clear()
        thread.join()
        executor.shutdown()
        controller.destroy_node()
        silent.destroy_node()
        context.try_shutdown()
    record = yaml.safe_load((bag / "effective_parameters.yaml").read_text())
    node = "/pantograph/controller_node"
    assert record["at_start"][node]["controller.ffopid.Kp"] == [68.4, 68.4, 68.4]
    assert record["at_end"][node]["controller.ffopid.Kp"] == [70.0, 68.4, 68.4]
    assert record["at_end"][node]["payload_kg"] == 4.0
    assert record["changed"] == {node: {"controller.ffopid.Kp": {"at_start": [68.4, 68.4, 68.4],
                                                                  "at_end": [70.0, 68.4, 68.4]}}}
    assert "no answer" in record["unanswered"]["/pantograph/silent_node"]
    assert node not in record["unanswered"]


@pytest.mark.slow
@pytest.mark.ros
def test_demo_under_two_busy_loops_loses_nothing(tmp_path):
    """``make demo`` with both cores busy: every lockstep sample is in the bag, the numbers are the in-process ones."""
    pytest.importorskip("pybullet")
    import json
    import subprocess
    import sys

    import yaml

    from pantograph_control.tools import study as ex
    from pantograph_control.tools.report.bag import read_bag, trim
    from pantograph_control.tools.report.bag import series_metrics

    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        assert ex.run_demo(tmp_path) == 0
    finally:
        for process in busy:
            process.kill()
            process.wait()
    bag = tmp_path / "bag"
    custom = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    # Through the nodes (the in-process fallback writes no recorder metadata), and nothing lost.
    assert custom["pantograph.clock_mode"] == "lockstep" and custom["pantograph.run_id"] == ex.DEMO_CASE.run_id
    assert custom["pantograph.lost_total"] == "0", custom["pantograph.lost_messages"]
    local = ex.simulate_case(ex.DEMO_CASE)
    end_s = local.record.duration_s
    run = trim(read_bag(bag, t0_ns=0), end_s)  # refuses a lockstep bag with any gap
    expected = int(round(end_s * 1000)) + 1
    assert all(c.missing == 0 and c.off_grid == 0 for c in run.checks), [vars(c) for c in run.checks]
    assert len(run.t_s) == expected and run.t_s[0] == 0.0
    assert {c.topic for c in run.checks} >= {f"/pantograph/{t}" for t in
                                             ("joint_states", "end_effector", "force_command", "tracking_error")}
    assert series_metrics(run).max_error_m == pytest.approx(local.record.max_ee_error_m, rel=0, abs=1e-6)
    assert json.loads(custom["pantograph.lost_messages"])["/pantograph/force_command"] == 0
    assert (tmp_path / "report" / "animation.gif").stat().st_size > 10_000


def test_an_instance_in_its_own_namespace_is_recorded_with_its_clock_and_diagnostics():
    """pantograph_launch --namespace arm2 remaps /clock and /diagnostics into /arm2: the recorder follows."""
    from pantograph_control.tools.recording.topics import architecture_subscriptions, instance_topics, resolve_topics

    topics, known = instance_topics("/arm2", architecture_subscriptions("lockstep"))
    assert {"/arm2/clock", "/arm2/diagnostics", "/arm2/joint_states"} <= set(resolve_topics(topics, "/arm2"))
    assert not {"/clock", "/diagnostics"} & set(resolve_topics(topics, "/arm2"))
    assert "clock" in known and "/clock" not in known
    default, _ = instance_topics("/pantograph")
    assert {"/clock", "/diagnostics"} <= set(resolve_topics(default))
