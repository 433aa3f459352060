"""The four tiers of docs/architecture.md, one folder each, checked on every import.

========  ==============================  ==========================================
tier      folder                          may import (besides the standard library)
========  ==============================  ==========================================
core      ``pantograph_control/core/``    core; numpy, PyYAML
sim       ``pantograph_sim/``             core, sim; PyBullet
shell     ``pantograph_control/nodes/``   core, sim, shell; rclpy and ROS messages
tools     ``pantograph_control/tools/``   everything
========  ==============================  ==========================================

Parsed with ast (not grep), so comments and strings do not count and lazy imports inside
functions do. There are no exceptions: a module that needs a higher tier belongs there.
"""

from __future__ import annotations

import ast
import configparser
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("pantograph_control", "pantograph_sim")
TIERS = ("core", "sim", "shell", "tools")

# rclpy, any message/service/interface package, launch, and the rosidl runtime.
ROS = re.compile(
    r"^(rclpy|rcl|launch|launch_ros|launch_testing|launch_testing_ros|rosidl_runtime_py|rosidl_.*"
    r"|rosgraph_msgs|[a-z0-9_]+_(msgs|srvs|interfaces))$"
)
#: Third-party packages that belong to one tier and above (the rest, numpy and yaml, are free).
THIRD_PARTY_TIER = {"pybullet": "sim", "matplotlib": "tools", "rosbags": "tools", "mcap": "tools",
                    "mcap_ros2": "tools", "dask": "tools", "distributed": "tools", "tqdm": "tools"}
NODE_BASES = {"Node", "LifecycleNode"}


def tier_of_file(rel: Path) -> str:
    """The tier of a package file, from its folder alone."""
    parts = rel.parts
    if parts[0] == "pantograph_sim":
        return "sim"
    if len(parts) > 2 and parts[1] in ("core", "data"):
        return "core"
    if len(parts) > 2 and parts[1] == "nodes":
        return "shell"
    if len(parts) > 2 and parts[1] == "tools":
        return "tools"
    if rel == Path("pantograph_control/__init__.py"):
        return "core"
    raise AssertionError(f"{rel} is in no tier: put it under core/, nodes/ or tools/ (docs/architecture.md)")


def tier_of_import(module: str) -> str | None:
    """The tier an imported module belongs to, or None for the standard library, numpy and yaml."""
    parts = module.split(".")
    if parts[0] == "pantograph_sim":
        return "sim"
    if parts[0] == "pantograph_control":
        if len(parts) == 1 or parts[1] in ("core", "data"):
            return "core"
        return {"nodes": "shell", "tools": "tools"}.get(parts[1], "unknown")
    if ROS.match(parts[0]):
        return "shell"
    return THIRD_PARTY_TIER.get(parts[0])


def _python_files() -> list[Path]:
    files = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            if "__pycache__" not in path.parts:
                files.append(path.relative_to(ROOT))
    return files


def _imports(tree: ast.AST, rel: Path):
    """(absolute module name, line) of every import, including importlib.import_module('x')."""
    package = ".".join(rel.with_suffix("").parts[:-1])
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                yield ".".join(base + ([node.module] if node.module else [])), node.lineno
            elif node.module:
                if node.module in ("pantograph_control",):  # from pantograph_control import nodes
                    for alias in node.names:
                        yield f"{node.module}.{alias.name}", node.lineno
                else:
                    yield node.module, node.lineno
        elif isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
            if name in {"import_module", "__import__"} and node.args:
                first = node.args[0]
                if isinstance(first, ast.Constant) and isinstance(first.value, str):
                    yield first.value, node.lineno


def _parse(rel: Path) -> ast.AST:
    return ast.parse((ROOT / rel).read_text(encoding="utf-8"), filename=str(rel))


FILES = _python_files()


def test_every_module_is_in_a_tier_and_every_tier_has_modules():
    tiers = {tier_of_file(rel) for rel in FILES}
    assert tiers == set(TIERS)


def test_tier_rules_catch_what_they_should():
    """The classifier itself: a core import of rclpy, PyBullet or a tool is above core."""
    rank = TIERS.index
    assert rank(tier_of_import("rclpy.node")) > rank("core")
    assert rank(tier_of_import("sensor_msgs.msg")) > rank("sim")
    assert rank(tier_of_import("pybullet")) > rank("core")
    assert rank(tier_of_import("pantograph_control.tools.report")) > rank("shell")
    assert rank(tier_of_import("pantograph_control.nodes.qos")) > rank("sim")
    assert tier_of_import("numpy") is None and tier_of_import("math") is None
    assert tier_of_import("pantograph_control.core.kinematics") == "core"


@pytest.mark.parametrize("rel", FILES, ids=[rel.as_posix() for rel in FILES])
def test_module_imports_nothing_from_a_tier_above_its_own(rel: Path):
    own = TIERS.index(tier_of_file(rel))
    offending = []
    for module, line in _imports(_parse(rel), rel):
        tier = tier_of_import(module)
        if tier == "unknown" or (tier is not None and TIERS.index(tier) > own):
            offending.append(f"{rel}:{line}: imports {module} ({tier} tier)")
    assert not offending, (
        f"a {tier_of_file(rel)}-tier module imports from a tier above its own "
        "(move the code up, or the dependency down; docs/architecture.md):\n" + "\n".join(offending)
    )


def test_node_classes_live_in_the_shell():
    """A class deriving from rclpy's Node is defined only under pantograph_control/nodes/."""
    offending = []
    for rel in FILES:
        if tier_of_file(rel) == "shell":
            continue
        for node in ast.walk(_parse(rel)):
            if isinstance(node, ast.ClassDef):
                for base in node.bases:
                    name = base.attr if isinstance(base, ast.Attribute) else getattr(base, "id", None)
                    if name in NODE_BASES:
                        offending.append(f"{rel}:{node.lineno}: class {node.name}({name})")
    assert not offending, "ROS node classes outside nodes/:\n" + "\n".join(offending)


def test_node_files_live_in_the_shell():
    misplaced = [rel.as_posix() for rel in FILES if rel.stem.endswith("_node") and tier_of_file(rel) != "shell"]
    assert not misplaced, f"*_node.py modules outside pantograph_control/nodes/: {misplaced}"


def test_tier_folders_are_packages():
    for folder in ("pantograph_control/core", "pantograph_control/nodes", "pantograph_control/tools", "pantograph_sim"):
        assert (ROOT / folder / "__init__.py").is_file(), f"{folder} needs an __init__.py (find_packages)"


def _console_scripts() -> dict[str, str]:
    tree = ast.parse((ROOT / "setup.py").read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    specs = [ast.literal_eval(element) for element in value.elts]
                    return {name.strip(): target.strip() for name, target in (s.split("=", 1) for s in specs)}
    raise AssertionError("no console_scripts in setup.py")


def test_node_executables_point_into_the_shell():
    scripts = _console_scripts()
    nodes = {name: target for name, target in scripts.items() if name.endswith("_node")}
    assert {"plant_node", "controller_node", "trajectory_node"} <= set(nodes)
    for name, target in nodes.items():
        module = target.split(":")[0]
        assert module.startswith("pantograph_control.nodes."), f"{name} = {target}: a node's module belongs in nodes/"


def test_setup_cfg_installs_scripts_where_ros2_run_looks():
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    assert cfg["develop"]["script_dir"] == "$base/lib/pantograph_control"
    assert cfg["install"]["install_scripts"] == "$base/lib/pantograph_control"


def _module_map() -> str:
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    return text.split("## Modules", 1)[1].split("\n## ", 1)[0]


#: The folder of each tier line (``- **core, ...**:``) of the map.
TIER_FOLDERS = {"core": "pantograph_control/core", "sim": "pantograph_sim", "shell": "pantograph_control/nodes",
                "tools": "pantograph_control/tools"}


def _mapped_modules():
    """(folder, name) of each module the map's tier lines name: outside parentheses, and inside the parentheses
    right after a package (``pkg/`` (``a``, ``b``)); the rest in parentheses is description."""
    for tier, body in re.findall(r"^- \*\*(\w+)[^*]*\*\*:(.*?)(?=^- |\Z)", _module_map(), re.M | re.S):
        depth, package = 0, None
        for token in re.findall(r"[()]|`[^`]+`", body):
            depth += {"(": 1, ")": -1}.get(token, 0)
            name = token.strip("`")
            if token in "()" or not re.fullmatch(r"[a-z_]+/?", name):
                package = package if depth else None
            elif depth == 0:
                package = name if name.endswith("/") else None
                yield Path(TIER_FOLDERS[tier]), name
            elif depth == 1 and package:
                yield Path(TIER_FOLDERS[tier]) / package, name


def test_every_module_the_architecture_doc_names_exists():
    """The other direction: a module removed or merged cannot stay in the map."""
    mapped = list(_mapped_modules())
    assert len(mapped) > 100  # the parser found the tier lines
    gone = [str(folder / name) for folder, name in mapped
            if not ((ROOT / folder / name / "__init__.py").exists() or (ROOT / folder / f"{name}.py").exists())]
    assert not gone, f"docs/architecture.md 'Modules' names modules that do not exist: {gone}"


def test_every_module_is_named_in_the_architecture_doc():
    """docs/architecture.md "Modules" names each module once, so the map cannot fall behind the code."""
    modules = _module_map()
    named = set(re.findall(r"`([a-z_]+)/?`", modules))
    missing = sorted(str(rel) for rel in FILES
                     if rel.stem not in ("__init__", "__main__") and rel.stem not in named)
    assert not missing, f"modules not named in docs/architecture.md 'Modules': {missing}"


def test_no_module_imports_a_private_name_from_another_folder():
    """A helper shared across folders is public (``report.plots.save_figure``, not ``study.outputs._save``)."""
    offending = []
    for rel in FILES:
        for node in ast.walk(_parse(rel)):
            if isinstance(node, ast.ImportFrom) and node.module and not node.level and \
                    node.module.startswith(PACKAGES) and node.module.split(".")[:-1] != list(rel.parts[:-1]):
                offending += [f"{rel}:{node.lineno}: {node.module}.{a.name}" for a in node.names
                              if a.name.startswith("_") and not a.name.startswith("__")]
    assert not offending, "private names imported from another folder:\n" + "\n".join(offending)
