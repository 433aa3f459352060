"""The one parameter schema: coverage of the YAML, descriptions and ranges, validation, generated docs."""

from __future__ import annotations

import math
import pickle
from dataclasses import dataclass, replace
from pathlib import Path
from types import SimpleNamespace

import pytest

from pantograph_control.core.registry import Registry
from pantograph_control.core.schema import (
    ALL_NODES,
    ConfigError,
    Section,
    check_fields,
    entries,
    init_with_entries,
    param,
    parameter_specs,
    section,
)
from pantograph_control.core.settings import Settings, load_settings
from pantograph_control.core.parameter_file import flatten_parameters, read_parameter_file

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = [ROOT / "config" / "pantograph.yaml", ROOT / "config" / "realtime.yaml"]


@pytest.fixture(scope="module")
def specs():
    return {spec.name: spec for spec in parameter_specs(load_settings(CONFIGS[0]))}


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_every_key_of_the_shipped_files_is_in_the_schema_and_declared_by_a_node(path, specs):
    # A tool's section (``robustness:``) configures a tool, not a node: that tool validates it.
    from pantograph_control.core.settings import TOOL_SECTIONS

    for name in flatten_parameters({k: v for k, v in read_parameter_file(path).items() if k not in TOOL_SECTIONS}):
        assert name in specs, f"{path.name}: {name} is not in the schema"
        assert specs[name].nodes, name


#: String parameters that are names (topics, joints), not one of a list: their section checks them
#: (core/settings.py, InteropSettings).
FREE_TEXT = {f"interop.{key}" for key in ("joint_names", "joint_states_topic", "effort_commands_topic",
                                          "command_joints", "commands_topic", "states_topic")}

def test_every_parameter_has_a_real_description_and_every_number_a_finite_range_and_unit(specs):
    assert len(specs) > 100
    for spec in specs.values():
        assert spec.nodes and set(spec.nodes) <= set(ALL_NODES), spec.name
        assert len(spec.description) > 20 and "see config" not in spec.description, spec.name
        if spec.info.kind in ("int", "float", "float_array"):
            low, high = spec.range
            assert low is not None and high is not None and math.isfinite(low) and math.isfinite(high), spec.name
            assert low <= high, spec.name
            assert spec.info.unit and f"[{spec.info.unit}]" in spec.description, spec.name
            values = spec.default if isinstance(spec.default, list) else [spec.default]
            assert all(low <= v <= high for v in values), f"{spec.name}: default {spec.default} outside {spec.range}"
        if spec.info.kind == "str" and spec.name not in FREE_TEXT:
            assert spec.info.options and spec.default in spec.info.options, spec.name


def test_each_controller_section_names_its_own_controller(specs):
    for name in ("ffopid", "ipid", "nric"):
        assert specs[f"controller.{name}.K"].description.startswith(f"{name.upper()} gain K"), name
        assert "N s/m" in specs[f"controller.{name}.K"].description
    assert "Kp^2 > 2 Ki" in specs["controller.ffopid.Kp"].constraints_text()


def test_read_only_and_settable_follow_the_sections(specs):
    settable = {name for name, spec in specs.items() if not spec.read_only}
    assert {"payload_kg", "controller.type", "controller.ffopid.Ki", "command_timeout_s", "state_timeout_s",
            "trajectory.window_s"} <= settable
    assert not settable & {"geometry.a_m", "rates.control_hz", "clock_mode", "plant.erp", "trajectory.name",
                           "trajectories.sine_20.duration_s", "nominal.table1.A_kg", "realtime.trigger"}
    assert all(name.startswith("controller.") for name in settable - {
        "payload_kg", "command_timeout_s", "state_timeout_s", "trajectory.window_s"})


def test_missing_keys_take_the_schema_defaults():
    assert Settings.from_document({}) == Settings()
    settings = Settings.from_document({"rates": {"control_hz": 500.0}, "controller": {"ffopid": {"gamma": 0.1}}})
    assert settings.rates.control_hz == 500.0 and settings.rates.physics_hz == Settings().rates.physics_hz
    assert settings.controller.ffopid.gamma == 0.1 and settings.controller.ffopid.K == Settings().controller.ffopid.K
    assert Settings.from_document({"use_sim_time": True}) == Settings()  # ROS's own parameters pass


@pytest.mark.parametrize("document, message", [
    ({"controller": {"ffopid": {"K": [1.0, 2.0, 2.0e8]}}}, r"controller\.ffopid\.K\[z\] must be <= 1e\+08, got 200000000\.0"),
    ({"controller": {"nric": {"k2": [-1.0, 2.0, 2.0]}}}, r"controller\.nric\.k2\[x\] must be > 0, got -1\.0"),
    ({"payload_kg": 4.5}, r"payload_kg must be <= 4, got 4\.5"),
    ({"geometry": {"a_m": "x"}}, r"geometry\.a_m must be a number, got 'x'"),
    ({"geometry": {"max_reach_ratio": 1.0}}, r"geometry\.max_reach_ratio must be < 1, got 1\.0"),
    ({"clock_mode": "fast"}, r"clock_mode must be one of \['realtime', 'lockstep'\], got 'fast'"),
    ({"plant": {"staggered_correction": 1}}, r"plant\.staggered_correction must be true or false, got 1"),
    ({"plant": {"solver_iterations": 2.5}}, r"plant\.solver_iterations must be an integer >= 1, got 2\.5"),
    ({"monitor_decimation": 5000}, r"monitor_decimation must be an integer <= 1000, got 5000"),
    ({"mechanism": {"bar_section_m": [0.04]}}, r"mechanism\.bar_section_m must have 2 entries, got 1"),
    ({"nominal": {"table1": {"D_kg": -1.0}}}, r"nominal\.table1\.D_kg must be >= 0, got -1\.0"),
    ({"realtime": {"trigger": "tick"}}, r"realtime\.trigger must be one of \['state', 'timer'\]"),
    ({"trajectory": {"name": "circle"}}, r"trajectory\.name must be one of \['quintic'"),
    ({"rates": []}, r"section 'rates' must be a mapping, got list"),
])
def test_validation_names_the_key_the_value_and_what_was_expected(document, message):
    with pytest.raises(ConfigError, match=message):
        Settings.from_document(document)


@pytest.mark.parametrize("document, message", [
    ({"controller": {"ipid": {"Ki": [5000.0, 1.0, 1.0]}}}, r"controller\.ipid\.Ki\[x\] = 5000\.0 violates Choi's condition"),
    ({"rates": {"control_hz": 1000.0, "physics_hz": 1500.0}}, r"integer multiple of rates\.control_hz"),
    ({"trajectory": {"window_s": 0.05, "publish_hz": 20.0}}, r"trajectory\.window_s = 0\.05 s must exceed two"),
])
def test_cross_field_rules_stay_with_the_owning_section(document, message):
    with pytest.raises(ConfigError, match=message):
        Settings.from_document(document)


def test_node_configs_are_views_of_the_one_settings():
    from pantograph_control.core.control_loop import build_controller_config
    from pantograph_control.nodes.trajectory_node import build_trajectory_config

    document = read_parameter_file(CONFIGS[0])
    settings = Settings.from_document(document)
    config = build_controller_config(settings)
    assert config.settings.controller == settings.controller and config.settings.rates == settings.rates
    assert config.settings.state_timeout_s == settings.state_timeout_s == Settings().state_timeout_s
    longer = Settings.from_document({**document, "state_timeout_s": 0.2})
    assert build_controller_config(longer).settings.state_timeout_s == 0.2
    trajectory = build_trajectory_config(Settings.from_document({**document, "trajectory": {"window_s": 0.5}}))
    spacing = Settings().trajectory.realtime_point_spacing_periods
    assert trajectory.window_points == round(0.5 * settings.rates.control_hz / spacing) + 1
    lockstep = build_trajectory_config(Settings.from_document({**document, "clock_mode": "lockstep",
                                                               "trajectory": {"window_s": 0.5}}))
    assert lockstep.window_points == round(0.5 * settings.rates.control_hz) + 1
    assert trajectory.publish_hz == Settings().trajectory.publish_hz


def test_a_new_settings_class_joins_the_schema_through_its_section():
    """What a new controller brings: its settings dataclass with param() fields, nothing else."""

    @dataclass(frozen=True)
    class ToyGains:
        k: tuple = param((1.0, 2.0, 3.0), unit="N/m", gt=0.0, le=100.0, description="{OWNER} stiffness per axis.")

        def __post_init__(self):
            check_fields(self, "controller.toy")

    @dataclass(frozen=True)
    class Holder:
        toy: ToyGains = section(ToyGains, read_only=False, nodes=("controller_node",))

    (spec,) = parameter_specs(Holder(), "controller")
    assert spec.name == "controller.toy.k" and spec.default == [1.0, 2.0, 3.0] and spec.range == (0.0, 100.0)
    assert spec.description == "TOY stiffness per axis [N/m]." and not spec.read_only
    assert spec.nodes == ("controller_node",)
    with pytest.raises(ConfigError, match=r"controller\.toy\.k\[y\] must be > 0, got 0\.0"):
        ToyGains(k=(1.0, 0.0, 1.0))

    @dataclass(frozen=True)
    class Undeclared:
        lead_s: float = 0.002

    with pytest.raises(TypeError, match=r"controller\.lead_s = 0\.002 has no schema: declare it with param"):
        list(parameter_specs(Undeclared(), "controller"))
    assert ToyGains(k=[1, 2, 3]).k == (1.0, 2.0, 3.0)  # normalised to a tuple of floats


def test_a_registry_section_is_walked_through_its_scalars_and_entries():
    """A section holding one sub-section per registered entry joins the schema, and the mapping in and out."""

    @dataclass(frozen=True)
    class Entry(Section):
        gain: float = param(2.0, unit="1/s", gt=0.0, le=10.0, description="{OWNER} gain.")

    things = Registry("thing")
    for name in ("a", "b"):
        things.add(name, SimpleNamespace(settings_class=Entry, default_settings=Entry))

    @dataclass(frozen=True, init=False)
    class Registered(Section):
        key = "things"
        type: str = param("a", choices=things.names, description="Active entry.")
        sections: dict = entries(things)
        __init__ = init_with_entries

    specs = {spec.name: spec for spec in parameter_specs(Registered("b", b=Entry(3.0)), "things")}
    assert list(specs) == ["things.type", "things.a.gain", "things.b.gain"]
    assert specs["things.type"].default == "b" and specs["things.type"].info.options == ("a", "b")
    things.add("c", SimpleNamespace(settings_class=Entry, default_settings=Entry))  # registered later: valid from then on
    assert Registered("c").type == "c" and Registered("c").c == Entry()
    with pytest.raises(ConfigError, match=r"things\.type must be one of \['a', 'b', 'c'\], got 'd'"):
        specs["things.type"].info.check("things.type", "d")
    assert specs["things.b.gain"].default == 3.0 and specs["things.b.gain"].description == "B gain [1/s]."
    read = Registered.from_mapping({"type": "b", "b": {"gain": 4.0}})
    assert read.b.gain == 4.0 and read.a == Entry() and read.to_mapping() == {"type": "b", "a": {"gain": 2.0},
                                                                             "b": {"gain": 4.0}, "c": {"gain": 2.0}}
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['d'\] in section 'things'; expected some of "
                                          r"\['type', 'a', 'b', 'c'\]"):
        Registered.from_mapping({"d": {}})
    with pytest.raises(ConfigError, match=r"things\.b must be Entry, got float"):
        Registered(b=1.0)


def test_settings_pickle_compare_and_hash_as_values():
    """Settings cross process boundaries (the study's pool, Dask): a copy equals, hashes and reads alike."""
    settings = load_settings(CONFIGS[1])
    copied = pickle.loads(pickle.dumps(settings))
    assert copied == settings and hash(copied) == hash(settings) and copied.source == settings.source
    assert copied.controller.ffopid.Kp == settings.controller.ffopid.Kp
    assert copied.trajectories.sine_20 == settings.trajectories.sine_20
    assert replace(settings.controller, type="nric") != settings.controller
    assert replace(settings.controller, type="nric").nric == settings.controller.nric
    with pytest.raises(AttributeError, match="no attribute 'sine_7'"):
        settings.trajectories.sine_7


def test_generated_parameter_docs_are_current():
    from pantograph_control.tools.gen_docs import DOCS, render

    text = DOCS.read_text(encoding="utf-8")
    assert render(text, load_settings(CONFIGS[0])) == text, (
        "docs/ros_interface.md is stale: run python -m pantograph_control.tools.gen_docs"
    )
    assert "| `controller.ffopid.K` | float array |" in text


def test_generated_docs_follow_the_yaml_defaults():
    from pantograph_control.tools.gen_docs import DOCS, render

    document = read_parameter_file(CONFIGS[0])
    document["payload_kg"] = 1.5
    text = render(DOCS.read_text(encoding="utf-8"), Settings.from_document(document))
    assert "| `payload_kg` | float | `1.5` |" in text
    with pytest.raises(ValueError, match="no generated-parameters block"):
        render("no markers here", Settings())


def test_an_unknown_top_level_key_is_refused_with_the_known_ones(tmp_path):
    """A typo (``paylaod_kg``) must not fall back to the default silently; ROS's keys and tool sections pass."""
    from pantograph_control.core.schema import ConfigError
    from pantograph_control.core.settings import Settings
    from pantograph_control.tools.launcher import main as launch

    with pytest.raises(ConfigError, match=r"unknown top-level key\(s\) \['paylaod_kg'\].*'payload_kg'"):
        Settings.from_document({"paylaod_kg": 1.0})
    assert Settings.from_document({"use_sim_time": True, "robustness": {}, "payload_kg": 1.0}).payload_kg == 1.0
    typo = tmp_path / "typo.yaml"
    typo.write_text("/**:\n  ros__parameters:\n    ratez: {control_hz: 500.0}\n")
    assert launch(["--params-file", str(typo), "--duration", "1"]) == 1  # refused before any node starts (1: a refused configuration)


def _params_file(tmp_path, text: str) -> Path:
    path = tmp_path / "p.yaml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("section", ["/**", "/**/controller_node", "controller_node", "/pantograph/controller_node"])
@pytest.mark.parametrize("spelling", [
    "controller.ffopid.Ki: [5000.0, 1330.0, 1330.0]",
    "controller: {ffopid.Ki: [5000.0, 1330.0, 1330.0]}",
    "controller: {ffopid: {Ki: [5000.0, 1330.0, 1330.0]}}",
])
def test_dotted_and_nested_keys_are_the_same_in_every_section(tmp_path, section, spelling):
    """rcl splits a dotted key into its levels: the same value, the same rule (Choi's), in any section."""
    from pantograph_control.core.settings import check_parameter_file

    path = _params_file(tmp_path, f"{section}:\n  ros__parameters:\n    {spelling}\n")
    document = read_parameter_file(path, node_name="controller_node")
    assert document["controller"]["ffopid"]["Ki"] == [5000.0, 1330.0, 1330.0]
    with pytest.raises(ConfigError, match=r"controller\.ffopid\.Ki\[x\] = 5000\.0 violates Choi's condition"):
        check_parameter_file(path)


@pytest.mark.parametrize("section", ["/**", "/**/controller_node", "/pantograph/controller_node"])
def test_an_unknown_key_is_refused_in_every_section_with_what_was_expected(tmp_path, section):
    from pantograph_control.core.settings import check_parameter_file

    path = _params_file(tmp_path, f"{section}:\n  ros__parameters:\n    controler.type: nric\n")
    with pytest.raises(ConfigError, match=r"unknown top-level key\(s\) \['controler'\] in .*"
                                          r"expected some of \[.*'controller'"):
        check_parameter_file(path)


def test_a_node_section_refuses_what_its_node_would_ignore_and_a_near_miss_node_name(tmp_path):
    from pantograph_control.core.settings import check_parameter_file

    stray = _params_file(tmp_path, "/**/plant_node:\n  ros__parameters:\n    controller.type: nric\n")
    with pytest.raises(ConfigError, match=r"controller\.type \(declared by controller_node\) not declared by "
                                          r"plant_node"):
        check_parameter_file(stray)
    typo = _params_file(tmp_path, "/**/controler_node:\n  ros__parameters:\n    controller.type: nric\n")
    with pytest.raises(ConfigError, match=r"names no node .*did you mean '/\*\*/controller_node'"):
        check_parameter_file(typo)
    twice = _params_file(tmp_path, "/**:\n  ros__parameters:\n    payload_kg: 1.0\n    "
                                   "controller.type: nric\n    controller: {type: ipid}\n")
    with pytest.raises(ConfigError, match=r"'controller.type' in .* is given twice"):
        read_parameter_file(twice)
    # Sections of nodes that are not ours (a bridge) are theirs to check; the shipped files pass.
    other = _params_file(tmp_path, "/**/foxglove_bridge:\n  ros__parameters:\n    port: 8765\n")
    check_parameter_file(other)
    for path in CONFIGS:
        check_parameter_file(path)


def test_a_section_applies_to_the_nodes_rcl_would_give_it_to():
    from pantograph_control.core.parameter_file import section_applies

    node = "/pantograph/controller_node"
    assert all(section_applies(p, node) for p in ("/**", "/**/controller_node", "/*/controller_node", node))
    assert not any(section_applies(p, node) for p in ("controller_node", "/**/plant_node", "/other/controller_node"))
    assert section_applies("controller_node", "/controller_node")
    assert section_applies("/**/controller_node", "controller_node")
    assert not section_applies("/*/controller_node", "/controller_node")


def _doc_texts():
    return {path.relative_to(ROOT).as_posix(): path.read_text(encoding="utf-8")
            for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]}


def _refusal(name: str, value) -> str | None:
    """The shipped file's settings with ``name = value``: None if valid, else the ConfigError's message."""
    import copy

    document = copy.deepcopy(read_parameter_file(CONFIGS[0]))
    node, parts = document, name.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    try:
        Settings.from_document(document)
    except ConfigError as exc:
        return str(exc)
    return None


def test_the_refusals_the_docs_quote_are_what_the_shipped_gains_give():
    """Every ``ros2 param set`` the docs show refused, and every Choi message they quote, at config/pantograph.yaml."""
    import re

    import yaml

    gains = Settings.from_document(read_parameter_file(CONFIGS[0])).controller
    kp, ki = gains.ffopid.Kp[0], gains.ffopid.Ki[0]
    quoted = 0
    for where, text in _doc_texts().items():
        for m in re.finditer(r"ros2 param set /pantograph/controller_node (\S+) (\"[^\"]*\"|\S+)[^\n]*\n"
                             r"#\s+Setting parameter failed: ([^\n]*)", text):
            name, value, said = m.group(1), yaml.safe_load(m.group(2).strip('"')), m.group(3)
            said = re.sub(r"\s*(\(\.\.\.\)|\.\.\.)\s*$", "", said)
            assert (_refusal(name, value) or "accepted").startswith(said), (where, name, value)
            quoted += 1
        for m in re.finditer(r"`(controller\.(\w+)\.Ki)\[([xyz])\] = ([\d.]+) violates Choi's condition Kp\^2 > 2 Ki "
                             r"\(Kp\[[xyz]\] = [\d.]+, so Ki\[[xyz]\]\s+must be < [\d.]+\)`", text):
            value = list(getattr(gains, m.group(2)).Ki)
            value["xyz".index(m.group(3))] = float(m.group(4))
            assert _refusal(m.group(1), value) == re.sub(r"\s+", " ", m.group(0).strip("`")), where
            quoted += 1
        for m in re.finditer(r"gains shipped in config/pantograph\.yaml[^\n]*?Kp = ([\d.]+), Ki = ([\d.]+)", text):
            assert (float(m.group(1)), float(m.group(2))) == (kp, ki), where
            quoted += 1
        for m in re.finditer(r"a lone `Ki` of ([\d.]+) is refused, since `([\d.]+)\^2 < 2 \* ([\d.]+)`", text):
            assert float(m.group(2)) == kp and m.group(1) == m.group(3) and kp**2 < 2 * float(m.group(1)), where
            quoted += 1
    assert quoted >= 6


def test_load_settings_layers_files_as_repeated_params_file(tmp_path):
    """Later files win key by key; keys only the earlier file sets stay; no file is the package default."""
    overlay = tmp_path / "overlay.yaml"
    overlay.write_text("/**:\n  ros__parameters:\n    controller:\n      ffopid:\n        Ki: [1.0, 2.0, 3.0]\n")
    base = load_settings(CONFIGS[0])
    layered = load_settings(CONFIGS[0], overlay)
    assert layered.controller.ffopid.Ki == (1.0, 2.0, 3.0) != base.controller.ffopid.Ki
    assert layered.controller.ffopid.Kp == base.controller.ffopid.Kp and layered.rates == base.rates
    assert load_settings() == load_settings(None) and load_settings().controller == base.controller
    assert layered.source == f"{CONFIGS[0]} + {overlay}"


@pytest.mark.parametrize("body, message", [
    ("payload_kg: 1.0\n    payload_kg.mass: 2.0", r"'payload_kg.mass' in .*: 'payload_kg' is a value, not a section"),
    ("controller.type: nric\n    controller: {type: ipid}", r"'controller.type' in .* is given twice \(a dotted"),
])
def test_a_dotted_name_through_a_value_and_a_parameter_given_twice_are_told_apart(tmp_path, body, message):
    with pytest.raises(ConfigError, match=message):
        load_settings(_params_file(tmp_path, f"/**:\n  ros__parameters:\n    {body}\n"))
