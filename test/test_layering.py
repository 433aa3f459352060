"""Core and shell (docs/architecture.md): the math core and the PyBullet plant import no ROS.

Parsed with ast (not grep), so comments and strings do not count and lazy imports inside
functions do. Allowed to import ROS: the ``nodes/`` packages, ``pantograph_control/launcher.py``
and ``pantograph_control/recording.py``. Everything else (config, settings, kinematics,
dynamics, estimation, trajectories, simulation, controllers/, report, experiment,
pantograph_sim/{mechanism,urdf,plant}, ...) must stay importable without rclpy.
"""

from __future__ import annotations

import ast
import configparser
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("pantograph_control", "pantograph_sim")
SHELL_MODULES = {Path("pantograph_control/launcher.py"), Path("pantograph_control/recording.py")}

# rclpy, any message/service/interface package, launch, and the rosidl runtime.
FORBIDDEN = re.compile(
    r"^(rclpy|rcl|launch|launch_ros|launch_testing|launch_testing_ros|rosidl_runtime_py|rosidl_.*"
    r"|[a-z0-9_]+_(msgs|srvs|interfaces))$"
)
NODE_BASES = {"Node", "LifecycleNode"}


def _python_files() -> list[Path]:
    files = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            if "__pycache__" not in path.parts:
                files.append(path.relative_to(ROOT))
    return files


def _in_nodes(rel: Path) -> bool:
    return "nodes" in rel.parts[:-1]


def _is_core(rel: Path) -> bool:
    return not _in_nodes(rel) and rel not in SHELL_MODULES


def _imported_roots(tree: ast.AST):
    """(top-level module name, line) of every import, including importlib.import_module('x')."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name.split(".")[0], node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module:
                yield node.module.split(".")[0], node.lineno
        elif isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
            if name in {"import_module", "__import__"} and node.args:
                first = node.args[0]
                if isinstance(first, ast.Constant) and isinstance(first.value, str):
                    yield first.value.split(".")[0], node.lineno


def _parse(rel: Path) -> ast.AST:
    return ast.parse((ROOT / rel).read_text(encoding="utf-8"), filename=str(rel))


CORE_FILES = [rel for rel in _python_files() if _is_core(rel)]


def test_there_is_a_core_to_check():
    names = {rel.as_posix() for rel in CORE_FILES}
    for expected in ("pantograph_control/config.py", "pantograph_control/kinematics.py"):
        assert expected in names


@pytest.mark.parametrize("rel", CORE_FILES, ids=[rel.as_posix() for rel in CORE_FILES])
def test_core_module_imports_no_ros(rel: Path):
    offending = [
        f"{rel}:{line}: imports {name}"
        for name, line in _imported_roots(_parse(rel))
        if FORBIDDEN.match(name)
    ]
    assert not offending, (
        "core modules must not import rclpy or message packages (move the code to a nodes/ "
        "package, see docs/architecture.md):\n" + "\n".join(offending)
    )


def test_node_classes_live_in_nodes_packages():
    """A class deriving from rclpy's Node is defined only under a nodes/ package."""
    offending = []
    for rel in _python_files():
        if _in_nodes(rel):
            continue
        for node in ast.walk(_parse(rel)):
            if isinstance(node, ast.ClassDef):
                for base in node.bases:
                    name = base.attr if isinstance(base, ast.Attribute) else getattr(base, "id", None)
                    if name in NODE_BASES:
                        offending.append(f"{rel}:{node.lineno}: class {node.name}({name})")
    assert not offending, "ROS node classes outside nodes/:\n" + "\n".join(offending)


def test_node_files_live_in_nodes_packages():
    misplaced = [rel.as_posix() for rel in _python_files() if rel.stem.endswith("_node") and not _in_nodes(rel)]
    assert not misplaced, f"*_node.py modules outside a nodes/ package: {misplaced}"


def test_nodes_directories_are_packages():
    for package in PACKAGES:
        nodes = ROOT / package / "nodes"
        if nodes.is_dir():
            assert (nodes / "__init__.py").is_file(), f"{nodes} needs an __init__.py (find_packages)"
    assert (ROOT / "pantograph_control" / "nodes" / "__init__.py").is_file()


def _console_scripts() -> dict[str, str]:
    tree = ast.parse((ROOT / "setup.py").read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    specs = [ast.literal_eval(element) for element in value.elts]
                    return {name.strip(): target.strip() for name, target in (s.split("=", 1) for s in specs)}
    raise AssertionError("no console_scripts in setup.py")


def test_node_executables_point_into_nodes_packages():
    scripts = _console_scripts()
    nodes = {name: target for name, target in scripts.items() if name.endswith("_node")}
    assert set(nodes) == {"plant_node", "controller_node", "trajectory_node"}
    for name, target in nodes.items():
        module = target.split(":")[0]
        assert ".nodes." in f".{module}.", f"{name} = {target}: a node's module belongs in a nodes/ package"


def test_setup_cfg_installs_scripts_where_ros2_run_looks():
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    assert cfg["develop"]["script_dir"] == "$base/lib/pantograph_control"
    assert cfg["install"]["install_scripts"] == "$base/lib/pantograph_control"
