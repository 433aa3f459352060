"""ament_python package pantograph_control (colcon build, or pip install -e . without ROS).

Dependencies: package.xml names every ROS and rosdep dependency. install_requires lists only
the plain PyPI packages the core cannot run without, unpinned, so it never fights an apt or
rosdep install; exact pins live in requirements/ (see docs/install.md). The ROS 2 pip wheels
(requirements/ros-pip.txt) are deliberately NOT install_requires: on a machine with apt ROS
they would shadow /opt/ros/jazzy.
"""

from glob import glob
import os

from setuptools import find_packages, setup

PACKAGE = "pantograph_control"
HERE = os.path.dirname(os.path.abspath(__file__))


def _files(pattern: str) -> list[str]:
    """Files matching pattern, relative to this directory (setuptools wants relative paths)."""
    return sorted(
        os.path.relpath(path, HERE)
        for path in glob(os.path.join(HERE, pattern))
        if os.path.isfile(path)
    )


def _version() -> str:
    with open(os.path.join(HERE, PACKAGE, "__init__.py"), encoding="utf-8") as handle:
        for line in handle:
            if line.startswith("__version__"):
                return line.split("=", 1)[1].strip().strip("\"'")
    raise RuntimeError("no __version__ in pantograph_control/__init__.py")


SHARE = os.path.join("share", PACKAGE)

setup(
    name=PACKAGE,
    version=_version(),
    description="Robust trajectory-tracking control of a 3D translational pantograph (ROS 2 Jazzy)",
    license="Apache-2.0",
    python_requires=">=3.10",
    packages=find_packages(exclude=["test", "test.*", "bench", "bench.*"]),
    # Non-Python files inside the packages (e.g. pantograph_control/data/*.yaml): a plain
    # colcon build (no --symlink-install) copies only what is listed here.
    package_data={"": ["*.yaml", "*.yml", "*.json", "*.csv", "*.urdf", "*.txt"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [os.path.join("resource", PACKAGE)]),
        (SHARE, ["package.xml"]),
        (os.path.join(SHARE, "config"), _files("config/*.yaml") + _files("config/*.xml") + _files("config/*.json")),
        (os.path.join(SHARE, "urdf"), _files("urdf/*")),
        (os.path.join(SHARE, "launch"), _files("launch/*.py")),
    ],
    install_requires=["setuptools", "numpy", "PyYAML", "pybullet"],
    extras_require={"test": ["pytest", "pytest-timeout"]},
    zip_safe=False,
    entry_points={
        "console_scripts": [
            "plant_node = pantograph_control.nodes.plant_node:main",
            "controller_node = pantograph_control.nodes.controller_node:main",
            "trajectory_node = pantograph_control.nodes.trajectory_node:main",
            "pantograph_composed = pantograph_control.nodes.composed:main",
            "pantograph_launch = pantograph_control.tools.launcher:main",
            "pantograph_record = pantograph_control.tools.recording:main",
            "pantograph_report = pantograph_control.tools.report:main",
            "pantograph_experiment = pantograph_control.tools.experiment:main",
            "pantograph_goal = pantograph_control.tools.goal:main",
            "pantograph_param = pantograph_control.tools.param:main",
            "pantograph_view = pantograph_control.nodes.view_node:main",
        ],
    },
)
