"""The package is a valid ament_python ROS 2 package, and installs as ROS expects.

- package.xml parses and validates with catkin_pkg (which colcon and rosdep use) with no
  warning, and names every dependency the code needs;
- colcon (from PyPI, in the venv) recognises the source tree as ``ros.ament_python`` and
  builds it against the pip ROS wheels into a temporary workspace, with and without
  --symlink-install: executables in lib/pantograph_control (where ``ros2 run`` looks),
  config/URDF/launch files and package.xml in share/pantograph_control, the ament index
  marker, and the Python packages with their data files;
- the installed package finds its share directory through the ament index;
- every console script starts what it names (a node script its node, a tool its own command line);
- the pins in requirements/ agree with the lock, and the entry points of set-up are as
  documented (README's first two lines, .ci/run).
"""

from __future__ import annotations

import ast
import importlib
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "pantograph_control"
EXPECTED_SCRIPTS = {
    "plant_node": "pantograph_control.nodes.plant_node:main",
    "controller_node": "pantograph_control.nodes.controller_node:main",
    "trajectory_node": "pantograph_control.nodes.trajectory_node:main",
    "pantograph_composed": "pantograph_control.nodes.composed:main",
    "pantograph_launch": "pantograph_control.tools.launcher:main",
    "pantograph_record": "pantograph_control.tools.recording:main",
    "pantograph_report": "pantograph_control.tools.report:main",
    "pantograph_experiment": "pantograph_control.tools.experiment:main",
    "pantograph_goal": "pantograph_control.tools.goal:main",
    "pantograph_param": "pantograph_control.tools.param:main",
    "pantograph_view": "pantograph_control.nodes.view_node:main",
}
EXPECTED_PACKAGES = {
    "pantograph_control",
    "pantograph_control.core",
    "pantograph_control.core.controllers",
    "pantograph_control.nodes",
    "pantograph_control.tools",
    "pantograph_sim",
}
# Copied into the temporary colcon workspace (what a user's src/pantograph_control holds).
SOURCE_ITEMS = ("package.xml", "setup.py", "setup.cfg", "resource", "pantograph_control",
                "pantograph_sim", "config", "urdf", "launch")
ROS_EXEC_DEPENDS = {
    "rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "trajectory_msgs", "diagnostic_msgs",
    "rosgraph_msgs", "rcl_interfaces", "builtin_interfaces", "ament_index_python", "launch",
    "launch_ros", "python3-numpy", "python3-yaml", "python3-matplotlib", "python3-pybullet-pip",
}


# ------------------------------------------------------------------------ package.xml
def test_package_xml_is_valid_for_catkin_pkg():
    package_mod = pytest.importorskip("catkin_pkg.package", reason="catkin_pkg comes with colcon")
    warnings: list[str] = []
    package = package_mod.parse_package(str(ROOT / "package.xml"), warnings=warnings)
    assert warnings == [], warnings
    package.evaluate_conditions(os.environ)
    warnings = []
    package.validate(warnings=warnings)
    assert warnings == [], warnings

    assert package.name == PACKAGE
    assert package.package_format == 3
    assert package.get_build_type() == "ament_python"
    with open(ROOT / PACKAGE / "__init__.py", encoding="utf-8") as handle:
        version = re.search(r'__version__\s*=\s*"([^"]+)"', handle.read()).group(1)
    assert package.version == version, "package.xml and pantograph_control.__version__ disagree"
    # catkin_pkg demotes a package with a bad e-mail silently elsewhere: check it explicitly.
    for maintainer in package.maintainers:
        assert re.fullmatch(r"[\w.+-]+@[\w-]+(\.[\w-]+)*\.[A-Za-z]{2,}", maintainer.email), maintainer.email

    exec_depends = {d.name for d in package.exec_depends}
    missing = ROS_EXEC_DEPENDS - exec_depends
    assert not missing, f"package.xml lacks exec_depend {sorted(missing)}"
    assert "python3-pytest" in {d.name for d in package.test_depends}


def test_setup_py_declares_the_documented_entry_points():
    tree = ast.parse((ROOT / "setup.py").read_text(encoding="utf-8"))
    scripts = None
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    scripts = [ast.literal_eval(element) for element in value.elts]
    assert scripts is not None
    parsed = {name.strip(): target.strip() for name, target in (s.split("=", 1) for s in scripts)}
    assert parsed == EXPECTED_SCRIPTS


def test_ament_resource_marker_exists():
    marker = ROOT / "resource" / PACKAGE
    assert marker.is_file()


# ------------------------------------------------------------------------ colcon build
def _colcon() -> str:
    candidate = Path(sys.prefix) / "bin" / "colcon"
    if candidate.is_file():
        return str(candidate)
    found = shutil.which("colcon")
    if not found:
        pytest.skip("colcon not installed (pip install -r requirements/dev.txt)")
    return found


def _colcon_env(home: Path) -> dict[str, str]:
    env = dict(os.environ)
    # The pip ROS wheels install their ament index into sys.prefix/share: put it first.
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(p for p in (sys.prefix, os.environ.get("AMENT_PREFIX_PATH")) if p)
    env["COLCON_HOME"] = str(home)  # ignore the user's ~/.colcon/defaults.yaml
    env.pop("COLCON_DEFAULTS_FILE", None)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float = 120) -> str:
    result = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout,
                            stdin=subprocess.DEVNULL)
    output = result.stdout + result.stderr
    assert result.returncode == 0, f"{' '.join(cmd)} failed ({result.returncode}):\n{output}"
    return output


def _make_workspace(base: Path) -> Path:
    src = base / "src" / PACKAGE
    src.mkdir(parents=True)
    for item in SOURCE_ITEMS:
        path = ROOT / item
        if path.is_dir():
            shutil.copytree(path, src / item, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        elif path.is_file():
            shutil.copy2(path, src / item)
    return base


class ColconBuild:
    def __init__(self, ws: Path, symlink: bool):
        self.ws = ws
        self.symlink = symlink
        self.prefix = ws / "install" / PACKAGE  # colcon's default isolated layout
        self.share = self.prefix / "share" / PACKAGE
        self.libexec = self.prefix / "lib" / PACKAGE
        self.site = self.prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
        self.list_output = ""
        self.build_output = ""


@pytest.fixture(scope="module", params=[False, True], ids=["copy", "symlink-install"])
def colcon_build(request, tmp_path_factory) -> ColconBuild:
    colcon = _colcon()
    base = tmp_path_factory.mktemp("colcon_symlink" if request.param else "colcon_copy")
    ws = _make_workspace(base)
    env = _colcon_env(base / "colcon_home")
    build = ColconBuild(ws, request.param)
    build.list_output = _run([colcon, "--log-base", "log", "list", "--base-paths", "src"], ws, env)
    cmd = [colcon, "--log-base", "log", "build", "--base-paths", "src", "--build-base", "build",
           "--install-base", "install", "--event-handlers", "console_direct-"]
    if request.param:
        cmd.append("--symlink-install")
    build.build_output = _run(cmd, ws, env)
    return build


@pytest.mark.slow
def test_colcon_sees_an_ament_python_package(colcon_build: ColconBuild):
    rows = [line.split("\t") for line in colcon_build.list_output.splitlines() if line.strip()]
    assert [row[0] for row in rows] == [PACKAGE], colcon_build.list_output
    assert rows[0][-1] == "(ros.ament_python)", colcon_build.list_output


@pytest.mark.slow
def test_colcon_installs_executables_where_ros2_run_looks(colcon_build: ColconBuild):
    installed = {p.name for p in colcon_build.libexec.iterdir()} if colcon_build.libexec.is_dir() else set()
    assert installed >= set(EXPECTED_SCRIPTS), f"missing {sorted(set(EXPECTED_SCRIPTS) - installed)}"
    for name in EXPECTED_SCRIPTS:
        script = colcon_build.libexec / name
        assert os.access(script, os.X_OK), script
        shebang = script.read_text(encoding="utf-8").splitlines()[0]
        assert shebang.startswith("#!") and "python" in shebang, shebang
    assert not (colcon_build.prefix / "bin").exists() or not any(
        (colcon_build.prefix / "bin" / n).exists() for n in EXPECTED_SCRIPTS
    ), "scripts must not go to bin/ (setup.cfg)"


@pytest.mark.slow
def test_colcon_installs_share_files(colcon_build: ColconBuild):
    share = colcon_build.share
    assert (share / "package.xml").is_file()
    marker = colcon_build.prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE
    assert marker.is_file(), marker
    assert (share / "config" / "pantograph.yaml").is_file()
    assert (share / "urdf" / "pantograph.urdf").is_file(), "urdf/pantograph.urdf (generated, committed)"
    for pattern in ("config/*.yaml", "config/*.xml", "config/*.json", "urdf/*", "launch/*.py"):
        for source in sorted(ROOT.glob(pattern)):
            if source.is_file():
                target = share / source.relative_to(ROOT)
                assert target.is_file(), f"{source.relative_to(ROOT)} not installed to {target}"
    assert list((share / "launch").glob("*.py")), "no launch file installed (launch/*.py)"


@pytest.mark.slow
def test_colcon_installs_python_packages_with_their_data(colcon_build: ColconBuild):
    if colcon_build.symlink:
        # develop mode: an egg-link to the build directory, which symlinks the sources
        links = list(colcon_build.site.glob("*.egg-link"))
        assert links, list(colcon_build.site.iterdir())
        return
    found = {
        ".".join(init.parent.relative_to(colcon_build.site).parts)
        for init in colcon_build.site.rglob("__init__.py")
    }
    assert found >= EXPECTED_PACKAGES, f"missing {sorted(EXPECTED_PACKAGES - found)}"
    assert "test" not in {name.split(".")[0] for name in found}
    for package in ("pantograph_control", "pantograph_sim"):
        for source in sorted((ROOT / package).rglob("*")):
            if source.is_file() and "__pycache__" not in source.parts and source.suffix != ".pyc":
                target = colcon_build.site / source.relative_to(ROOT)
                assert target.is_file(), f"{source.relative_to(ROOT)} not installed (package_data?)"


@pytest.mark.slow
def test_sourced_install_finds_its_share_through_the_ament_index(colcon_build: ColconBuild, tmp_path):
    """`source install/setup.bash`, then the installed copy (not the checkout) is used."""
    if shutil.which("bash") is None:
        pytest.skip("no bash")
    env = _colcon_env(tmp_path / "colcon_home")
    env.pop("PANTOGRAPH_CONTROL_SHARE", None)
    env.pop("PYTHONPATH", None)
    code = (
        "import pantograph_control, ament_index_python.packages as a\n"
        "from pantograph_control.core.parameter_file import find_share_file\n"
        "print(a.get_package_share_directory('pantograph_control'))\n"
        "print(find_share_file('config/pantograph.yaml'))\n"
        "print(pantograph_control.__file__)\n"
    )
    script = f'source "{colcon_build.ws}/install/setup.bash" && exec "{sys.executable}" -c "$1"'
    out = _run(["bash", "-c", script, "bash", code], tmp_path, env).strip().splitlines()
    share_dir, config, module = (Path(line) for line in out[-3:])
    assert share_dir == colcon_build.share
    assert config == colcon_build.share / "config" / "pantograph.yaml"
    expected_home = colcon_build.ws / "build" if colcon_build.symlink else colcon_build.site
    assert expected_home in module.parents, f"imported {module}, expected under {expected_home}"


def _script_dirs(dist) -> list[Path]:
    """Where the console scripts of an installed distribution go.

    ``<prefix>/bin`` for pip (the venv's, editable or not); ``<prefix>/lib/pantograph_control``
    for colcon (setup.cfg's script_dir, where ``ros2 run`` looks), ``<prefix>`` being three levels
    above the ``lib/python3.X/site-packages`` that holds the distribution's metadata, or an
    ``AMENT_PREFIX_PATH`` entry of the package (a symlink install keeps its metadata in build/).
    """
    prefixes = [Path(sys.prefix), Path(str(dist.locate_file(""))).resolve().parents[2]]
    prefixes += [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p.endswith(PACKAGE)]
    return [d for prefix in prefixes for d in (prefix / "bin", prefix / "lib" / PACKAGE) if d.is_dir()]


@pytest.mark.install
def test_installed_distribution_has_the_console_scripts():
    """The installed package (pip editable under `make test`, colcon's under `colcon test`) has its scripts."""
    import json
    from importlib import metadata

    try:
        dist = metadata.distribution(PACKAGE)
    except metadata.PackageNotFoundError:
        pytest.skip("pantograph_control is not installed here (a bare checkout)")
    url = json.loads(dist.read_text("direct_url.json") or "{}").get("url", "")
    if url.startswith("file://") and Path(url[len("file://"):]).resolve() != ROOT.resolve():
        pytest.skip(f"pip-installed from another checkout ({url}), not from {ROOT}: `make venv` reinstalls")
    scripts = {ep.name: ep.value for ep in dist.entry_points if ep.group == "console_scripts"}
    assert scripts == EXPECTED_SCRIPTS
    folders = _script_dirs(dist)
    complete = [d for d in folders if all((d / name).is_file() for name in EXPECTED_SCRIPTS)]
    assert complete, f"no folder holds all of {sorted(EXPECTED_SCRIPTS)}; looked in {folders}"


# ------------------------------------------------------------------------ pip install
@pytest.mark.install
def test_find_share_file_without_any_ros_environment(tmp_path):
    """pip ROS wheels, nothing sourced: no AMENT_PREFIX_PATH; the source tree is found."""
    env = {k: v for k, v in os.environ.items() if k not in {"AMENT_PREFIX_PATH", "PANTOGRAPH_CONTROL_SHARE"}}
    env["PYTHONPATH"] = str(ROOT)
    code = "from pantograph_control.core.parameter_file import find_share_file; print(find_share_file('config/pantograph.yaml'))"
    out = _run([sys.executable, "-c", code], tmp_path, env).strip().splitlines()
    assert Path(out[-1]).resolve() == (ROOT / "config" / "pantograph.yaml").resolve()


@pytest.mark.install
@pytest.mark.parametrize("name", sorted(EXPECTED_SCRIPTS))
def test_console_script_starts_what_it_names(name: str, monkeypatch, capsys):
    """A node script hands its own Node class and node name to run_node; a tool answers --help as itself."""
    module_name, func = EXPECTED_SCRIPTS[name].split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        missing = (exc.name or "").split(".")[0]
        if missing == "rclpy" or missing.endswith("_msgs"):
            pytest.skip(f"{module_name} needs {missing}, not importable here")
        raise
    main = getattr(module, func)
    if hasattr(module, "run_nodes"):  # the composed deployment: its node classes in one process
        from rclpy.node import Node

        started = {}
        monkeypatch.setattr(module, "run_nodes", lambda classes, name_, args, connect=None: started.update(
            classes=classes, name=name_, args=args, connect=connect) or 0)
        assert main(["--ros-args"]) == 0
        assert started["name"] == name and started["args"] == ["--ros-args"]
        assert started["connect"] is module.close_loop_in_process  # real time: the loop closed in the process
        assert {cls.__name__ for cls in started["classes"]} == {"PlantNode", "ControllerNode", "TrajectoryNode"}
        assert all(issubclass(cls, Node) for cls in started["classes"])
    elif hasattr(module, "run_node"):
        from rclpy.node import Node

        started = {}
        monkeypatch.setattr(module, "run_node", lambda cls, node_name, args: started.update(
            cls=cls, node_name=node_name, args=args) or 0)
        assert main(["--ros-args"]) == 0
        assert issubclass(started["cls"], Node) and started["cls"].__module__ == module_name
        assert started["node_name"] == name and started["args"] == ["--ros-args"]
    else:
        with pytest.raises(SystemExit) as done:
            main(["--help"])
        assert done.value.code == 0
        assert capsys.readouterr().out.startswith(f"usage: {name}")


# ------------------------------------------------------------------------ set-up files
def _pins(path: Path) -> dict[str, str]:
    pins = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if not line or line.startswith("-"):
            continue
        match = re.fullmatch(r"([A-Za-z0-9_.-]+)(\[[^\]]*\])?==([^\s;]+)", line)
        assert match, f"{path.name}: not an exact pin: {line!r}"
        pins[re.sub(r"[-_.]+", "-", match.group(1)).lower()] = match.group(3)
    return pins


def test_requirements_are_pinned_and_match_the_lock():
    lock = _pins(ROOT / "requirements" / "constraints.txt")
    for name in ("ros-pip.txt", "dev.txt"):
        for package, version in _pins(ROOT / "requirements" / name).items():
            assert lock.get(package) == version, (
                f"requirements/{name} pins {package}=={version} but constraints.txt has "
                f"{lock.get(package)}: run `make lock`"
            )
    # the egg-info folders the ROS wheels leave (rclpy, std_msgs, ...) are not PyPI packages
    assert "rclpy" not in lock and "std-msgs" not in lock


def test_ci_runs_make_test_and_readme_starts_with_the_two_commands():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert ci.startswith("#!/usr/bin/env bash\n")
    assert "set -euo pipefail" in ci
    commands = [line for line in ci.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    assert commands[-1].strip() == "make test"
    readme = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert readme[0].startswith("make demo")
    assert readme[1].startswith("make test")
