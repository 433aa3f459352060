"""One documented tuning procedure for every registered controller (docs/tuning.md).

:mod:`.loops` the linear perturbation loops and their margins, :mod:`.procedure` the bounds and the
gains (:func:`tune`), :mod:`.overlays` the YAML it writes, :mod:`.cli` the command line.
"""

from pantograph_control.tools.tuning.cli import (
    DESIGN_LATENCY_STATISTIC,
    delay_periods_from_latency,
    main,
    measured_latency_s,
)
from pantograph_control.tools.tuning.loops import (
    HINT_MODES,
    coupled_loop,
    delay_margin_periods,
    gain_margin,
    mode_loop_matrix,
    noise_force_rms,
    spectral_radius,
)
from pantograph_control.tools.tuning.overlays import (
    DELAY_SCHEDULE_COMMAND,
    NOISE_FREE_COMMAND,
    OVERLAYS,
    controller_section_yaml,
    delay_schedule_yaml,
    noise_free_overlay_yaml,
    overlay_parameters,
    overlay_path,
    realtime_overlay_yaml,
)
from pantograph_control.tools.tuning.procedure import (
    TuningOptions,
    TuningReport,
    effective_masses,
    report_delay_margin,
    tune,
)

__all__ = [
    "HINT_MODES", "TuningOptions", "TuningReport", "mode_loop_matrix", "coupled_loop", "spectral_radius",
    "gain_margin", "noise_force_rms", "effective_masses", "tune", "controller_section_yaml", "overlay_parameters",
    "DESIGN_LATENCY_STATISTIC", "delay_periods_from_latency", "measured_latency_s", "delay_margin_periods",
    "report_delay_margin", "OVERLAYS", "overlay_path", "realtime_overlay_yaml", "NOISE_FREE_COMMAND",
    "noise_free_overlay_yaml", "DELAY_SCHEDULE_COMMAND", "delay_schedule_yaml", "main",
]
