"""Mechanism settings, the paper's lumping rule and the generated URDF."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import pytest

from pantograph_control.core.schema import ConfigError
from pantograph_control.core.settings import TABLE1_MASSES, Geometry, load_settings
from pantograph_control.core.mechanism import BODY_NAMES, MechanismSettings, body_inertias, lump_masses
from pantograph_sim.urdf import JOINTS, generate_urdf

ROOT = Path(__file__).resolve().parent.parent


def test_yaml_mechanism_lumps_back_to_table1():
    settings = load_settings(ROOT / "config" / "pantograph.yaml")
    geometry, mechanism = settings.geometry, settings.mechanism
    lumped = lump_masses(mechanism, geometry)
    for name in ("A_kg", "A1_kg", "B_kg", "D_kg", "E_kg"):
        assert getattr(lumped, name) == pytest.approx(getattr(TABLE1_MASSES, name), abs=1e-4), name
    # Lumping only moves mass around.
    assert lumped.total_kg == pytest.approx(mechanism.total_kg, rel=1e-12)


@pytest.mark.parametrize(
    "field, expected",
    [
        # (field increased by 1 kg, expected change of (A, A1, B, D, E)) with a = 0.1, b = 0.475:
        # C lies a from A and b from D, so C's half goes b/(a+b) to A; F lies a from D, b from E.
        ("link_BF_kg", (0.0, 0.0, 0.5, 0.5 * 0.475 / 0.575, 0.5 * 0.1 / 0.575)),
        ("link_BC_kg", (0.5 * 0.475 / 0.575, 0.0, 0.5, 0.5 * 0.1 / 0.575, 0.0)),
        ("link_ACD_kg", (0.5, 0.0, 0.0, 0.5, 0.0)),
        ("link_DFE_kg", (0.0, 0.0, 0.0, 0.5, 0.5)),
        ("slider_y_kg", (0.0, 1.0, 0.0, 0.0, 0.0)),
        ("slider_z_kg", (1.0, 0.0, 0.0, 0.0, 0.0)),
        ("slider_x_kg", (0.0, 0.0, 1.0, 0.0, 0.0)),
        ("rocker_D_kg", (0.0, 0.0, 0.0, 1.0, 0.0)),
        ("platform_E_kg", (0.0, 0.0, 0.0, 0.0, 1.0)),
    ],
)
def test_lumping_rule_per_link(field, expected):
    geometry = Geometry()
    base = MechanismSettings()
    bumped = replace(base, **{field: getattr(base, field) + 1.0})
    before, after = lump_masses(base, geometry), lump_masses(bumped, geometry)
    names = ("A_kg", "A1_kg", "B_kg", "D_kg", "E_kg")
    change = [getattr(after, n) - getattr(before, n) for n in names]
    assert change == pytest.approx(list(expected), abs=1e-12)


def test_body_inertias_are_boxes():
    geometry = Geometry()
    mech = MechanismSettings()
    bodies = body_inertias(mech, geometry)
    assert set(bodies) == set(BODY_NAMES)
    bar = bodies["link_ACD"]
    length = geometry.a_m + geometry.b_m
    sy, sz = mech.bar_section_m
    assert bar.com_m == pytest.approx((length / 2, 0.0, 0.0))
    assert bar.inertia_kg_m2[2] == pytest.approx(mech.link_ACD_kg * (length**2 + sy**2) / 12.0)
    assert bar.inertia_kg_m2[0] == pytest.approx(mech.link_ACD_kg * (sy**2 + sz**2) / 12.0)


def test_committed_urdf_equals_a_fresh_generation():
    settings = load_settings(ROOT / "config" / "pantograph.yaml")
    geometry, mechanism = settings.geometry, settings.mechanism
    committed = (ROOT / "urdf" / "pantograph.urdf").read_text(encoding="utf-8")
    assert committed == generate_urdf(geometry, mechanism), "run `python -m pantograph_sim.urdf`"


def test_urdf_structure():
    text = generate_urdf(Geometry(), MechanismSettings())
    root = ET.fromstring(text)
    joints = [j.get("name") for j in root.findall("joint")]
    assert tuple(joints) == JOINTS
    links = {link.get("name"): link for link in root.findall("link")}
    assert set(links) == {"world", *BODY_NAMES}
    # No collision shapes: PyBullet must not derive inertias from them, and nothing may touch.
    assert not root.findall(".//collision")
    total = sum(float(l.find("inertial/mass").get("value")) for n, l in links.items() if n != "world")
    assert total == pytest.approx(MechanismSettings().total_kg, rel=1e-9)
    rocker = next(j for j in root.findall("joint") if j.get("name") == "rocker_D")
    assert rocker.find("origin").get("xyz") == "0.575 0 0"


def test_urdf_follows_geometry():
    text = generate_urdf(Geometry(a_m=0.12, b_m=0.5), MechanismSettings())
    assert 'xyz="0.62 0 0"' in text


@pytest.mark.parametrize(
    "mapping, key",
    [
        ({"link_ACD_kg": -1.0}, "mechanism.link_ACD_kg"),
        ({"link_ACD_kg": 0.0}, "mechanism.link_ACD_kg"),
        ({"platform_E_kg": "heavy"}, "mechanism.platform_E_kg"),
        ({"bar_section_m": [0.04]}, "mechanism.bar_section_m"),
        ({"slider_x_size_m": [0.1, -0.04, 0.08]}, "mechanism.slider_x_size_m[y]"),
        ({"link_XYZ_kg": 1.0}, "link_XYZ_kg"),
    ],
)
def test_config_errors_name_the_key(mapping, key):
    with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        MechanismSettings.from_mapping(mapping)
