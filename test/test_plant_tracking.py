"""The PyBullet plant under closed-loop tracking at the paper's hardest case (20 rad/s, 4 kg).

Issue 3: along the 20 rad/s trajectory the end-effector follows the decoupled kinematics
``E = (5.75 xa, -4.75 ya, -4.75 za)`` within 0.01 mm, the loop closures hold within 0.01 mm
and the platform keeps its orientation. Checked at every control tick of a closed-loop run.
"""

from __future__ import annotations

import numpy as np
import pytest

from pantograph_control.core.controllers import make_controller
from pantograph_control.core.dynamics import NominalModel
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.settings import load_settings
from pantograph_control.core.trajectories import make_trajectory
from pantograph_sim.plant import Plant

TOLERANCE_M = 1e-5  # 0.01 mm


@pytest.mark.parametrize("payload_kg", [0.0, 4.0])
def test_kinematics_and_closures_hold_along_the_20_rad_s_trajectory(payload_kg):
    settings = load_settings()
    rate = settings.rates.control_hz
    kinematics = PantographKinematics(settings.geometry)
    trajectory = make_trajectory("sine_20", settings.trajectories, kinematics)
    controller = make_controller("ffopid", settings.controller, NominalModel.from_settings(settings), rate,
                                 settings.actuators.force_limit_N)
    n = int(round(0.8 * rate))  # the ramp-up and the first full-amplitude periods: peak speed ~1.9 m/s at E
    worst = {"kinematics": 0.0, "closure": 0.0, "tilt": 0.0, "speed": 0.0}
    with Plant(settings, payload_kg=payload_kg) as plant:
        start = trajectory.sample(0.0)
        plant.reset(start.q_m)
        for k in range(n):
            t = k / rate
            q, qd = plant.measure()
            plant.step(controller.update(t, q, qd, trajectory.sample(t)))
            q_true, qd_true = plant.true_state()
            worst["kinematics"] = max(worst["kinematics"], np.max(np.abs(plant.end_effector() - kinematics.forward(q_true))))
            worst["closure"] = max(worst["closure"], plant.closure_error_m())
            worst["tilt"] = max(worst["tilt"], plant.end_effector_tilt_rad())
            worst["speed"] = max(worst["speed"], np.linalg.norm(kinematics.magnification * qd_true))
    assert worst["speed"] > 1.0  # the run did reach the fast part (m/s at the end-effector)
    assert worst["kinematics"] < TOLERANCE_M, worst
    assert worst["closure"] < TOLERANCE_M, worst
    assert worst["tilt"] < 1e-5, worst  # rad: the platform only translates
