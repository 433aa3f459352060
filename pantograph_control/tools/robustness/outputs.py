"""The study's results: robustness.json (``{"meta", "samples"}``, a record per sample and controller, nothing
about where or how fast it ran), robustness.md and the plots; a failed run counts as an infinite error."""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from pantograph_control.tools.study.outputs import mm as _mm

__all__ = ["write_json", "summarize", "markdown", "worst_samples", "write_plots", "PREFERRED"]

#: The controller whose paired win rate over the others is reported (the paper's claim).
PREFERRED = "ffopid"

#: Drawn scalar parameters plotted against the error (x label with unit).
PLOTTED_PARAMETERS = {
    "payload_kg": "payload [kg]",
    "mean_link_mass_scale": "mean link-mass factor [-]",
    "speed_scale": "speed scale [-]",
    "delay_periods": "loop delay [control periods]",
    "noise_variance_m2": "position-noise variance [m^2]",
    "trajectory": "trajectory",
}

#: Parameters drawn from a few values: one column per value.
CATEGORICAL = ("trajectory", "delay_periods", "noise_variance_m2")

UNDER_M = 1e-3


def write_json(path: Path, meta: Mapping, records: Sequence[Mapping]) -> None:
    """Write robustness.json (records in the given order; floats exact, as ``repr`` prints them)."""
    # One record per line: the file stays readable and diffs sample by sample.
    rows = ",\n".join("  " + json.dumps(dict(r), allow_nan=False) for r in records)
    text = ('{\n "meta": ' + json.dumps(dict(meta), indent=1, allow_nan=False).replace("\n", "\n ")
            + ',\n "samples": [\n' + rows + "\n ]\n}\n")
    tmp = Path(path).with_suffix(".json.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


def _error(record: Mapping) -> float:
    """A run's max error [m] for ranking: infinite for a run that did not complete."""
    value = record.get("max_ee_error_m")
    return float(value) if record["status"] == "ok" and value is not None else math.inf


def summarize(records: Sequence[Mapping], controllers: Sequence[str]) -> dict:
    """Per controller: runs, failures by status, p50/p95/max error [m], share under 1 mm; FFOPID's win rates."""
    errors = {c: {r["sample"]: _error(r) for r in records if r["controller"] == c} for c in controllers}
    summary: dict = {"controllers": {}, "win_rate": {}}
    for name in controllers:
        runs = [r for r in records if r["controller"] == name]
        ok = np.array([_error(r) for r in runs if r["status"] == "ok"])
        summary["controllers"][name] = {
            "runs": len(runs),
            "failures": dict(Counter(r["status"] for r in runs if r["status"] != "ok")),
            **{key: float(f(ok)) if ok.size else math.nan for key, f in (
                ("p50_m", lambda a: np.percentile(a, 50)), ("p95_m", lambda a: np.percentile(a, 95)),
                ("max_m", np.max))},
            "under_1mm": float(np.sum(ok < UNDER_M)) / len(runs) if runs else math.nan,
        }
    mine = errors.get(PREFERRED)
    for other in (c for c in controllers if mine is not None and c != PREFERRED):
        common = sorted(set(mine) & set(errors[other]))
        # A tie (both failed, or equal) counts half.
        wins = sum(1.0 if mine[k] < errors[other][k] else 0.5 if mine[k] == errors[other][k] else 0.0 for k in common)
        summary["win_rate"][other] = wins / len(common) if common else math.nan
    return summary


def worst_samples(records: Sequence[Mapping], count: int = 10) -> list[list[Mapping]]:
    """The ``count`` samples whose worst controller did worst (failures first); each as its records."""
    by_sample: dict[int, list] = {}
    for r in records:
        by_sample.setdefault(r["sample"], []).append(r)
    ranked = sorted(by_sample.items(), key=lambda item: (-max(_error(r) for r in item[1]), item[0]))
    return [runs for _, runs in ranked[:count]]


def markdown(meta: Mapping, records: Sequence[Mapping], directory=".", plots: bool = True) -> str:
    """The study as a Markdown report: the per-controller table, win rates, worst samples."""
    controllers = list(meta["controllers"])
    summary = summarize(records, controllers)
    samples = len({r["sample"] for r in records})
    lines = [
        "# Robustness study: Monte-Carlo over model error, payload, noise, delay and speed", "",
        f"- seed {meta['seed']}, {samples} samples x {len(controllers)} controllers (paired: every controller "
        "runs the same perturbed world)",
        f"- velocity seen by the controllers: {meta['velocity_source']}; share of each trajectory run: "
        f"{meta['duration_scale']:g}; package {meta['package_version']}",
        "- drawn per sample: " + "; ".join(f"{k} ~ {_describe(v)}" for k, v in meta["distributions"].items()),
        "", "## Maximum end-effector error per controller", "",
        "max over the run of |E_des - E| [mm]; percentiles over the runs that completed; a failed run is "
        "never under 1 mm.", "",
        "| controller | runs | p50 [mm] | p95 [mm] | max [mm] | under 1 mm | failures |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in controllers:
        s = summary["controllers"][name]
        failures = ", ".join(f"{k} {v}" for k, v in sorted(s["failures"].items())) or "none"
        under = "-" if not math.isfinite(s["under_1mm"]) else f"{100 * s['under_1mm']:.1f} %"
        lines.append(f"| {name} | {s['runs']} | {_mm(s['p50_m'])} | {_mm(s['p95_m'])} | {_mm(s['max_m'])} "
                     f"| {under} | {failures} |")
    if summary["win_rate"]:
        lines += ["", f"## Paired win rate of {PREFERRED.upper()}", "",
                  f"Share of samples in which {PREFERRED} has the smaller maximum error than the other controller "
                  "on the same world (ties, e.g. both failed, count half).", "",
                  "| against | win rate |", "|---|---|"]
        lines += [f"| {other} | {100 * rate:.1f} % |" for other, rate in summary["win_rate"].items()]
    lines += ["", "## Worst samples (rerun one with the command given)", "",
              "| sample | " + " | ".join(f"{c} [mm]" for c in controllers)
              + " | trajectory | speed | payload [kg] | noise [m^2] | delay | link-mass factors min/mean/max | rerun |",
              "|---|" + "---|" * len(controllers) + "---|---|---|---|---|---|---|"]
    # The command that reruns a sample's world (same seed, same config) into DIR/rerun-K.
    scale = "" if meta["duration_scale"] == 1.0 else f" --duration-scale {meta['duration_scale']!r}"
    for runs in worst_samples(records):
        r = runs[0]
        by_name = {x["controller"]: x for x in runs}
        cells = [_mm(by_name[c]["max_ee_error_m"]) if by_name.get(c, {}).get("status") == "ok"
                 else by_name.get(c, {}).get("status", "-") for c in controllers]
        factors = list(r["link_mass_scale"].values())
        lines.append(
            f"| {r['sample']} | " + " | ".join(cells) + f" | {r['trajectory']} | {r['speed_scale']:.3f} "
            f"| {r['payload_kg']:.3f} | {r['noise_variance_m2']:g} | {r['delay_periods']} "
            f"| {min(factors):.3f} / {np.mean(factors):.3f} / {max(factors):.3f} "
            f"| `pantograph_experiment robustness --seed {meta['seed']} --only {r['sample']} "
            f"--config {directory}/config.yaml --out {directory}/rerun-{r['sample']}{scale}` |")
    failed = [r for r in records if r["status"] != "ok"]
    if failed:
        lines += ["", "## Failed runs", ""]
        lines += [f"- sample {r['sample']} {r['controller']}: {r['status']}: {r['reason']}" for r in failed]
    if plots:
        lines += ["", "## Plots", "", "![error CDF](plots/error_cdf.png)", "",
                  "![error against the drawn parameters](plots/error_vs_parameters.png)"]
    return "\n".join(lines) + "\n"


def _describe(dist: Mapping) -> str:
    """A distribution's YAML form as a short formula (``U[0, 4]``, ``one of {...}``)."""
    if dist["distribution"] == "choice":
        return "one of {" + ", ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in dist["values"]) + "}"
    kind = "U" if dist["distribution"] == "uniform" else "integers"
    return f"{kind}[{dist['low']:g}, {dist['high']:g}]"


def _value(record: Mapping, name: str):
    if name == "mean_link_mass_scale":
        return float(np.mean(list(record["link_mass_scale"].values())))
    return record[name]


def write_plots(records: Sequence[Mapping], controllers: Sequence[str], out_dir: Path) -> list[Path]:
    """``error_cdf.png`` (per controller) and ``error_vs_parameters.png`` (one panel per drawn parameter)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    from pantograph_control.tools.report.plots import pyplot, save_figure

    plt = pyplot()

    def mm_ticks(axis) -> None:  # 0.1, 0.2, 0.5, 1, 2, 5 ... mm, plainly written
        axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        axis.set_minor_formatter(NullFormatter())

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    colors = {"nric": "tab:red", "ipid": "tab:blue", "ffopid": "tab:green"}
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name in controllers:
        errors = np.sort([_error(r) for r in records if r["controller"] == name])
        if errors.size == 0:
            continue
        share = np.arange(1, errors.size + 1) / errors.size
        finite = np.isfinite(errors)  # failures never reach the curve: it tops out below 1
        ax.step(1e3 * errors[finite], share[finite], where="post", label=name, color=colors.get(name))
    ax.axvline(1.0, color="gray", lw=0.8, ls="--")
    ax.set_xscale("log")
    mm_ticks(ax.xaxis)
    ax.set_xlabel("max |E_des - E| [mm]")
    ax.set_ylabel("share of samples [-]")
    ax.set_title("Error CDF over the perturbed worlds (failed runs never reach the curve)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    paths = [out_dir / "error_cdf.png", out_dir / "error_vs_parameters.png"]
    save_figure(fig, paths[0], 110)

    names = list(PLOTTED_PARAMETERS)
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5))
    for ax, name in zip(axes.flat, names):
        # A parameter of a few values is plotted per value, the controllers side by side.
        levels = sorted({_value(r, name) for r in records}) if name in CATEGORICAL else None
        for j, controller in enumerate(controllers):
            runs = [r for r in records if r["controller"] == controller and r["status"] == "ok"]
            x = [_value(r, name) for r in runs]
            if levels is not None:
                x = [levels.index(v) + 0.2 * (j - (len(controllers) - 1) / 2) for v in x]
            ax.scatter(x, [1e3 * _error(r) for r in runs], s=8, alpha=0.6, label=controller,
                       color=colors.get(controller))
        if levels is not None:
            ax.set_xticks(range(len(levels)))
            ax.set_xticklabels([f"{v:g}" if isinstance(v, (int, float)) else str(v) for v in levels], fontsize=8)
        ax.set_yscale("log")
        mm_ticks(ax.yaxis)
        ax.set_xlabel(PLOTTED_PARAMETERS[name])
        ax.set_ylabel("max |e| [mm]")
        ax.grid(True, which="both", alpha=0.3)
    axes.flat[0].legend(fontsize=8)
    fig.suptitle("Maximum end-effector error against each drawn parameter (completed runs)")
    save_figure(fig, paths[1], 110)
    return paths
