"""The Foxglove layout of the live view (``config/foxglove_layout.json``): the 3D scene, the tracking error, the
slider forces, the payload estimate, the loop's health, the parameters and the diagnostics log.

    python -m pantograph_control.tools.view_layout           # rewrite config/foxglove_layout.json
    python -m pantograph_control.tools.view_layout --check   # exit 1 if it is stale
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

#: The shipped layout (installed with the other config files).
LAYOUT_FILE = Path(__file__).resolve().parents[2] / "config" / "foxglove_layout.json"


def _plot(fl, title: str, topic: str, fields: list[tuple[str, str]]):
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{topic}.{name}", label=label, timestamp_method="customField",
                             timestamp_path=f"{topic}.timestamp") for name, label in fields]))


def _indicator(fl, title: str, path: str, rules: list[tuple[str, str, str, str]], fallback: tuple[str, str]):
    return fl.IndicatorPanel(title=title, config=fl.IndicatorConfig(
        path=path, style="background",
        rules=[fl.IndicatorRule(operator=op, raw_value=value, color=color, label=label)
               for op, value, color, label in rules],
        fallback_color=fallback[0], fallback_label=fallback[1]))


def _split(fl, direction: str, *items):
    """A split container of ``items``: panels, or ``(proportion, panel)``."""
    return fl.SplitContainer(direction=direction, items=[
        fl.SplitItem(proportion=p, content=c) for p, c in (i if isinstance(i, tuple) else (1, i) for i in items)])


def build_layout(namespace: str = "/pantograph"):
    """The layout (a ``foxglove.layouts.Layout``) for the view of the nodes in ``namespace``."""
    import foxglove.layouts as fl

    ns = "/" + namespace.strip("/")
    health = f"{ns}/loop_health"
    scene = fl.ThreeDeePanel(title="mechanism", config=fl.ThreeDeeConfig(
        follow_tf="world", topics={f"{ns}/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    error = _plot(fl, "tracking error [mm]", f"{ns}/tracking_error",
                  [("x_mm", "x"), ("y_mm", "y"), ("z_mm", "z"), ("norm_mm", "|e|")])
    force = _plot(fl, "slider forces [N]", f"{ns}/slider_force", [("x_N", "x"), ("y_N", "y"), ("z_N", "z")])
    payload = _plot(fl, "payload [kg]", f"{ns}/payload_estimate",
                    [("estimate_kg", "estimate"), ("model_kg", "in the model")])
    latency = _plot(fl, "loop latency [ms]", health, [("latency_p50_ms", "p50"), ("latency_max_ms", "max")])
    indicators = _split(
        fl, "row",
        _indicator(fl, "brake", f"{health}.braking", [("=", "1", "#d62728", "BRAKED")], ("#2ca02c", "released")),
        _indicator(fl, "unanswered states", f"{health}.unanswered_states",
                   [("<=", "0", "#2ca02c", "none"), ("<", "100", "#ff7f0e", "some")], ("#d62728", "many")),
        _indicator(fl, "loop", f"{health}.degraded", [("=", "1", "#ff7f0e", "degraded")], ("#2ca02c", "ok")))
    side = _split(fl, "column", (1, indicators), (4, fl.ParametersPanel(title="parameters")),
                  (2, fl.LogPanel(title="diagnostics", config=fl.LogConfig(topic_to_render=f"{ns}/log"))))
    plots = _split(fl, "column", error, force, payload, latency)
    return fl.Layout(content=_split(fl, "row", (3, _split(fl, "column", (3, scene), (2, plots))), (2, side)))


def layout_json(namespace: str = "/pantograph") -> str:
    """The layout as the file holds it (indented JSON, one trailing newline)."""
    return json.dumps(json.loads(build_layout(namespace).to_json()), indent=2) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=LAYOUT_FILE, help="the layout file (default: %(default)s)")
    parser.add_argument("--namespace", default="/pantograph", help="namespace of the nodes (default: %(default)s)")
    parser.add_argument("--check", action="store_true", help="exit 1 if the file is not current")
    args = parser.parse_args(argv)
    from pantograph_control.tools.gen_docs import write_generated

    return write_generated(args.out, layout_json(args.namespace), args.check, __spec__.name)


if __name__ == "__main__":
    sys.exit(main())
