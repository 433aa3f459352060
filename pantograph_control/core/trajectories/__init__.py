"""Reference trajectories of the paper's simulation study (section 7, docs/trajectories.md): each module registers
its class in :data:`TRAJECTORIES` (``quintic``, eq. 46-47; ``sine_2``, ``sine_6``, ``sine_20``: three sinusoids
under a ramp envelope; ``pick_and_place``: the 25 x 305 mm cycle).
"""

from __future__ import annotations

from pantograph_control.core.schema import require_positive
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.trajectories.base import (
    WORKSPACE_CHECK_STEP_S,
    BackAndForthTrajectory,
    Setpoint,
    Trajectory,
    quintic_blend,
)
from pantograph_control.core.registry import import_submodules
from pantograph_control.core.trajectories.registry import (TRAJECTORIES, TrajectoryEntry, TrajectorySettings,
                                                           register_trajectory)

# The built-in trajectories register in the order of the YAML sections; any other module of this
# package (a new trajectory) registers when it is imported just after.
from pantograph_control.core.trajectories.quintic import QuinticSettings, QuinticTrajectory  # noqa: E402  (isort: skip)
from pantograph_control.core.trajectories.multisine import (  # noqa: E402  (isort: skip)
    MultiSineSettings, MultiSineTrajectory)
from pantograph_control.core.trajectories.pick_and_place import (  # noqa: E402  (isort: skip)
    PickAndPlaceSettings, PickAndPlaceTrajectory)

import_submodules(__name__, __path__)

__all__ = ["Setpoint", "QuinticSettings", "MultiSineSettings", "PickAndPlaceSettings",
           "TrajectorySettings", "Trajectory", "BackAndForthTrajectory", "QuinticTrajectory", "MultiSineTrajectory",
           "PickAndPlaceTrajectory", "TRAJECTORIES", "TrajectoryEntry", "WORKSPACE_CHECK_STEP_S", "make_trajectory",
           "quintic_blend", "register_trajectory"]


def make_trajectory(name: str, trajectory_settings: TrajectorySettings, kinematics: PantographKinematics,
                    start_time_s: float | None = None) -> Trajectory:
    """Registered trajectory ``name`` from its ``trajectories.<name>`` settings (``start_time_s`` [s] overrides
    theirs); ConfigError for an unknown name, WorkspaceError if the motion leaves the workspace."""
    entry = TRAJECTORIES.entry(name)
    start = (trajectory_settings.start_time_s if start_time_s is None
             else require_positive("start_time_s", start_time_s, allow_zero=True))
    return entry.trajectory_class(trajectory_settings.sections[name], kinematics, start, name)
