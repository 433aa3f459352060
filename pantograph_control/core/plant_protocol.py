"""The :class:`Plant` protocol: what a loop needs from a simulated robot.

``NominalSimulatedPlant`` and ``pantograph_sim.plant.Plant`` implement it; slider space [m], forces [N].
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Plant"]


@runtime_checkable
class Plant(Protocol):
    """A simulated robot stepped one control period at a time."""

    def reset(self, q, qd=None) -> None:
        """Put the plant at slider positions ``q`` [m] with velocities ``qd`` [m/s] (default rest)."""

    def step(self, force) -> None:
        """Advance one control period with the slider forces ``force`` [N] held constant."""

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """What the controller sees: slider positions [m] (noisy if so configured) and velocities [m/s]."""

    def true_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free slider positions [m] and velocities [m/s], for evaluation only."""

    def end_effector(self) -> np.ndarray:
        """True end-effector position ``E`` [m]."""
