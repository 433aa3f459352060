"""The Foxglove live view's plain classes (pantograph_sim/foxglove_view.py) and the progress helper.

Milliseconds each: the scene of a picture, the series, the health figures, the parameter
names and values, the ``view`` settings, and the progress lines off a terminal. The
view beside the running nodes is test/test_view_live.py.
"""

from __future__ import annotations

import io

import numpy as np
import pytest

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.kinematics import SLIDER_JOINTS, PantographKinematics
from pantograph_control.core.settings import Geometry, Settings
from pantograph_control.core.parameter_file import read_parameter_file
from pantograph_sim.foxglove_view import (
    JSON_SCHEMAS,
    READ_ONLY_SUFFIX,
    ParameterMap,
    ViewSettings,
    diagnostic_log_level,
    error_sample,
    force_sample,
    health_sample,
)
from pantograph_sim.live_view import LINK_SEGMENTS, PART_STYLES, MechanismView, StampGrid

fm = pytest.importorskip("foxglove.messages")

KINEMATICS = PantographKinematics(Geometry())
Q = np.array([0.1487, 0.0031, 0.01])
MS = 1_000_000


def _frame():
    view = MechanismView(KINEMATICS, 30.0)
    E = KINEMATICS.points(Q).E
    for k in range(100):  # 100 ms of E moving along y, desired 1 mm beside it
        view.add_desired(k * MS, E + [0.001, k * 1e-4, 0.0])
        frame = view.observe(k * MS, Q, E + [0.0, k * 1e-4, 0.0])
    return frame if frame is not None else view.observe(100 * MS, Q, E)


def test_scene_has_the_mechanism_and_the_trails_in_the_markers_styles():
    from pantograph_sim.foxglove_view import SceneBuilder

    frame = _frame()
    builder = SceneBuilder()
    update = builder.scene(123 * MS, frame, payload_kg=1.0)
    assert isinstance(update, fm.SceneUpdate)
    data = update.encode()
    assert b"world" in data and b"mechanism" in data and b"trails" in data
    # Without a payload and without trails the message is smaller by the payload cube and the two strips.
    bare = builder.scene(123 * MS, frame.__class__(frame.segments, frame.sliders, frame.end_effector,
                                                    np.zeros((0, 3)), np.zeros((0, 3))), payload_kg=0.0)
    assert len(bare.encode()) < len(data)


def test_scene_points_are_the_frames_points():
    from pantograph_sim.foxglove_view import SceneBuilder

    builder = SceneBuilder()
    frame = _frame()
    points = builder._points(frame.segments)
    assert len(points) == 2 * len(LINK_SEGMENTS)
    links = builder._line("links", fm.LinePrimitiveLineType.LineList, frame.segments)
    assert links.encode() == fm.LinePrimitive(
        type=fm.LinePrimitiveLineType.LineList, thickness=PART_STYLES["links"][0][0],
        points=[fm.Point3(x=x, y=y, z=z) for x, y, z in frame.segments.tolist()],
        color=fm.Color(r=0.6, g=0.6, b=0.65, a=1.0)).encode()


def test_stamp_grid_keeps_one_sample_per_period_and_restarts_when_time_goes_back():
    grid = StampGrid(100.0)
    kept = [k for k in range(1000) if grid.due(k * MS)]  # 1 s of 1 kHz samples
    assert len(kept) == 100 and np.all(np.diff(kept) == 10)
    assert grid.due(0)  # a restarted run
    with pytest.raises(ValueError, match="rate_hz"):
        StampGrid(0.0)


def test_series_samples_in_the_plotted_units():
    sample = error_sample(1_500_000_000, (0.003, -0.004, 0.0))
    assert sample["timestamp"] == {"sec": 1, "nsec": 500_000_000}
    assert sample["x_mm"] == pytest.approx(3.0) and sample["norm_mm"] == pytest.approx(5.0)
    assert force_sample(0, (1.0, 2.0, 3.0))["z_N"] == 3.0
    for name, schema in JSON_SCHEMAS.items():
        assert "timestamp" in schema["properties"], name
    assert set(error_sample(0, (0, 0, 0))) <= set(JSON_SCHEMAS["tracking_error"]["properties"])


def test_health_from_the_diagnostics_strings():
    plant = {"sim_time_s": "1.000", "commands": "990", "braking": "False", "brake_engagements": "2",
             "latency_p50_ms": "0.41", "latency_max_ms": "3.2", "closure_error_m": "1e-9"}
    controller = {"stale_ticks": "4", "degraded": "latency p99 3 periods"}
    sample = health_sample(0, plant, controller, period_s=0.001)
    assert sample["unanswered_states"] == 11  # states 0..1000 published, 990 answered
    assert sample["braking"] == 0.0 and sample["brake_engagements"] == 2.0 and sample["latency_max_ms"] == 3.2
    assert sample["stale_ticks"] == 4.0 and sample["degraded"] == 1.0
    assert set(health_sample(0, None, None, 0.001)) == {"timestamp"}  # nothing known yet: nothing claimed
    assert set(sample) <= set(JSON_SCHEMAS["loop_health"]["properties"])


def test_diagnostic_levels_map_onto_foxglove_log_levels():
    assert [diagnostic_log_level(b) for b in (b"\x00", b"\x01", b"\x02", b"\x03")] == \
        ["Info", "Warning", "Error", "Warning"]
    assert all(hasattr(fm.LogLevel, diagnostic_log_level(n)) for n in range(5))


def test_parameter_names_mark_read_only_and_resolve_back():
    pmap = ParameterMap()
    kp = pmap.add("/pantograph/controller_node", "controller.ffopid.Kp", read_only=False)
    mode = pmap.add("/pantograph/controller_node", "clock_mode", read_only=True)
    assert kp == "/pantograph/controller_node/controller.ffopid.Kp"
    assert mode == "/pantograph/controller_node/clock_mode" + READ_ONLY_SUFFIX
    assert pmap.resolve(kp) == ("/pantograph/controller_node", "controller.ffopid.Kp")
    with pytest.raises(PermissionError, match="read-only"):
        pmap.resolve(mode)
    with pytest.raises(KeyError, match="unknown parameter"):
        pmap.resolve("/pantograph/controller_node/nope")
    assert pmap.nodes() == ["/pantograph/controller_node"] and len(pmap) == 2
    assert pmap.foxglove_name("/pantograph/controller_node", "clock_mode") == mode


def test_parameter_values_take_the_ros_type():
    # Foxglove sends a whole-valued float as an integer; ROS refuses an integer for a double.
    assert ParameterMap.to_ros([80, 78.5, 78], [78.0, 78.0, 78.0]) == [80.0, 78.5, 78.0]
    assert isinstance(ParameterMap.to_ros(2, 0.5), float)
    assert ParameterMap.to_ros(2, 5) == 2 and isinstance(ParameterMap.to_ros(2, 5), int)
    assert ParameterMap.to_ros(True, False) is True
    assert ParameterMap.to_ros("abc", 1.0) == "abc"  # left for the node to refuse with its reason
    assert ParameterMap.to_foxglove((1.0, 2.0)) == [1.0, 2.0]
    assert ParameterMap.to_foxglove(np.array([1.0, 2.0])) == [1.0, 2.0]


def test_view_settings_from_the_shipped_file_and_their_errors():
    document = read_parameter_file(None)
    view = ViewSettings.from_mapping(document["view"])
    assert (view.host, view.port, view.rate_hz) == ("127.0.0.1", 8765, 30.0)
    Settings.from_document(document)  # the view section is a tool section: the nodes pass over it
    with pytest.raises(ConfigError, match="view.port"):
        ViewSettings.from_mapping({"port": 70000})
    with pytest.raises(ConfigError, match="unknown key"):
        ViewSettings.from_mapping({"prot": 1})
    with pytest.raises(ConfigError, match="series_hz"):
        ViewSettings.from_mapping({"rate_hz": 60.0, "series_hz": 50.0})


def test_progress_off_a_terminal_is_plain_lines_with_an_eta():
    from pantograph_control.tools.progress import PlainProgress, progress_bar

    stream = io.StringIO()
    bar = progress_bar(4, desc="runs", unit="run", file=stream)
    assert isinstance(bar, PlainProgress)
    now = [0.0]
    bar = PlainProgress(4, desc="runs", unit="run", file=stream, every_s=10.0, clock=lambda: now[0])
    for step in range(4):
        now[0] += 6.0
        bar.set_postfix_str(f"case{step}")
        bar.update()
    lines = stream.getvalue().splitlines()
    assert "\r" not in stream.getvalue()
    assert lines == ["runs: 1/4 run (25 %), 0:00:06 elapsed, ETA 0:00:18 [case0]",
                     "runs: 3/4 run (75 %), 0:00:18 elapsed, ETA 0:00:06 [case2]",
                     "runs: 4/4 run (100 %), 0:00:24 elapsed [case3]"]


def test_shipped_layout_is_current_and_shows_every_channel_of_the_view():
    from pantograph_control.tools.view_layout import LAYOUT_FILE, layout_json

    text = LAYOUT_FILE.read_text(encoding="utf-8")
    assert text == layout_json(), "config/foxglove_layout.json is stale: python -m pantograph_control.tools.view_layout"
    for topic in ("scene", "log", *JSON_SCHEMAS):
        assert f'"/pantograph/{topic}' in text, topic
    for panel in ("ThreeDee", "Plot", "Parameters", "Indicator", "Log"):
        assert f'"panelType": "{panel}"' in text, panel


def test_layout_help_describes_in_the_docstrings_whole_first_paragraph(capsys):
    from pantograph_control.tools import view_layout

    with pytest.raises(SystemExit):
        view_layout.main(["--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert " ".join(view_layout.__doc__.split("\n\n")[0].split()) in help_text
    assert "and the diagnostics log." in help_text


@pytest.mark.ros
def test_stamp_read_from_the_serialized_header_equals_the_messages():
    from rclpy.serialization import serialize_message

    from pantograph_control.nodes import conversions as cv
    from pantograph_sim.cdr import cdr_stamp_ns

    for stamp_ns in (0, 1_234_000_000, 987_654_321_123_456_789 % (2**31 * 10**9)):
        raw = serialize_message(cv.joint_state_msg(stamp_ns, Q, np.zeros(3), np.ones(3)))
        assert cdr_stamp_ns(raw) == stamp_ns
        assert cdr_stamp_ns(serialize_message(cv.vector_msg(stamp_ns, (1.0, 2.0, 3.0)))) == stamp_ns
    big_endian = b"\x00\x00\x00\x00" + (5).to_bytes(4, "big") + (7).to_bytes(4, "big")
    assert cdr_stamp_ns(big_endian) == 5_000_000_007
    with pytest.raises(ValueError, match="not a CDR message"):
        cdr_stamp_ns(b"\x00\x01\x00")
    with pytest.raises(ValueError, match="not a CDR message with a header"):  # the encapsulation, no stamp
        cdr_stamp_ns(b"\x00\x01\x00\x00" + bytes(4))


def test_take_pacer_takes_once_per_series_period_of_stamp_time():
    from pantograph_sim.foxglove_view import TakePacer

    pacer = TakePacer(100.0)
    assert pacer.next_wait(0.0, None) == pytest.approx(0.01)  # nothing yet: the period
    pacer.next_wait(0.0, 0)
    assert pacer.next_wait(0.01, 10 * MS) == pytest.approx(0.01)  # real time
    assert pacer.next_wait(0.02, 40 * MS) == pytest.approx(0.01 / 3)  # lockstep 3x faster than real time
    assert pacer.next_wait(0.03, 540 * MS) == pytest.approx(0.001)  # never below 1 ms
    assert pacer.next_wait(1.03, 550 * MS) == pytest.approx(0.01)  # slower than real time: the period
    assert pacer.next_wait(1.04, 0) == pytest.approx(0.01)  # a restarted run
    for bad in (0.0, -5.0, float("nan")):
        with pytest.raises(ValueError, match=r"series_hz must be > 0 \[Hz\], got"):
            TakePacer(bad)


def test_docs_list_every_view_setting_with_its_default():
    from pathlib import Path

    from pantograph_control.core.schema import parameter_specs

    rows = {line.split("|")[1].strip(): line for line in
            (Path(__file__).resolve().parents[1] / "docs" / "view.md").read_text(encoding="utf-8").splitlines()
            if line.startswith("| `view.")}
    specs = list(parameter_specs(ViewSettings(), "view"))
    assert set(rows) == {f"`{spec.name}`" for spec in specs}
    for spec in specs:
        default = f'"{spec.default}"' if isinstance(spec.default, str) else repr(spec.default)
        assert f"`{default}`" in rows[f"`{spec.name}`"], spec.name


def test_the_view_reads_its_fast_inputs_from_the_cdr_bytes_as_deserialization_would():
    """cdr_vector3_stamped and cdr_joint_state give the fields rclpy's deserialization gives, any frame_id
    length (alignment), velocity empty or not; a cut message is refused."""
    from rclpy.serialization import serialize_message

    from pantograph_control.nodes import conversions as cv
    from pantograph_sim.cdr import cdr_joint_state, cdr_vector3_stamped

    for frame_id in ("", "w", "world", "a_longer_frame"):
        error = cv.vector_msg(5_000_000_007, (1e-4, -2.5, 3.25))
        error.header.frame_id = frame_id
        assert cdr_vector3_stamped(serialize_message(error)) == (5_000_000_007, (1e-4, -2.5, 3.25))
        state = cv.joint_state_msg(123_456_789_012, np.array([0.1, 0.2, 0.3]), np.array([1.0, 2.0, 3.0]),
                                   np.array([4.0, -5.0, 6.0]))
        state.header.frame_id = frame_id
        assert cdr_joint_state(serialize_message(state)) == (
            123_456_789_012, list(SLIDER_JOINTS), (0.1, 0.2, 0.3), (1.0, 2.0, 3.0), (4.0, -5.0, 6.0))
    answered = cv.JointStateWriter().answered(7, np.array([0.1, 0.2, 0.3]), np.array([4.0, 5.0, 6.0]))
    assert cdr_joint_state(serialize_message(answered))[2:] == ((0.1, 0.2, 0.3), (), (4.0, 5.0, 6.0))
    raw = serialize_message(answered)
    with pytest.raises(ValueError, match="ends before"):
        cdr_joint_state(raw[:70])
    with pytest.raises(ValueError, match="not a CDR message"):
        cdr_vector3_stamped(b"\x07\x01\x00\x00" + raw[4:])


def test_the_scene_reusing_the_trails_points_is_the_scene_built_afresh():
    """A sliding trail (points added and dropped between scenes), a restarted one and a shorter one:
    each scene encodes to the bytes of one built by a new builder."""
    from pantograph_sim.foxglove_view import SceneBuilder

    kinematics = PantographKinematics(Geometry())
    view = MechanismView(kinematics, 30.0, history_s=0.5)
    q = np.array([0.1487, 0.0031, 0.01])
    builder, frames = SceneBuilder(), 0
    for k in list(range(0, 1500)) + list(range(0, 300)):  # 1.5 s, then time restarts
        E = kinematics.points(q + [0.0, 1e-5 * k, 0.0]).E
        view.add_desired(k * MS, E + 1e-4)
        frame = view.observe(k * MS, q + [0.0, 1e-5 * k, 0.0], E)
        if frame is None:
            continue
        frames += 1
        assert builder.scene(k * MS, frame, 1.0).encode() == SceneBuilder().scene(k * MS, frame, 1.0).encode(), k
    assert frames > 40


def _gains_map():
    pmap = ParameterMap()
    names = {key: pmap.add(node, ros, read_only=ro) for key, node, ros, ro in [
        ("Ki", "/pantograph/controller_node", "controller.ffopid.Ki", False),
        ("payload", "/pantograph/plant_node", "payload_kg", False),
        ("Kp", "/pantograph/controller_node", "controller.ffopid.Kp", False),
        ("mode", "/pantograph/controller_node", "clock_mode", True)]}
    return pmap, names


def test_one_foxglove_set_is_one_request_per_node_in_its_order():
    """Ki then Kp reach the controller in one request, so its retry after the others (Choi's rule) applies."""
    pmap, n = _gains_map()
    requests, refused = pmap.by_node([n["Ki"], n["payload"], n["Kp"], n["mode"], "/pantograph/nope"])
    assert requests == {
        "/pantograph/controller_node": [(n["Ki"], "controller.ffopid.Ki"), (n["Kp"], "controller.ffopid.Kp")],
        "/pantograph/plant_node": [(n["payload"], "payload_kg")]}
    assert len(refused) == 2 and "read-only" in refused[0] and "unknown parameter" in refused[1]


def test_the_view_sends_each_node_its_values_in_one_set_parameters_call():
    from types import SimpleNamespace

    from pantograph_control.nodes.view_node import ViewNode

    pmap, n = _gains_map()
    calls = []

    class Done:  # an rclpy future already completed
        def __init__(self, result):
            self._result = result

        def add_done_callback(self, callback):
            callback(self)

        def result(self):
            return self._result

    class Client:
        def __init__(self, node):
            self.node = node

        def set_parameters(self, parameters):
            calls.append((self.node, [(p.name, p.value) for p in parameters]))
            return Done(SimpleNamespace(results=[SimpleNamespace(successful=True, reason="")] * len(parameters)))

    current = {"controller.ffopid.Ki": [1728.0] * 3, "controller.ffopid.Kp": [78.0] * 3, "payload_kg": 0.0}
    view = SimpleNamespace(
        parameter_map=pmap, _refresh_map=lambda: None, _view=SimpleNamespace(parameter_timeout_s=1.0),
        _values=lambda node, names: {k: current[k] for k in names},
        _param_clients={node: Client(node) for node in pmap.nodes()},
        counters={"parameter_sets": 0, "parameter_refusals": 0}, _log=lambda *a: None,
        server=SimpleNamespace(publish_status=lambda *a, **k: None), _refuse=lambda *a: None,
        _foxglove_parameter=lambda name, value: (name, value))
    sets = [SimpleNamespace(name=name, get_value=lambda v=v: v)
            for name, v in [(n["Ki"], [5000, 1728, 1728]), (n["payload"], 2), (n["Kp"], [110, 78, 78])]]
    answered = ViewNode.set_parameters(view, sets)
    assert calls == [
        ("/pantograph/controller_node", [("controller.ffopid.Ki", [5000.0, 1728.0, 1728.0]),
                                         ("controller.ffopid.Kp", [110.0, 78.0, 78.0])]),
        ("/pantograph/plant_node", [("payload_kg", 2.0)])]
    assert view.counters["parameter_sets"] == 3 and len(answered) == 3


def test_an_answered_state_is_drawn_at_its_forward_kinematics_with_the_desired_e_from_its_error():
    """observe_answered: E = forward(q), E_des = E + (E_des - E); outside the workspace nothing is drawn."""
    answered, by_hand = MechanismView(KINEMATICS, 30.0), MechanismView(KINEMATICS, 30.0)
    error = np.array([1e-4, -2e-4, 3e-4])
    for k in range(100):
        q = Q + [0.0, 1e-4 * k, 0.0]
        E = KINEMATICS.forward(q)
        a = answered.observe_answered(k * MS, q, None if k < 10 else error)
        if k >= 10:
            by_hand.add_desired(k * MS, E + error)
        b = by_hand.observe(k * MS, q, E)
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_array_equal(a.actual_path, b.actual_path)
            np.testing.assert_array_equal(a.desired_path, b.desired_path)
            np.testing.assert_array_equal(a.end_effector, b.end_effector)
    assert answered.observe_answered(200 * MS, Q + [5.0, 0.0, 0.0], error) is None
