"""A new controller or trajectory is one module plus its YAML section (docs/architecture.md).

A toy fourth controller, defined in this file and nowhere else, runs through the in-process
loop, the tuning procedure and the controller node's parameter validation; a toy trajectory
runs through the settings, the builder and the loop. Both are registered only for the test
(the fixtures unregister them), so the rest of the suite sees the three built-in controllers.
"""

from __future__ import annotations

import logging
import sys
import types
from dataclasses import dataclass, field

import numpy as np
import pytest
import yaml

from pantograph_control.core.closed_loop import NominalSimulatedPlant, run_closed_loop
from pantograph_control.core.controllers import (
    CONTROLLERS,
    IPIDGains,
    TrackingController,
    make_controller,
    register_controller,
)
from pantograph_control.core.dynamics import NominalModel
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.schema import ConfigError, check_fields, param
from pantograph_control.core.settings import load_settings
from pantograph_control.core.parameter_file import read_parameter_file
from pantograph_control.core.trajectories import (
    TRAJECTORIES,
    BackAndForthTrajectory,
    TrajectorySettings,
    make_trajectory,
    quintic_blend,
    register_trajectory,
)


# ------------------------------------------------------------- the toy controller
@dataclass(frozen=True)
class ToyGains(IPIDGains):
    """IPID gains plus the share of the nominal feed-forward the toy applies [-], in [0, 1]."""

    feedforward_share: float = param(
        0.5, unit="-", ge=0.0, le=1.0, description="{OWNER} share of the nominal feed-forward applied."
    )
    key: str = field(default="controller.toy", repr=False, compare=False)


class ToyController(TrackingController):
    """FFOPID with a share of its feed-forward: ``u = s ID_N(q_D, qd_D, qdd_D) + IPID(q_D - q)``."""

    def __init__(self, gains: ToyGains, model, rate_hz: float, force_limit_N):
        self.model = model
        super().__init__(gains, rate_hz, force_limit_N)

    def _feedforward_and_error(self, q, qd, desired):
        ff = self.gains.feedforward_share * np.asarray(
            self.model.inverse_dynamics(desired.q_m, desired.qd_m_s, desired.qdd_m_s2), dtype=float)
        return ff, np.asarray(desired.q_m) - q, np.asarray(desired.qd_m_s) - qd


#: The toy's YAML section (what a newcomer adds to config/pantograph.yaml).
TOY_SECTION = {**IPIDGains(key="controller.toy").to_mapping(), "feedforward_share": 0.5}


@pytest.fixture
def toy():
    register_controller("toy", ToyGains)(ToyController)
    yield ToyController
    CONTROLLERS.pop("toy")


@pytest.fixture
def toy_config(tmp_path, toy):
    """config/pantograph.yaml plus the toy's section, with the toy active."""
    document = read_parameter_file("config/pantograph.yaml")
    document["controller"]["toy"] = dict(TOY_SECTION)
    document["controller"]["type"] = "toy"
    path = tmp_path / "toy.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": document}}, sort_keys=False))
    return path, document


def test_toy_controller_runs_in_the_in_process_loop(toy_config):
    settings = load_settings(toy_config[0])
    assert settings.controller.type == "toy" and settings.controller.toy.feedforward_share == 0.5
    model = NominalModel.from_settings(settings)
    rate, limit = settings.rates.control_hz, settings.actuators.force_limit_N
    controller = make_controller(None, settings.controller, model, rate, limit)
    assert isinstance(controller, ToyController) and controller.name == "toy"
    trajectory = make_trajectory("sine_20", settings.trajectories, PantographKinematics(settings.geometry))
    d = trajectory.sample(0.3)  # on the trajectory the IPID term is zero: half the inverse dynamics
    np.testing.assert_allclose(controller.update(0.3, d.q_m, d.qd_m_s, d),
                               0.5 * model.inverse_dynamics(d.q_m, d.qd_m_s, d.qdd_m_s2), rtol=1e-12)

    def run(name):
        law = make_controller(name, settings.controller, model, rate, limit)
        plant = NominalSimulatedPlant(NominalModel.from_settings(settings), rate, 1)
        return run_closed_loop(law, trajectory, plant, rate, duration_s=0.5)

    toy_run, ffopid_run = run("toy"), run("ffopid")
    assert toy_run.failure is None and toy_run.controller == "toy"
    # Half the model's force: it tracks, but worse than the full feed-forward and better than none.
    assert ffopid_run.metrics.max_error_m < toy_run.metrics.max_error_m < run("ipid").metrics.max_error_m


def test_toy_controller_is_tuned_with_the_others(toy_config):
    from pantograph_control.tools.tuning import TuningOptions, controller_section_yaml, tune

    settings = load_settings(toy_config[0])
    report = tune(settings, TuningOptions(pose_step_s=0.05))  # coarse poses: the same rule, faster
    toy_gains, ffopid_gains = report.settings.toy, report.settings.ffopid
    assert isinstance(toy_gains, ToyGains)
    assert (toy_gains.K, toy_gains.Kp, toy_gains.Ki) == (ffopid_gains.K, ffopid_gains.Kp, ffopid_gains.Ki)
    text = controller_section_yaml(report)
    assert "  toy:\n" in text and "feedforward_share: 0.5" in text and '"toy"' in text
    again = yaml.safe_load(text)["controller"]
    assert again["toy"]["K"] == list(ffopid_gains.K)


class _ParameterHost:
    """Just what ParameterManager asks of a node: declare, get, the two callbacks, a logger."""

    def __init__(self):
        self.values = {}

    def declare_parameters(self, namespace, parameters):
        self.values.update({name: default for name, default, _ in parameters})

    def get_parameter(self, name):
        from rclpy.parameter import Parameter

        return Parameter(name, value=self.values[name])

    def add_on_set_parameters_callback(self, callback):
        self.on_set = callback

    def add_post_set_parameters_callback(self, callback):
        self.post_set = callback

    def get_logger(self):
        return logging.getLogger("toy_controller_node")

    def get_name(self):
        return "toy_controller_node"

    def set(self, name, value):
        from rclpy.parameter import Parameter

        parameter = Parameter(name, value=value)
        result = self.on_set([parameter])
        if result.successful:
            self.values[name] = value
            self.post_set([parameter])
        return result


@pytest.mark.ros
def test_toy_controller_passes_the_controller_nodes_parameter_validation(toy_config):
    pytest.importorskip("rclpy")
    from pantograph_control.core.control_loop import build_controller_config
    from pantograph_control.nodes.parameters import ParameterManager, schema_for

    document = toy_config[1]
    document["controller"]["type"] = "ffopid"  # the node starts on a built-in one, then switches
    specs = schema_for("controller_node", document)
    assert {f"controller.toy.{key}" for key in TOY_SECTION} <= {spec.name for spec in specs}
    committed = []
    host = _ParameterHost()
    manager = ParameterManager(host, specs, build_controller_config, lambda config, names: committed.append(config))
    assert manager.snapshot.stack.controller.name == "ffopid"

    assert host.set("controller.type", "toy").successful
    assert isinstance(committed[-1].stack.controller, ToyController)
    refused = host.set("controller.toy.feedforward_share", 2.0)
    assert not refused.successful and "controller.toy.feedforward_share must be <= 1, got 2.0" in refused.reason
    assert host.set("controller.toy.feedforward_share", 0.25).successful
    assert committed[-1].stack.controller.gains.feedforward_share == 0.25
    refused = host.set("controller.type", "pid")
    assert not refused.successful and "'ipid', 'ffopid', 'nric', 'toy'" in refused.reason


# ------------------------------------------------------------- the toy trajectory
@dataclass(frozen=True)
class LineSettings:
    """A straight rest-to-rest move between two end-effector points [m] in ``duration_s`` [s]."""

    start_m: tuple = param((0.855, -0.0145, 0.0), unit="m", ge=-2.0, le=2.0, description="{owner}: start point E.")
    goal_m: tuple = param((0.9, -0.03, 0.05), unit="m", ge=-2.0, le=2.0, description="{owner}: goal point E.")
    duration_s: float = param(0.4, unit="s", gt=0.0, le=60.0, description="{owner}: duration of the move.")
    key: str = field(default="trajectories.line", repr=False, compare=False)

    def __post_init__(self):
        check_fields(self, self.key)


class LineTrajectory(BackAndForthTrajectory):
    """``E(tau) = E0 + (E1 - E0) s(tau / T)`` with the quintic time law, one stroke."""

    def __init__(self, settings: LineSettings, kinematics, start_time_s=0.0, name="line"):
        self.E0 = np.asarray(settings.start_m)
        self.delta = np.asarray(settings.goal_m) - self.E0
        super().__init__(name, kinematics, settings.duration_s, 1, start_time_s, settings.key)

    def _stroke(self, tau):
        s, ds, d2s = quintic_blend(tau / self.stroke_s)
        T = self.stroke_s
        return self.E0 + s[:, None] * self.delta, (ds / T)[:, None] * self.delta, (d2s / T**2)[:, None] * self.delta


@pytest.fixture
def line():
    register_trajectory("line", LineSettings, duration_s=0.3)(LineTrajectory)
    yield LineTrajectory
    TRAJECTORIES.pop("line")


def test_toy_trajectory_is_one_module_plus_its_yaml_section(line):
    defaults = TrajectorySettings()
    assert defaults.line.duration_s == 0.3  # the registered preset
    settings = TrajectorySettings.from_mapping({"line": {"goal_m": [0.88, -0.02, 0.04]}})
    assert settings.line.goal_m == (0.88, -0.02, 0.04) and settings.line.duration_s == 0.3
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['speed'\] in section 'trajectories.line'"):
        TrajectorySettings.from_mapping({"line": {"speed": 1.0}})
    kin = PantographKinematics(load_settings().geometry)
    trajectory = make_trajectory("line", settings, kin)
    np.testing.assert_allclose(trajectory.sample_ee_many([0.3])[0][0], [0.88, -0.02, 0.04], rtol=0, atol=1e-12)
    base = load_settings()
    model = NominalModel.from_settings(base)
    controller = make_controller("ffopid", base.controller, model, base.rates.control_hz, base.actuators.force_limit_N)
    plant = NominalSimulatedPlant(NominalModel.from_settings(base), base.rates.control_hz, 1)
    result = run_closed_loop(controller, trajectory, plant, base.rates.control_hz)
    assert result.failure is None and result.trajectory == "line" and result.metrics.max_error_m < 1e-3


def test_a_new_module_in_the_package_folder_is_imported(tmp_path, monkeypatch):
    """How a new file registers without an import line anywhere: the package imports its folder."""
    from pantograph_control.core.registry import Registry, import_submodules

    package = tmp_path / "plugins"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "newcomer.py").write_text("from plugins_registry import FOUND\nFOUND.add('newcomer', object())\n")
    found = Registry("plugin")
    module = types.ModuleType("plugins_registry")
    module.FOUND = found
    monkeypatch.setitem(sys.modules, "plugins_registry", module)
    monkeypatch.syspath_prepend(str(tmp_path))
    import_submodules("plugins", [str(package)])
    assert found.names() == ("newcomer",)
