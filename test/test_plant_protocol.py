"""Both simulated plants behave as the Plant protocol says (core/closed_loop.py).

The same checks run, through the protocol's methods only, on the in-process nominal plant
and on the PyBullet multibody plant: reset puts the state where asked, measure (noise-free)
reports the true state, a held force accelerates the sliders along it, and the end effector
is the forward kinematics of the true sliders.
"""

from __future__ import annotations

import numpy as np
import pytest

from pantograph_control.core.closed_loop import NominalSimulatedPlant, Plant
from pantograph_control.core.dynamics import NominalModel
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.settings import load_settings
from pantograph_control.core.trajectories import make_trajectory

SETTINGS = load_settings()
KIN = PantographKinematics(SETTINGS.geometry)
RATE = SETTINGS.rates.control_hz
START = make_trajectory("sine_20", SETTINGS.trajectories, KIN).start.q_m


@pytest.fixture(params=["nominal", "pybullet"])
def plant(request):
    if request.param == "nominal":
        yield NominalSimulatedPlant(NominalModel.from_settings(SETTINGS), RATE, SETTINGS.rates.physics_substeps)
        return
    pytest.importorskip("pybullet")
    from dataclasses import replace

    from pantograph_control.core.mechanism import PlantSettings
    from pantograph_sim.plant import Plant as PyBulletPlant

    noiseless = replace(SETTINGS.plant or PlantSettings(), noise_variance_m2=0.0)
    with PyBulletPlant(SETTINGS, plant=noiseless) as pybullet_plant:
        yield pybullet_plant


def test_reset_measure_and_end_effector_report_the_state_set(plant):
    assert isinstance(plant, Plant)
    qd0 = np.array([0.01, -0.02, 0.015])
    plant.reset(START, qd0)
    q, qd = plant.true_state()
    np.testing.assert_allclose(q, START, rtol=0, atol=1e-9)
    np.testing.assert_allclose(qd, qd0, rtol=0, atol=1e-9)
    q_m, qd_m = plant.measure()
    np.testing.assert_array_equal(q_m, q)
    np.testing.assert_array_equal(qd_m, qd)
    np.testing.assert_allclose(plant.end_effector(), KIN.forward(START), rtol=0, atol=1e-7)


def test_a_held_force_accelerates_the_sliders_along_it(plant):
    """Gravity compensation plus ``M_N a``: the sliders accelerate as ``a`` (the PyBullet
    mechanism's inertia is not the nominal one, so only within a factor of 2 there)."""
    model = NominalModel.from_settings(SETTINGS)
    a = np.array([1.0, -0.5, 0.8])  # [m/s^2]
    force = model.gravity(START) + model.mass_matrix(START) @ a
    plant.reset(START)
    n = 20
    for _ in range(n):
        plant.step(force)
    t = n / RATE
    q, qd = plant.true_state()
    ratio = qd / (a * t)
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio
    # Constant acceleration from rest: travel = velocity * t / 2.
    np.testing.assert_allclose(q - START, 0.5 * qd * t, rtol=0.05)
    np.testing.assert_allclose(plant.end_effector(), KIN.forward(q), rtol=0, atol=1e-7)
    plant.reset(START)  # a reset starts over
    np.testing.assert_allclose(plant.true_state()[0], START, rtol=0, atol=1e-9)
    np.testing.assert_allclose(plant.true_state()[1], np.zeros(3), rtol=0, atol=1e-12)
