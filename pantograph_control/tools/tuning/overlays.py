"""The YAML the tuning procedure writes (the ``controller:`` section, the overlays, the gain schedule): a comment
header (what it is for, the command that regenerates it) and one :func:`dump_yaml`."""

from __future__ import annotations

import json
import textwrap
from typing import Sequence

import yaml

from pantograph_control.core.parameter_file import flatten_parameters, read_parameter_file
from pantograph_control.tools.realtime_overlays import OVERLAYS, overlay_path
from pantograph_control.tools.tuning.procedure import TuningReport


#: How the tuning is run, and the commands that write config/noise_free.yaml and config/delay_schedule.yaml.
TUNING_COMMAND = "python -m pantograph_control.tools.tuning"
NOISE_FREE_COMMAND = f"{TUNING_COMMAND} --noise-free --write-noise-free-overlay config/noise_free.yaml"
DELAY_SCHEDULE_COMMAND = f"{TUNING_COMMAND} --write-delay-schedule config/delay_schedule.yaml"


class _Dumper(yaml.SafeDumper):
    """Block mappings, flow lists of scalars, block sequences indented under their key."""

    def increase_indent(self, flow=False, indentless=False):
        return super().increase_indent(flow, False)


_Dumper.add_representer(list, lambda dumper, data: dumper.represent_sequence(
    "tag:yaml.org,2002:seq", data, flow_style=not any(isinstance(x, (dict, list)) for x in data)))


def dump_yaml(data) -> str:
    """``data`` as YAML: floats at full precision (``repr``), so the file reproduces the gains bit for bit."""
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=1 << 16)


def _comment(*paragraphs: str) -> list[str]:
    """Comment lines: each paragraph wrapped to 104 columns."""
    return [line for text in paragraphs
            for line in textwrap.wrap(text, 104, initial_indent="# ", subsequent_indent="# ")]


def controller_gains(report: TuningReport) -> dict:
    """``{controller: {gain: value}}`` of ``report`` (without the active ``type``: that stays the user's)."""
    return {name: gains.to_mapping() for name, gains in report.settings.sections.items()}


def controller_section_yaml(report: TuningReport, indent: int = 4) -> str:
    """The ``controller:`` section of config/pantograph.yaml for ``report``, indented by ``indent``."""
    cs = report.settings
    quoted = [f'"{name}"' for name in cs.sections]
    names = " or ".join(filter(None, (", ".join(quoted[:-1]), quoted[-1])))
    pad = " " * indent
    return (f'{pad}controller:\n{pad}  type: "{cs.type}"            # active controller: {names}\n'
            + textwrap.indent(dump_yaml(controller_gains(report)), pad + "  ").rstrip("\n"))


def _ros_parameters(parameters: dict) -> str:
    """A ROS parameter file of ``parameters`` for every node."""
    return dump_yaml({"/**": {"ros__parameters": parameters}})


def realtime_overlay_yaml(report: TuningReport, source: str, layout: str = "processes",
                          control_hz: float | None = None) -> str:
    """The whole real-time overlay of ``layout`` (:data:`OVERLAYS`) for ``report`` tuned at ``control_hz`` (None:
    1 kHz, not written) with the loop delay ``d`` of ``source`` (the command that reproduces it)."""
    _, delay, module = OVERLAYS[layout]
    path = overlay_path(layout, control_hz)
    d = report.options.loop_delay_periods
    write = f" --layout {layout} --write-overlay {path}"
    rates = {} if control_hz is None else {"control_hz": float(control_hz)}
    parameters = {
        "rates": {**rates, "physics_hz": 1000.0},
        "plant": {"solver_residual_threshold": 1.0e-7},
        "realtime": {"trigger": "state", "design_delay_periods": d},
        "monitor_decimation": 10,
        **({"clock_spin_s": 0.00015} if layout == "composed" else {}),
        "controller": controller_gains(report),
    }
    rate = "the control rate is lowered for a machine that cannot hold 1 kHz (pantograph_launch --check); " \
        if control_hz is not None else ""
    return "\n".join([
        *_comment(f"Real-time overlay for {delay}. It holds the gains of the tuning procedure for that loop "
                  "delay, and the controller's real-time options. Use after config/pantograph.yaml (a second "
                  "--params-file; later files win), e.g."),
        f"#   python -m {module} --ros-args --params-file config/pantograph.yaml \\",
        f"#       --params-file {path}",
        "# Generated, do not edit by hand (docs/tuning.md, \"Real time: a loop with delay\"), by",
        "#   " + (source.replace("  #", write + "  #", 1) if "  #" in source else source + write),
        "# The lockstep gains (loop delay 1) and the active controller type stay in config/pantograph.yaml.",
        *_comment(f"Real time: {rate}physics at 1 kHz, the cheapest converged rate; the solver stops at a "
                  "residual of 1e-7 (1e-9 in lockstep and the study; docs/real_plant.md); each joint state is "
                  f"answered at its arrival; design_delay_periods: the loop delay d = {d} these gains were "
                  f"designed for [periods]; the monitor topics at {(control_hz or 1000.0) / 10:g} Hz"
                  + ("; clock_spin_s: the plant clock's hybrid sleep (one process, a core to spare)."
                     if layout == "composed" else ".")),
        _ros_parameters(parameters),
    ])


def noise_free_overlay_yaml(report: TuningReport) -> str:
    """The whole of ``config/noise_free.yaml``: the gains of the noise-free design (``position_noise=False``)."""
    if report.options.position_noise:
        raise ValueError("noise_free_overlay_yaml needs the noise-free design: "
                         "tune(..., TuningOptions(position_noise=False))")
    b = report.bounds_rad_s
    return "\n".join([
        *_comment("Noise-free overlay: the gains of the tuning procedure for exact positions and the plant's "
                  "velocity (the paper's Table 3 cases; the study's noise-free rows). Use after "
                  "config/pantograph.yaml (a second --params-file; later files win). With position noise these "
                  "gains saturate the actuators: the noisy design (bound (d) through the disturbance observer) "
                  "stays in config/pantograph.yaml.",
                  f"Bounds: (b) sampling p <= {b['sampling']:.1f} rad/s (active), (c) force and (d) noise void up "
                  f"to {report.options.p_max_rad_s:g} rad/s; p = {report.sliding_pole_rad_s:g}, "
                  f"w = {report.error_pole_rad_s:g} rad/s. Generated, do not edit by hand (docs/tuning.md), by"),
        "#   " + NOISE_FREE_COMMAND,
        _ros_parameters({"controller": controller_gains(report)}),
    ])


def delay_schedule_yaml(reports: Sequence[TuningReport], control_hz: float) -> str:
    """The whole of ``config/delay_schedule.yaml`` (read by ``core.gain_schedule.load_delay_schedule``)."""
    schedule = [{"loop_delay_periods": r.options.loop_delay_periods,
                 "poles_rad_s": [float(r.sliding_pole_rad_s), float(r.error_pole_rad_s)],
                 "active_bound": r.active, "controller": controller_gains(r)} for r in reports]
    return "\n".join([
        *_comment("Gain schedule over the loop delay: for each d, the gains of the tuning procedure designed for "
                  "a loop delay of d control periods (docs/tuning.md, \"Real time: a loop with delay\"), default "
                  "options (the design of config/pantograph.yaml at d = 1), poles (p, w) of (s + p)(s + w)^2 "
                  "[rad/s] and the bound that set them. In real time the controller node switches bumplessly to "
                  "the entry of the delay it measures (realtime.gain_schedule, docs/reliability.md, "
                  "\"Overload\"); control_hz: the rate the delays count periods of. Not a ROS parameter file. "
                  "Generated, do not edit by hand, by"),
        "#   " + DELAY_SCHEDULE_COMMAND,
        dump_yaml({"control_hz": float(control_hz), "schedule": schedule}),
    ])


def overlay_parameters(path) -> dict:
    """The parameters of a ROS parameter overlay (e.g. ``config/realtime.yaml``) as flat ``-p`` overrides:
    ``{dotted name: value}``, floats at full precision, lists written ``[a, b, c]`` (``-p`` values are YAML)."""
    return {name: json.dumps(value) if isinstance(value, (float, list, tuple)) else value
            for name, value in flatten_parameters(read_parameter_file(path)).items()}
