"""The study's noise cells over noise seeds, and the payload estimate against time (docs/controllers.md).

Runs FFOPID on the noise case (``sine_20``, position noise 1e-9 m^2, velocity from the disturbance
observer) at 0 and 4 kg, plain and with the online payload estimate, for ``plant.noise_seed``
0..N-1, sequentially in this process; prints the max end-effector error per seed, saves
``bench/results/noise_seeds.json`` and plots the estimate of the ``-pe`` runs at 0 kg against time
(``docs/figures/payload_estimate_seeds.png``).

Run from the repository root: ``nice -n 5 python bench/noise_seeds.py [--seeds 10]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from pantograph_control.tools.study.plan import NOISE_VARIANCE_M2, Case
from pantograph_control.tools.study.runners import simulate_case

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results" / "noise_seeds.json"
FIGURE = ROOT / "docs" / "figures" / "payload_estimate_seeds.png"


def cases() -> list[Case]:
    return [Case("ffopid", "sine_20", payload, NOISE_VARIANCE_M2, "kalman", payload_estimation=pe)
            for pe in (False, True) for payload in (0.0, 4.0)]


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--plot", type=Path, default=FIGURE)
    parser.add_argument("--only", nargs="*", help="run ids (or substrings) to keep")
    args = parser.parse_args(argv)
    table: dict[str, list[float]] = {}
    traces = {}
    cpu0 = time.process_time()
    for case in [c for c in cases() if not args.only or any(s in c.run_id for s in args.only)]:
        errors = []
        for seed in range(args.seeds):
            output = simulate_case(dataclasses.replace(case, noise_seed=seed))
            errors.append(1e3 * output.record.max_ee_error_m)
            if case.payload_estimation:
                traces[(case.payload_kg, seed)] = (output.series["t_s"], output.series["payload_estimate_kg"])
        table[case.run_id] = errors
        print(f"{case.run_id:40s} " + " ".join(f"{e:.3f}" for e in errors), flush=True)
    results = {"max_ee_error_mm": table, "cpu_s": time.process_time() - cpu0}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    plot(traces, args.plot)
    print(f"saved {RESULTS} and {args.plot}")
    return results


def plot(traces: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4), squeeze=False)
    for (payload, seed), (t, estimate) in sorted(traces.items()):
        ax = axes[0, 0 if payload == 0 else 1]
        ax.plot(t, estimate, lw=0.8, label=f"seed {seed}")
    for ax, payload in zip(axes[0], (0.0, 4.0)):
        ax.axhline(payload, color="k", ls=":", lw=0.8)
        ax.set_title(f"FFOPID -pe, sine_20, noise, Kalman velocity: {payload:g} kg", fontsize=9)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("payload estimate [kg]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
