"""Per-call cost of the nominal model (paper section 5: "less than 0.04 ms" in Simulink).

``NominalModel.inverse_dynamics`` (with and without ``out=``, list and ndarray), ``mass_matrix`` and
``forward_dynamics``, per call over ``--repeats`` batches of ``--inner`` calls at states in the
workspace: median and p99 [us], written to ``bench/results/inverse_dynamics.json``.
"""

from __future__ import annotations

import platform
import sys
import time

import numpy as np

from _common import bench_parser, write_result
from pantograph_control.core.settings import TABLE1_MASSES
from pantograph_control.core.dynamics import NominalModel


def _states(model: NominalModel, count: int, seed: int = 1):
    """Random (q, qd, qdd) inside the workspace: |q| up to 0.17 m, |qd| ~ 1 m/s, |qdd| ~ 20 m/s^2."""
    rng = np.random.default_rng(seed)
    states = []
    while len(states) < count:
        q = rng.uniform([0.02, -0.15, -0.15], [0.17, 0.15, 0.15])
        if model.kinematics.in_workspace(q):
            states.append((q, rng.normal(0.0, 1.0, 3), rng.normal(0.0, 20.0, 3)))
    return states


def _time(fn, states, repeats: int, inner: int) -> dict:
    """Wall time per call [us] of ``fn`` over ``repeats`` batches of ``inner`` calls, each batch on the next state."""
    per_call = np.empty(repeats)
    for k in range(repeats):
        args = states[k % len(states)]
        start = time.perf_counter_ns()
        for _ in range(inner):
            fn(*args)
        per_call[k] = (time.perf_counter_ns() - start) / inner / 1000.0
    return {"median_us": float(np.median(per_call)), "p99_us": float(np.percentile(per_call, 99)),
            "min_us": float(per_call.min()), "batches": repeats, "calls_per_batch": inner}


def main(argv=None) -> dict:
    parser = bench_parser(__doc__, "inverse_dynamics.json", no_write=True)
    parser.add_argument("--repeats", type=int, default=2000, help="timed batches per case")
    parser.add_argument("--inner", type=int, default=20, help="calls per timed batch")
    args = parser.parse_args(argv)

    model = NominalModel(TABLE1_MASSES, payload=4.0)
    arrays = _states(model, 200)
    lists = [tuple(v.tolist() for v in s) for s in arrays]
    out = np.empty(3)
    cases = {
        "inverse_dynamics(list, out=buf)": (lambda q, qd, qdd: model.inverse_dynamics(q, qd, qdd, out), lists),
        "inverse_dynamics(list)": (model.inverse_dynamics, lists),
        "inverse_dynamics(ndarray)": (model.inverse_dynamics, arrays),
        "mass_matrix(ndarray)": (lambda q, qd, qdd: model.mass_matrix(q), arrays),
        "forward_dynamics(ndarray)": (lambda q, qd, qdd: model.forward_dynamics(q, qd, qdd), arrays),
    }
    results = {}
    for name, (fn, states) in cases.items():
        _time(fn, states, max(args.repeats // 10, 1), args.inner)  # warm-up
        results[name] = _time(fn, states, args.repeats, args.inner)
        r = results[name]
        print(f"{name:34s} median {r['median_us']:7.2f} us   p99 {r['p99_us']:7.2f} us")
    report = {"benchmark": "bench/bench_inverse_dynamics.py", "python": sys.version.split()[0], "numpy": np.__version__,
              "machine": platform.machine(), "budget_us": 20.0, "paper_simulink_us": 40.0, "results": results}
    write_result(args.out, report)
    return report


if __name__ == "__main__":
    main()
