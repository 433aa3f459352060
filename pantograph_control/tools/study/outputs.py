"""The study's outputs: ``results.json``, ``results.md`` (beside the paper's Table 3) and the plots."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from pantograph_control.core.settings import ActuatorLimits
from pantograph_control.tools.report import RunSeries
from pantograph_control.tools.study.plan import (
    NOISE_FREE_GAINS,
    PAPER_CONTROLLER,
    PAYLOADS_KG,
    START_DESCRIPTION,
    TABLE3_TRAJECTORIES,
    TRANSIENT_S,
    load_paper_table,
    paper_order,
)
from pantograph_control.tools.study.schema import SCHEMA_VERSION, RunRecord, json_safe, validate_results

__all__ = ["write_outputs", "mm"]

#: Bar colours of the controllers, in :func:`paper_order`.
_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown")


def mm(value) -> str:
    """``value`` [m] in mm for a table cell, ``-`` if missing."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{1e3 * value:.3f}"


def table3_markdown(records: Sequence[RunRecord]) -> str:
    """Our max end-effector error beside the paper's Table 3 [mm], noiseless runs; then a column per
    controller run with the online payload estimate (``-pe``), if any."""
    table3 = [r for r in records if not r.noise and r.payload_change is None]
    by_key = {(r.trajectory, r.payload_kg, r.controller): r for r in table3 if not r.payload_estimation}
    estimating = {(r.trajectory, r.payload_kg, r.controller): r for r in table3 if r.payload_estimation}
    table = load_paper_table()
    controllers = paper_order(table)
    pe_columns = [c for c in controllers if any(k[2] == c for k in estimating)]
    lines = [
        "| trajectory | payload | " + " | ".join(f"{c.upper()} paper | {c.upper()} ours" for c in controllers)
        + "".join(f" | {c.upper()} ours + payload est." for c in pe_columns) + " |",
        "|---|---|" + "---|---|" * len(controllers) + "---|" * len(pe_columns),
    ]
    trajectories = [t for t in TABLE3_TRAJECTORIES + ("pick_and_place",)
                    if any(k[0] == t for k in by_key)]
    for trajectory in trajectories:
        for payload in PAYLOADS_KG:
            if not any((trajectory, payload, c) in by_key for c in controllers):
                continue
            cells = []
            for controller in controllers:
                paper = table.get(trajectory, {}).get(payload, {}).get(controller)
                cells += [mm(paper), _error_cell(by_key.get((trajectory, payload, controller)))]
            cells += [_error_cell(estimating.get((trajectory, payload, c))) for c in pe_columns]
            lines.append(f"| {trajectory} | {payload:g} kg | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _error_cell(record: RunRecord | None) -> str:
    """A run's max end-effector error [mm] for a table cell, its status if not ok; ``-`` if not run."""
    if record is None:
        return "-"
    mark = "" if record.status == "ok" else f" ({record.status})"
    return mm(record.max_ee_error_m) + mark


def noise_statistics(records: Sequence[RunRecord]) -> list[dict]:
    """The noisy cells as statistics over their seeds, each ``-pe`` cell paired with its plain cell.

    One dict per noisy cell: ``cell_id``, ``seeds``, ``max_ee_error_m`` (per seed), ``median_m``,
    ``p90_m``, ``max_m``; a ``-pe`` cell adds ``ratio`` (per seed, over the plain controller on the
    same seed; NaN without one), ``ratio_median``, ``ratio_max``. A run that is not ``ok`` counts
    as an infinite error (never hidden by a statistic).
    """
    cells: dict[str, dict[int, float]] = {}
    for r in records:
        if r.noise and r.payload_change is None:
            error = r.max_ee_error_m if r.status == "ok" and _finite(r.max_ee_error_m) else math.inf
            cells.setdefault(r.cell_id or r.run_id, {})[r.noise_seed] = error
    rows = []
    for cell, by_seed in cells.items():
        seeds = sorted(by_seed, key=lambda s: -1 if s is None else s)
        errors = np.array([by_seed[s] for s in seeds])
        row = {"cell_id": cell, "seeds": seeds, "max_ee_error_m": errors.tolist(),
               "median_m": float(np.median(errors)), "p90_m": float(np.percentile(errors, 90)),
               "max_m": float(errors.max())}
        plain = cells.get(cell.removesuffix("-pe")) if cell.endswith("-pe") else None
        if plain is not None:
            ratio = np.array([by_seed[s] / plain[s] if s in plain else math.nan for s in seeds])
            row.update(ratio=ratio.tolist(), ratio_median=float(np.median(ratio)), ratio_max=float(np.max(ratio)))
        rows.append(row)
    return rows


def runs_markdown(records: Sequence[RunRecord]) -> str:
    """Every run: errors, split, forces, chatter."""
    lines = [
        "| run | gains | status | max \\|e\\| [mm] | max per axis x/y/z [mm] | RMS [mm] | transient max [mm] "
        "| steady max [mm] | steady RMS [mm] | peak f x/y/z [N] | RMS df/dt x/y/z [kN/s] | saturated [%] | wall [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in records:
        rate = r.chatter["force_rate_rms_N_s"]
        sat = r.chatter["saturation_share"]
        lines.append(
            f"| {r.run_id} | {_gains_label(r)} | {r.status} | {mm(r.max_ee_error_m)} "
            f"| {' / '.join(mm(v) for v in r.max_ee_error_axis_m)} | {mm(r.rms_ee_error_m)} "
            f"| {mm(r.transient['max_ee_error_m'])} | {mm(r.steady['max_ee_error_m'])} "
            f"| {mm(r.steady['rms_ee_error_m'])} "
            f"| {_forces(r.peak_force_N)} "
            f"| {' / '.join('-' if not _finite(v) else f'{v / 1e3:.1f}' for v in rate)} "
            f"| {'-' if not _finite(sat) else f'{100 * sat:.1f}'} "
            f"| {'-' if not _finite(r.wall_time_s) else f'{r.wall_time_s:.1f}'} |"
        )
    return "\n".join(lines) + "\n"


def _gains_label(record: RunRecord) -> str:
    """Which design's gains a run used: ``noise-free`` (the overlay) or ``noisy`` (the parameter file's)."""
    if not record.gains_file:
        return "-"
    return "noise-free" if NOISE_FREE_GAINS in record.gains_file else "noisy"


def _finite(value) -> bool:
    return value is not None and isinstance(value, (int, float)) and math.isfinite(value)


def _forces(values) -> str:
    """Peak forces x / y / z [N] for a table cell."""
    return ' / '.join('-' if not _finite(v) else f'{v:.0f}' for v in values)


def _series_of(record: RunRecord, out_dir: Path, force_limit_N) -> RunSeries | None:
    path = out_dir / "series" / f"{record.run_id}.npz"
    if not path.is_file():
        return None
    data = np.load(path)
    t = data["t_s"]
    keep = t >= 0
    des, act = data["ee_desired_m"][keep], data["ee_actual_m"][keep]
    label = record.controller if not record.noise else f"{record.controller} ({record.velocity_source})"
    return RunSeries(label=label + (" + payload est." if record.payload_estimation else ""),
                     t_s=t[keep], ee_desired_m=des, ee_actual_m=act, ee_error_m=des - act,
                     force_t_s=t[keep], force_N=data["force_N"][keep], force_limit_N=tuple(force_limit_N))


def _drawn(record: RunRecord) -> bool:
    """Whether the per-case figures draw ``record``: every noise-free run, a noisy cell's first seed only."""
    return record.noise_seed in (None, 0)


def plot_table3(records: Sequence[RunRecord], path: Path) -> None:
    """Grouped bars of max end-effector error, ours (solid) vs the paper (hatched), log scale (plain runs)."""
    from pantograph_control.tools.report.plots import _pyplot

    plt = _pyplot()
    table = load_paper_table()
    records = [r for r in records if r.payload_change is None]
    groups = [(t, p) for t in TABLE3_TRAJECTORIES + ("pick_and_place",) for p in PAYLOADS_KG
              if any(r.trajectory == t and r.payload_kg == p and not r.noise for r in records)]
    if not groups:
        return
    fig, ax = plt.subplots(figsize=(max(8, 1.3 * len(groups)), 4.5))
    width = 0.13
    controllers = paper_order(table)
    for j, controller in enumerate(controllers):
        color = _COLORS[j % len(_COLORS)]
        ours, paper = [], []
        for trajectory, payload in groups:
            match = [r for r in records if (r.trajectory, r.payload_kg, r.controller) == (trajectory, payload, controller)
                     and not r.noise and not r.payload_estimation]
            ours.append(match[0].max_ee_error_m if match and _finite(match[0].max_ee_error_m) else np.nan)
            paper.append(table.get(trajectory, {}).get(payload, {}).get(controller, np.nan))
        x = np.arange(len(groups)) + (j - (len(controllers) - 1) / 2) * 2 * width
        ax.bar(x - width / 2, np.array(ours) * 1e3, width, color=color, label=f"{controller} ours")
        ax.bar(x + width / 2, np.array(paper, dtype=float) * 1e3, width, color="white",
               edgecolor=color, hatch="///", label=f"{controller} paper")
    ax.set_xticks(np.arange(len(groups)))
    ax.set_xticklabels([f"{t}\n{p:g} kg" for t, p in groups], fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("max |E_des - E| [mm]")
    ax.set_title("Maximum end-effector tracking error: this reproduction vs the paper's Table 3")
    ax.grid(True, axis="y", alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_payload_estimates(records: Sequence[RunRecord], out_dir: Path, path: Path) -> bool:
    """The payload estimate over time of the FFOPID ``-pe`` runs (left: constant payloads, right: the
    run-time change), the true payload dotted, from ``out_dir/series``; False if none."""
    from pantograph_control.tools.report.plots import _pyplot

    chosen = [r for r in records if r.payload_estimation and r.controller == PAPER_CONTROLLER and _drawn(r)
              and (r.trajectory in ("pick_and_place", "sine_20") or r.payload_change is not None)
              and (out_dir / "series" / f"{r.run_id}.npz").is_file()]
    series = [(r, np.load(out_dir / "series" / f"{r.run_id}.npz")) for r in chosen]
    series = [(r, d) for r, d in series if "payload_estimate_kg" in d]
    if not series:
        return False
    plt = _pyplot()
    changing = any(r.payload_change is not None for r, _ in series)
    fig, axes = plt.subplots(1, 2 if changing else 1, figsize=(13 if changing else 8, 4.5), squeeze=False)
    for record, data in series:
        ax = axes[0, -1] if record.payload_change is not None else axes[0, 0]
        keep = data["t_s"] >= 0
        t = data["t_s"][keep]
        line, = ax.plot(t, data["payload_estimate_kg"][keep], label=record.run_id, lw=1)
        change = record.payload_change or {"at_s": 0.0, "before_kg": record.payload_kg}
        truth = np.where(t < change["at_s"], change["before_kg"], record.payload_kg)
        ax.plot(t, truth, color=line.get_color(), ls=":", lw=0.8)
    titles = ["constant payload", "run-time payload change"]
    for ax, title in zip(axes[0], titles):
        ax.set_xlabel("t [s]")
        ax.set_ylabel("payload estimate [kg] (dotted: true)")
        ax.set_title(f"Online payload estimate ({PAPER_CONTROLLER.upper()}, -pe): {title}", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def write_outputs(records: Sequence[RunRecord], out_dir, *, force_limit_N=None, plots: bool = True,
                  meta: dict | None = None) -> dict[str, Path]:
    """Write ``results.json`` (validated), ``results.md`` and the plots; return their paths.

    ``force_limit_N`` [N] is drawn on the force plots (default: ``actuators``' defaults).
    """
    from pantograph_control.tools.report import plot_runs

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    document = {"schema_version": SCHEMA_VERSION, "meta": json_safe(meta or {}),
                "runs": [r.as_dict() for r in records]}
    validate_results(document)
    paths = {"results_json": out / "results.json", "results_md": out / "results.md"}
    paths["results_json"].write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")

    figures: list[str] = []
    if plots:
        limits = ActuatorLimits().force_limit_N if force_limit_N is None else force_limit_N
        groups: dict[str, list[RunRecord]] = {}
        drawn = [r for r in records if _drawn(r)]
        for r in drawn:
            # A -pe run is drawn with its plain counterpart: same figures, one more line each.
            groups.setdefault((r.cell_id or r.run_id).split("-", 1)[1].removesuffix("-pe"), []).append(r)
        if any(r.noise for r in drawn):  # the noise pair side by side, per controller
            groups["sine_20-noise-compare"] = [r for r in drawn if r.noise and not r.payload_estimation]
        for group, members in groups.items():
            runs = [s for s in (_series_of(r, out, limits) for r in members) if s is not None]
            if runs:
                plot_runs(runs, out / "plots" / group, title=group)
                figures.append(group)
        plot_table3(records, out / "table3.png")
        paths["table3_png"] = out / "table3.png"
        if plot_payload_estimates(records, out, out / "payload_estimate.png"):
            paths["payload_estimate_png"] = out / "payload_estimate.png"

    md = ["# Pantograph study: reproduction of the paper's section 7", ""]
    if meta:
        md += [f"- {k}: {v}" for k, v in meta.items()] + [""]
    md += [
        "## Maximum end-effector error [mm], beside the paper's Table 3", "",
        "max over the run of |E_des - E| (Euclidean norm). Paper numbers from "
        "`pantograph_control/data/paper_table3.yaml`; the pick-and-place paper number is FFOPID at 4 kg.", "",
        table3_markdown(records),
        "![table3](table3.png)" if plots else "", "",
        "![payload estimate](payload_estimate.png)" if "payload_estimate_png" in paths else "", "",
        *_noise_section(records),
        *_payload_change_markdown(records),
        *_commanded_section(records),
        "## Gains used", "",
        "Every controller tuned by the same procedure (`python -m pantograph_control.tools.tuning`, docs/tuning.md), "
        "the same gains for all three in each row. The procedure gives two designs, and each row says which it "
        "used (column *gains* below): **noise-free** (exact positions, the plant's velocity: the noise force is "
        "zero, so the sampling bound (b) sets p; `config/noise_free.yaml`, used after the parameter file) for "
        "the paper's Table 3 cases, pick-and-place and the payload change; **noisy** (position noise through "
        "the disturbance observer: the noise bound (d) sets p; the parameter file's gains) for the noise case. "
        "Errors scale steeply with the gains (faster than the inverse square of the pole scale), so compare "
        "controllers only at the same gains.", "",
        gains_markdown(records), "",
        "## Every run", "",
        f"Transient: the first {TRANSIENT_S:g} s; steady: the rest. Chatter: RMS of df/dt per axis and "
        "the share of samples with any axis at its force limit. Each run starts: " + START_DESCRIPTION + ".", "",
        runs_markdown(records),
    ]
    failed = [r for r in records if r.status != "ok"]
    if failed:
        md += ["## Failed runs", ""] + [f"- {r.run_id}: {r.status}: {r.message}" for r in failed] + [""]
    if figures:
        md += ["## Figures (per case: ee_path.png, joint_error.png, forces.png)", ""]
        md += [f"- [{g}](plots/{g}/joint_error.png), [forces](plots/{g}/forces.png), "
               f"[path](plots/{g}/ee_path.png)" for g in figures]
    paths["results_md"].write_text("\n".join(md) + "\n", encoding="utf-8")
    return paths


def _noise_section(records: Sequence[RunRecord]) -> list[str]:
    """The noise case over its seeds, as lines of results.md; none without noisy runs."""
    if not any(r.noise for r in records):
        return []
    lines = ["## The noise case over noise seeds", "",
             "Each noisy cell runs once per `plant.noise_seed` (`--seeds N`): the statistics of its runs' max "
             "end-effector error over the seeds. The "
             "ratio pairs each `-pe` run with the plain controller on the same seed (same noise). The per-case "
             "figures draw the first seed.", "",
             "| cell | seeds | median [mm] | p90 [mm] | max [mm] | -pe / plain, same seed: median | max |",
             "|---|---|---|---|---|---|---|"]
    for row in noise_statistics(records):
        ratio = (f"{row['ratio_median']:.3f} | {row['ratio_max']:.3f}" if "ratio" in row else "- | -")
        lines.append(f"| {row['cell_id']} | {len(row['seeds'])} | {mm(row['median_m'])} | {mm(row['p90_m'])} "
                     f"| {mm(row['max_m'])} | {ratio} |")
    return lines + ["", ""]


def _payload_change_markdown(records: Sequence[RunRecord]) -> list[str]:
    """The run-time payload change runs (plain and ``-pe``), as lines of results.md; none if not run."""
    changed = [r for r in records if r.payload_change is not None]
    if not changed:
        return []
    first = changed[0]
    lines = ["## Run-time payload change", "",
             f"{first.trajectory}, the plant's payload {first.payload_change['before_kg']:g} -> {first.payload_kg:g} kg "
             f"at t = {first.payload_change['at_s']:g} s, unknown to the controller's model; with `-pe` the online "
             "estimate follows it (right of payload_estimate.png; per-run plots under Figures).", "",
             "| run | gains | status | max \\|e\\| [mm] | steady max [mm] | peak f x/y/z [N] |", "|---|---|---|---|---|---|"]
    for r in changed:
        lines.append(f"| {r.run_id} | {_gains_label(r)} | {r.status} | {mm(r.max_ee_error_m)} | "
                     f"{mm(r.steady['max_ee_error_m'])} | "
                     f"{_forces(r.peak_force_N)} |")
    return lines + [""]


def commanded_markdown(records: Sequence[RunRecord]) -> str:
    """The commanded motions' max and RMS end-effector error [mm]: a row per command, a column per controller."""
    commanded = [r for r in records if r.command is not None]
    by_key = {(r.command, r.controller): r for r in commanded}
    controllers = [c for c in paper_order(load_paper_table()) if any(k[1] == c for k in by_key)]
    lines = ["| command | motion + tail [s] | gains | " + " | ".join(f"{c.upper()} max / RMS [mm]" for c in controllers)
             + " |", "|---|---|---|" + "---|" * len(controllers)]
    for command in dict.fromkeys(r.command for r in commanded):
        first = next(r for r in commanded if r.command == command)
        cells = []
        for controller in controllers:
            record = by_key.get((command, controller))
            cells.append("-" if record is None else f"{_fine_mm(record.max_ee_error_m)} / "
                         f"{_fine_mm(record.rms_ee_error_m)}" + ("" if record.status == "ok" else f" ({record.status})"))
        duration = f"{first.duration_s:.3f}" if _finite(first.duration_s) else "-"
        lines.append(f"| {command} | {duration} | {_gains_label(first)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _fine_mm(value) -> str:
    """``value`` [m] in mm to 4 significant digits (the commanded motions' errors are hundredths of a mm)."""
    return f"{1e3 * value:.4g}" if _finite(value) else "-"


def _commanded_section(records: Sequence[RunRecord]) -> list[str]:
    """The commanded motions, as lines of results.md; none if not run."""
    if not any(r.command is not None for r in records):
        return []
    from pantograph_control.tools.study.commanded import GOAL_OFFSET_M, TAIL_S, WAYPOINT_TIMES_S

    return ["## Commanded motions", "",
            "The `commanded` trajectory with one command accepted at t = 0 by the trajectory node's core "
            "(`MotionCommander`, default `motion.*` limits; `pantograph_control/tools/study/commanded.py`): "
            f"`waypoints`, 3 slider-space points, positions only, at {', '.join(f'{t:g}' for t in WAYPOINT_TIMES_S)} s; "
            f"`goal_0.1m`, an end-effector goal {list(GOAL_OFFSET_M)} m from the start (minimum jerk). "
            f"Error over the motion plus {TAIL_S:g} s, in lockstep in process (the nodes runner does not send "
            "commands), with the parameter file's gains (what a client commanding the nodes gets). "
            "Goal: FFOPID max <= 0.05 mm on `goal_0.1m`.", "", commanded_markdown(records), ""]


def gains_markdown(records: Sequence[RunRecord]) -> str:
    """Markdown table of the gains each controller ran with (per axis x / y / z), per design (gains file)."""
    used: dict[tuple, dict] = {}
    for record in records:
        if record.gains:  # an error record ran nothing
            used.setdefault((_gains_label(record), record.gains_file, record.controller), record.gains)
    keys = sorted({key for gains in used.values() for key in gains}, key=lambda k: (k not in _GAIN_ORDER, _GAIN_ORDER.get(k, 0), k))
    lines = ["| gains | file(s) | controller | " + " | ".join(keys) + " |", "|---" * (len(keys) + 3) + "|"]
    for (label, source, controller), gains in sorted(used.items()):
        cells = []
        for key in keys:
            value = gains.get(key, "-")
            if isinstance(value, (list, tuple)):
                value = " / ".join(f"{v:.6g}" for v in value)
            elif isinstance(value, float):
                value = f"{value:.6g}"
            cells.append(str(value))
        lines.append(f"| {label} | {source or '-'} | {controller} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


_GAIN_ORDER = {"K": 0, "Kp": 1, "Ki": 2, "gamma": 3, "k1": 4, "k2": 5, "integral_limit_N": 6}
