"""The study's noise cells over noise seeds, and the payload estimate against time (docs/controllers.md).

FFOPID on the noise case (``sine_20``, position noise 1e-9 m^2, observer velocity) at 0 and 4 kg, plain
and ``-pe`` (online payload estimate), for ``plant.noise_seed`` 0..N-1: the max E error per seed and per
window of :data:`WINDOWS_S`, the ``-pe`` runs' ratio to the plain run of the same seed; again with the
observer's steady-state gain from the first sample, and the ``-pe`` runs under the earlier weighting of the
residual; then the held-out seeds N..N+H-1. Saves ``bench/results/noise_seeds.json`` and plots the
estimates (``docs/figures/payload_estimate_seeds.png``). ``nice -n 5 python bench/noise_seeds.py`` takes
about 12 min of CPU.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from pathlib import Path
from unittest import mock

import numpy as np

from _common import ROOT, bench_parser, write_result
from pantograph_control.core.estimation import DisturbanceObserver
from pantograph_control.core.payload_estimation import PayloadEstimator
from pantograph_control.tools.study.plan import NOISE_VARIANCE_M2, Case
from pantograph_control.tools.study.runners import simulate_case

FIGURE = ROOT / "docs" / "figures" / "payload_estimate_seeds.png"
#: Windows of the error reported apart [s]: the start (before the payload is observable through the
#: noise), the estimate's arrival, the rest.
WINDOWS_S = ((0.0, 0.04), (0.04, 0.2), (0.2, np.inf))


def earlier_weighting(self) -> np.ndarray:
    """The residual covariance before the fix: filtered noise variance as white, nominal masses."""
    b = self._beta
    noise = self._masses * self._velocity_increment_std / self.period_s
    return np.diag(self.settings.residual_std_N**2 + noise**2 * b / (2.0 - b))


def cases() -> list[Case]:
    return [Case("ffopid", "sine_20", payload, NOISE_VARIANCE_M2, "kalman", payload_estimation=pe)
            for pe in (False, True) for payload in (0.0, 4.0)]


def run_cell(case: Case, seeds) -> tuple[dict, dict]:
    """Max error per seed of ``seeds`` and per window [mm], and the payload estimate series of a ``-pe`` cell."""
    rows, traces = [], {}
    for seed in seeds:
        output = simulate_case(dataclasses.replace(case, noise_seed=seed))
        t = output.series["t_s"]
        error = 1e3 * np.linalg.norm(output.series["ee_desired_m"] - output.series["ee_actual_m"], axis=1)
        rows.append([float(error.max())] + [float(error[(t >= lo) & (t < hi)].max()) for lo, hi in WINDOWS_S])
        if case.payload_estimation:
            traces[seed] = (t, output.series["payload_estimate_kg"])
    rows = np.array(rows)
    return {"seeds": list(seeds), "max_mm": rows[:, 0].tolist(), "window_max_mm": rows[:, 1:].tolist()}, traces


def steady_state_start(self) -> np.ndarray:
    """The observer's gain before the cold start: the steady-state gain from the first sample on."""
    return self.steady_gain


#: Variants run besides the shipped code: label, (class, method, replacement), cells (payload estimation?).
VARIANTS = (
    ("", None, (False, True)),
    (" (steady-state start)", (DisturbanceObserver, "_next_gain", steady_state_start), (False, True)),
    (" (earlier weighting)", (PayloadEstimator, "_residual_covariance", earlier_weighting), (True,)),
)


def run_table(seeds, variants=VARIANTS, show_windows: bool = True) -> tuple[dict, dict]:
    """Every variant's cells over ``seeds``: ``{name: cell}`` (printed) and the ``-pe`` estimate traces."""
    table, traces = {}, {}
    for label, patch, with_pe in variants:
        for case in cases():
            if case.payload_estimation not in with_pe:
                continue
            with contextlib.nullcontext() if patch is None else mock.patch.object(*patch):
                cell, trace = run_cell(case, seeds)
            name = case.run_id + label
            if case.payload_estimation:
                plain = table.get(case.plain.run_id + label, table[case.plain.run_id])  # same code, else shipped
                cell["ratio_to_plain"] = [e / p for e, p in zip(cell["max_mm"], plain["max_mm"])]
                traces[(label, case.payload_kg)] = trace
            table[name] = cell
            print(f"{name:58s} max   " + " ".join(f"{e:.3f}" for e in cell["max_mm"]), flush=True)
            for (lo, hi), column in zip(WINDOWS_S, np.array(cell["window_max_mm"]).T if show_windows else ()):
                print(f"{'':58s} {lo:.2f}-{hi:<4.2f} " + " ".join(f"{e:.3f}" for e in column))
            if "ratio_to_plain" in cell:
                print(f"{'':58s} / plain " + " ".join(f"{e:.3f}" for e in cell["ratio_to_plain"]))
    return table, traces


def main(argv=None) -> dict:
    from pantograph_control.core.loop_health import measure_nominal_id_call_ns

    parser = bench_parser(__doc__, "noise_seeds.json")
    parser.add_argument("--seeds", type=int, default=10, help="noise seeds 0..N-1 (the study's)")
    parser.add_argument("--holdout", type=int, default=10,
                        help="then seeds N..N+H-1, the shipped code and the steady-state start (0: none)")
    parser.add_argument("--plot", type=Path, default=FIGURE)
    args = parser.parse_args(argv)
    cpu0 = time.process_time()
    id_call_ns = measure_nominal_id_call_ns()
    table, traces = run_table(range(args.seeds))
    print(f"holdout seeds {args.seeds}..{args.seeds + args.holdout - 1}")
    holdout = run_table(range(args.seeds, args.seeds + args.holdout), VARIANTS[:2], show_windows=False)[0] \
        if args.holdout > 0 else {}
    plot(traces, args.plot)
    results = {"seeds": args.seeds, "holdout_seeds": list(range(args.seeds, args.seeds + args.holdout)),
               "windows_s": [[lo, hi if np.isfinite(hi) else None] for lo, hi in WINDOWS_S],
               "cells": table, "holdout_cells": holdout, "cpu_s": time.process_time() - cpu0,
               "nominal_id_call_ns": id_call_ns}
    print(f"nominal ID call {id_call_ns:.0f} ns; plotted {args.plot}")
    write_result(args.out, results, allow_nan=False)
    return results


def plot(traces: dict, path: Path) -> None:
    """The ``-pe`` estimates against time: rows earlier weighting / now, columns 0 / 4 kg."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [" (earlier weighting)", ""]
    fig, axes = plt.subplots(2, 2, figsize=(13, 7.5), squeeze=False, sharex=True)
    for row, label in enumerate(labels):
        for column, payload in enumerate((0.0, 4.0)):
            ax = axes[row, column]
            for seed, (t, estimate) in sorted(traces.get((label, payload), {}).items()):
                ax.plot(t, estimate, lw=1.4 if seed in (5, 9) else 0.6, label=f"seed {seed}")
            ax.axhline(payload, color="k", ls=":", lw=0.8)
            ax.set_title(f"FFOPID -pe, sine_20, noise 1e-9 m^2, observer velocity, {payload:g} kg"
                         f"{label or ' (now)'}", fontsize=9)
            ax.set_ylabel("payload estimate [kg]")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=6, ncol=2)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
