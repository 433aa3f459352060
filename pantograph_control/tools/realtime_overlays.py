"""The shipped real-time overlays, by layout: which file holds a layout's gains for the loop delay it measured
(docs/tuning.md). Apart from the tuning package, so that the launcher and the launch file name them cheaply."""

from __future__ import annotations

__all__ = ["OVERLAYS", "overlay_path"]

#: Real-time overlays by layout: ``--layout`` -> (the file, what it says of the loop's delay, a module it is for).
OVERLAYS = {
    "processes": ("config/realtime.yaml",
                  "three processes: a command acts from the first plant tick after it arrived over DDS",
                  "pantograph_control.nodes.controller_node"),
    "composed": ("config/realtime_composed.yaml",
                 "pantograph_composed: the loop closed in the process, each period integrated after the "
                 "controller answered its state (one period, as lockstep)", "pantograph_control.nodes.composed"),
}


def overlay_path(layout: str, control_hz: float | None = None) -> str:
    """The shipped overlay of ``layout`` at ``control_hz`` (None or 1000 Hz: :data:`OVERLAYS`; else ``_<rate>hz``)."""
    path = OVERLAYS[layout][0]
    if control_hz is None or control_hz == 1000.0:
        return path
    return path.replace(".yaml", f"_{control_hz:g}hz.yaml")
