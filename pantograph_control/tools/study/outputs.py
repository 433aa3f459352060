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
    NOISE_FREE_GAINS, PAPER_CONTROLLER, PAYLOADS_KG, START_DESCRIPTION, TABLE3_TRAJECTORIES, TRANSIENT_S,
    load_paper_table, paper_order
)
from pantograph_control.tools.study.schema import SCHEMA_VERSION, RunRecord, json_safe, validate_results

__all__ = ["write_outputs", "mm"]

#: Bar colours of the controllers, in :func:`paper_order`.
_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown")
#: The trajectories of the Table 3 part of the study, in table order.
_TABLE_TRAJECTORIES = TABLE3_TRAJECTORIES + ("pick_and_place",)
_GAIN_ORDER = {"K": 0, "Kp": 1, "Ki": 2, "gamma": 3, "k1": 4, "k2": 5, "integral_limit_N": 6}
_GAINS_TEXT = (
    "Every controller tuned by the same procedure (`python -m pantograph_control.tools.tuning`, docs/tuning.md), "
    "the same gains for all three in each row. The procedure gives two designs, and each row says which it "
    "used (column *gains* below): **noise-free** (exact positions, the plant's velocity: the noise force is "
    "zero, so the sampling bound (b) sets p; `config/noise_free.yaml`, used after the parameter file) for "
    "the paper's Table 3 cases, pick-and-place and the payload change; **noisy** (position noise through "
    "the disturbance observer: the noise bound (d) sets p; the parameter file's gains) for the noise case. "
    "Errors scale steeply with the gains (faster than the inverse square of the pole scale), so compare "
    "controllers only at the same gains.")


def _finite(value) -> bool:
    return value is not None and isinstance(value, (int, float)) and math.isfinite(value)


def _fmt(value, spec: str, scale: float = 1.0) -> str:
    """``value * scale`` formatted with ``spec`` for a table cell, ``-`` if missing or not finite."""
    return format(scale * value, spec) if _finite(value) else "-"


def mm(value) -> str:
    """``value`` [m] in mm for a table cell, ``-`` if missing."""
    return _fmt(value, ".3f", 1e3)


def _xyz(values, spec: str, scale: float = 1.0) -> str:
    """Three values x / y / z for a table cell."""
    return " / ".join(_fmt(v, spec, scale) for v in values)


def _status(record: RunRecord) -> str:
    return "" if record.status == "ok" else f" ({record.status})"


def _error_cell(record: RunRecord | None) -> str:
    """A run's max end-effector error [mm] for a table cell, its status if not ok; ``-`` if not run."""
    return "-" if record is None else mm(record.max_ee_error_m) + _status(record)


def _gains_label(record: RunRecord) -> str:
    """Which design's gains a run used: ``noise-free`` (the overlay) or ``noisy`` (the parameter file's)."""
    if not record.gains_file:
        return "-"
    return "noise-free" if NOISE_FREE_GAINS in record.gains_file else "noisy"


def _drawn(record: RunRecord) -> bool:
    """Whether the per-case figures draw ``record``: every noise-free run, a noisy cell's first seed only."""
    return record.noise_seed in (None, 0)


def _table(header: str, columns: int, rows: list[str]) -> str:
    return "\n".join([header, "|---" * columns + "|", *rows]) + "\n"


def table3_markdown(records: Sequence[RunRecord]) -> str:
    """Our max end-effector error beside the paper's Table 3 [mm], noiseless runs; then a column per
    controller run with the online payload estimate (``-pe``), if any."""
    table3 = [r for r in records if not r.noise and r.payload_change is None]
    by_key = {(r.trajectory, r.payload_kg, r.controller): r for r in table3 if not r.payload_estimation}
    estimating = {(r.trajectory, r.payload_kg, r.controller): r for r in table3 if r.payload_estimation}
    table = load_paper_table()
    controllers = paper_order(table)
    pe_columns = [c for c in controllers if any(k[2] == c for k in estimating)]
    rows = []
    for trajectory in [t for t in _TABLE_TRAJECTORIES if any(k[0] == t for k in by_key)]:
        for payload in PAYLOADS_KG:
            if not any((trajectory, payload, c) in by_key for c in controllers):
                continue
            cells = [cell for c in controllers for cell in (mm(table.get(trajectory, {}).get(payload, {}).get(c)),
                                                            _error_cell(by_key.get((trajectory, payload, c))))]
            cells += [_error_cell(estimating.get((trajectory, payload, c))) for c in pe_columns]
            rows.append(f"| {trajectory} | {payload:g} kg | " + " | ".join(cells) + " |")
    header = ("| trajectory | payload | " + " | ".join(f"{c.upper()} paper | {c.upper()} ours" for c in controllers)
              + "".join(f" | {c.upper()} ours + payload est." for c in pe_columns) + " |")
    return _table(header, 2 + 2 * len(controllers) + len(pe_columns), rows)


def noise_statistics(records: Sequence[RunRecord]) -> list[dict]:
    """Per noisy cell, statistics over its seeds: ``cell_id``, ``seeds``, ``max_ee_error_m`` (per seed),
    ``median_m``, ``p90_m``, ``max_m``; a ``-pe`` cell adds ``ratio`` (per seed, over the plain cell's same seed;
    NaN without one), ``ratio_median``, ``ratio_max``. A run that is not ``ok`` counts as an infinite error."""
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
    header = ("| run | gains | status | max \\|e\\| [mm] | max per axis x/y/z [mm] | RMS [mm] | transient max [mm] "
              "| steady max [mm] | steady RMS [mm] | peak f x/y/z [N] | RMS df/dt x/y/z [kN/s] | saturated [%] "
              "| wall [s] |")
    return _table(header, 13, [
        f"| {r.run_id} | {_gains_label(r)} | {r.status} | {mm(r.max_ee_error_m)} "
        f"| {_xyz(r.max_ee_error_axis_m, '.3f', 1e3)} | {mm(r.rms_ee_error_m)} "
        f"| {mm(r.transient['max_ee_error_m'])} | {mm(r.steady['max_ee_error_m'])} | {mm(r.steady['rms_ee_error_m'])} "
        f"| {_xyz(r.peak_force_N, '.0f')} "
        f"| {_xyz([v / 1e3 if _finite(v) else v for v in r.chatter['force_rate_rms_N_s']], '.1f')} "
        f"| {_fmt(r.chatter['saturation_share'], '.1f', 100)} | {_fmt(r.wall_time_s, '.1f')} |" for r in records])


def _series_of(record: RunRecord, out_dir: Path, force_limit_N) -> RunSeries | None:
    path = out_dir / "series" / f"{record.run_id}.npz"
    if not path.is_file():
        return None
    data = np.load(path)
    keep = data["t_s"] >= 0
    des, act = data["ee_desired_m"][keep], data["ee_actual_m"][keep]
    label = record.controller if not record.noise else f"{record.controller} ({record.velocity_source})"
    return RunSeries(label=label + (" + payload est." if record.payload_estimation else ""),
                     t_s=data["t_s"][keep], ee_desired_m=des, ee_actual_m=act, ee_error_m=des - act,
                     force_t_s=data["t_s"][keep], force_N=data["force_N"][keep], force_limit_N=tuple(force_limit_N))


def plot_table3(records: Sequence[RunRecord], path: Path) -> None:
    """Grouped bars of max end-effector error, ours (solid) vs the paper (hatched), log scale (plain runs)."""
    from pantograph_control.tools.report.plots import pyplot, save_figure

    table = load_paper_table()
    plain = {(r.trajectory, r.payload_kg, r.controller): r for r in reversed(records)
             if r.payload_change is None and not r.noise and not r.payload_estimation}
    groups = [(t, p) for t in _TABLE_TRAJECTORIES for p in PAYLOADS_KG
              if any(r.trajectory == t and r.payload_kg == p and not r.noise and r.payload_change is None
                     for r in records)]
    if not groups:
        return
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(max(8, 1.3 * len(groups)), 4.5))
    width = 0.13
    controllers = paper_order(table)
    for j, controller in enumerate(controllers):
        color = _COLORS[j % len(_COLORS)]
        ours = [getattr(plain.get((t, p, controller)), "max_ee_error_m", np.nan) for t, p in groups]
        paper = [table.get(t, {}).get(p, {}).get(controller, np.nan) for t, p in groups]
        x = np.arange(len(groups)) + (j - (len(controllers) - 1) / 2) * 2 * width
        ax.bar(x - width / 2, np.array([v if _finite(v) else np.nan for v in ours]) * 1e3, width, color=color,
               label=f"{controller} ours")
        ax.bar(x + width / 2, np.array(paper, dtype=float) * 1e3, width, color="white",
               edgecolor=color, hatch="///", label=f"{controller} paper")
    ax.set_xticks(np.arange(len(groups)))
    ax.set_xticklabels([f"{t}\n{p:g} kg" for t, p in groups], fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("max |E_des - E| [mm]")
    ax.set_title("Maximum end-effector tracking error: this reproduction vs the paper's Table 3")
    ax.grid(True, axis="y", alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=3)
    save_figure(fig, path, 110)


def plot_payload_estimates(records: Sequence[RunRecord], out_dir: Path, path: Path) -> bool:
    """The payload estimate over time of the FFOPID ``-pe`` runs (left: constant payloads, right: the
    run-time change), the true payload dotted, from ``out_dir/series``; False if none."""
    from pantograph_control.tools.report.plots import pyplot, save_figure

    series = [(r, d) for r in records if r.payload_estimation and r.controller == PAPER_CONTROLLER and _drawn(r)
              and (r.trajectory in ("pick_and_place", "sine_20") or r.payload_change is not None)
              and (npz := out_dir / "series" / f"{r.run_id}.npz").is_file()
              and "payload_estimate_kg" in (d := np.load(npz))]
    if not series:
        return False
    plt = pyplot()
    changing = any(r.payload_change is not None for r, _ in series)
    fig, axes = plt.subplots(1, 2 if changing else 1, figsize=(13 if changing else 8, 4.5), squeeze=False)
    for record, data in series:
        ax = axes[0, -1] if record.payload_change is not None else axes[0, 0]
        t = data["t_s"][data["t_s"] >= 0]
        line, = ax.plot(t, data["payload_estimate_kg"][data["t_s"] >= 0], label=record.run_id, lw=1)
        change = record.payload_change or {"at_s": 0.0, "before_kg": record.payload_kg}
        ax.plot(t, np.where(t < change["at_s"], change["before_kg"], record.payload_kg), color=line.get_color(),
                ls=":", lw=0.8)
    for ax, title in zip(axes[0], ["constant payload", "run-time payload change"]):
        ax.set_xlabel("t [s]")
        ax.set_ylabel("payload estimate [kg] (dotted: true)")
        ax.set_title(f"Online payload estimate ({PAPER_CONTROLLER.upper()}, -pe): {title}", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    save_figure(fig, path, 120)
    return True


def _plot_cases(records: Sequence[RunRecord], out: Path, force_limit_N) -> list[str]:
    """The per-case figures (a ``-pe`` run with its plain counterpart, the noise pair side by side); the groups."""
    from pantograph_control.tools.report import plot_runs

    limits = ActuatorLimits().force_limit_N if force_limit_N is None else force_limit_N
    groups: dict[str, list[RunRecord]] = {}
    drawn = [r for r in records if _drawn(r)]
    for r in drawn:
        groups.setdefault((r.cell_id or r.run_id).split("-", 1)[1].removesuffix("-pe"), []).append(r)
    if any(r.noise for r in drawn):  # the noise pair side by side, per controller
        groups["sine_20-noise-compare"] = [r for r in drawn if r.noise and not r.payload_estimation]
    figures = []
    for group, members in groups.items():
        runs = [s for s in (_series_of(r, out, limits) for r in members) if s is not None]
        if runs:
            plot_runs(runs, out / "plots" / group, title=group)
            figures.append(group)
    return figures


def write_outputs(records: Sequence[RunRecord], out_dir, *, force_limit_N=None, plots: bool = True,
                  meta: dict | None = None) -> dict[str, Path]:
    """Write ``results.json`` (validated), ``results.md`` and the plots (``force_limit_N`` [N] drawn on the
    force plots, default: ``actuators``' defaults); return their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    document = {"schema_version": SCHEMA_VERSION, "meta": json_safe(meta or {}), "runs": [r.as_dict() for r in records]}
    validate_results(document)
    paths = {"results_json": out / "results.json", "results_md": out / "results.md"}
    paths["results_json"].write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    figures = _plot_cases(records, out, force_limit_N) if plots else []
    if plots:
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
        *_noise_section(records), *_payload_change_section(records), *_commanded_section(records),
        "## Gains used", "", _GAINS_TEXT, "", gains_markdown(records), "",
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
    rows = [f"| {row['cell_id']} | {len(row['seeds'])} | {mm(row['median_m'])} | {mm(row['p90_m'])} "
            f"| {mm(row['max_m'])} | "
            + (f"{row['ratio_median']:.3f} | {row['ratio_max']:.3f}" if "ratio" in row else "- | -") + " |"
            for row in noise_statistics(records)]
    return ["## The noise case over noise seeds", "",
            "Each noisy cell runs once per `plant.noise_seed` (`--seeds N`): the statistics of its runs' max "
            "end-effector error over the seeds. The ratio pairs each `-pe` run with the plain controller on the "
            "same seed (same noise). The per-case figures draw the first seed.", "",
            "| cell | seeds | median [mm] | p90 [mm] | max [mm] | -pe / plain, same seed: median | max |",
            "|---|---|---|---|---|---|---|", *rows, "", ""]


def _payload_change_section(records: Sequence[RunRecord]) -> list[str]:
    """The run-time payload change runs (plain and ``-pe``), as lines of results.md; none if not run."""
    changed = [r for r in records if r.payload_change is not None]
    if not changed:
        return []
    first = changed[0]
    return ["## Run-time payload change", "",
            f"{first.trajectory}, the plant's payload {first.payload_change['before_kg']:g} -> {first.payload_kg:g} kg "
            f"at t = {first.payload_change['at_s']:g} s, unknown to the controller's model; with `-pe` the online "
            "estimate follows it (right of payload_estimate.png; per-run plots under Figures).", "",
            "| run | gains | status | max \\|e\\| [mm] | steady max [mm] | peak f x/y/z [N] |",
            "|---|---|---|---|---|---|",
            *[f"| {r.run_id} | {_gains_label(r)} | {r.status} | {mm(r.max_ee_error_m)} | "
              f"{mm(r.steady['max_ee_error_m'])} | {_xyz(r.peak_force_N, '.0f')} |" for r in changed], ""]


def _commanded_section(records: Sequence[RunRecord]) -> list[str]:
    """The commanded motions, as lines of results.md: max and RMS end-effector error [mm], a row per command,
    a column per controller; none if not run."""
    commanded = [r for r in records if r.command is not None]
    if not commanded:
        return []
    from pantograph_control.tools.study.commanded import GOAL_OFFSET_M, TAIL_S, WAYPOINT_TIMES_S

    by_key = {(r.command, r.controller): r for r in commanded}
    controllers = [c for c in paper_order(load_paper_table()) if any(k[1] == c for k in by_key)]
    rows = []
    for command in dict.fromkeys(r.command for r in commanded):
        first = next(r for r in commanded if r.command == command)
        # 4 significant digits: the commanded motions' errors are hundredths of a mm.
        cells = ["-" if (r := by_key.get((command, c))) is None else
                 f"{_fmt(r.max_ee_error_m, '.4g', 1e3)} / {_fmt(r.rms_ee_error_m, '.4g', 1e3)}{_status(r)}"
                 for c in controllers]
        rows.append(f"| {command} | {_fmt(first.duration_s, '.3f')} | {_gains_label(first)} | "
                    + " | ".join(cells) + " |")
    header = "| command | motion + tail [s] | gains | " + " | ".join(f"{c.upper()} max / RMS [mm]" for c in controllers)
    return ["## Commanded motions", "",
            "The `commanded` trajectory with one command accepted at t = 0 by the trajectory node's core "
            "(`MotionCommander`, default `motion.*` limits; `pantograph_control/tools/study/commanded.py`): "
            f"`waypoints`, 3 slider-space points, positions only, at {', '.join(f'{t:g}' for t in WAYPOINT_TIMES_S)} s; "
            f"`goal_0.1m`, an end-effector goal {list(GOAL_OFFSET_M)} m from the start (minimum jerk). "
            f"Error over the motion plus {TAIL_S:g} s, in lockstep in process (the nodes runner does not send "
            "commands), with the parameter file's gains (what a client commanding the nodes gets). "
            "Goal: FFOPID max <= 0.05 mm on `goal_0.1m`.", "",
            _table(header + " |", 3 + len(controllers), rows), ""]


def gains_markdown(records: Sequence[RunRecord]) -> str:
    """Markdown table of the gains each controller ran with (per axis x / y / z), per design (gains file)."""
    used: dict[tuple, dict] = {}
    for record in records:
        if record.gains:  # an error record ran nothing
            used.setdefault((_gains_label(record), record.gains_file, record.controller), record.gains)
    keys = sorted({key for gains in used.values() for key in gains},
                  key=lambda k: (k not in _GAIN_ORDER, _GAIN_ORDER.get(k, 0), k))

    def cell(value) -> str:
        if isinstance(value, (list, tuple)):
            return " / ".join(f"{v:.6g}" for v in value)
        return f"{value:.6g}" if isinstance(value, float) else str(value)

    rows = [f"| {label} | {source or '-'} | {controller} | " + " | ".join(cell(gains.get(k, "-")) for k in keys) + " |"
            for (label, source, controller), gains in sorted(used.items())]
    return _table("| gains | file(s) | controller | " + " | ".join(keys) + " |", len(keys) + 3, rows).rstrip("\n")
