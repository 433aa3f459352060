"""One documented tuning procedure for every registered controller (docs/tuning.md).

:mod:`.loops` the perturbation loops and margins, :mod:`.procedure` the bounds and gains, :mod:`.overlays`
the YAML it writes, :mod:`.cli` the command line. Re-exported: the names other modules import from here.
"""

from pantograph_control.tools.tuning.cli import main
from pantograph_control.tools.tuning.loops import coupled_loop, gain_margin, noise_force_rms, spectral_radius
from pantograph_control.tools.tuning.overlays import (DELAY_SCHEDULE_COMMAND, controller_section_yaml,
                                                      overlay_parameters, overlay_path)
from pantograph_control.tools.tuning.procedure import TuningOptions, tune

__all__ = ["TuningOptions", "tune", "coupled_loop", "spectral_radius", "gain_margin", "noise_force_rms",
           "controller_section_yaml", "overlay_parameters", "overlay_path", "DELAY_SCHEDULE_COMMAND", "main"]
