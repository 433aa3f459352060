"""Online payload estimation on the PyBullet plant: convergence, a run-time payload change, cost per sample.

Pick-and-place at 4 kg (FFOPID, plain and estimating: max error, time until the estimate stays within
0.2 kg); sine_2 with the payload switched 0 -> 4 kg at 2 s; one ``PayloadEstimator.update`` and one
observer update; the nominal ID call. Prints and writes ``bench/results/payload_estimation.json``.
"""

from __future__ import annotations

import json
import timeit

import numpy as np

from _common import bench_parser, bench_settings, bench_trajectory, id_call_us, write_result
from pantograph_control.core.closed_loop import run_closed_loop
from pantograph_control.core.composition import build_control_stack
from pantograph_control.core.dynamics import NominalModel
from pantograph_control.core.estimation import EstimatorSettings, make_estimator
from pantograph_control.core.payload_estimation import CorrectedModel, PayloadEstimationSettings, PayloadEstimator
from pantograph_control.core.perturbations import PayloadChange
from pantograph_sim.plant import Plant

TOLERANCE_KG = 0.2


def run(trajectory_name: str, payload_kg: float, estimate: bool, switch=None) -> dict:
    """One FFOPID run; ``switch = (t_s, payload_kg)`` changes the plant's payload mid-run."""
    s = bench_settings()
    rate = s.rates.control_hz
    stack = build_control_stack(s, controller_type="ffopid", use_estimator=False,
                                payload_estimation=PayloadEstimationSettings(enabled=True) if estimate else None)
    with Plant(s, payload_kg=payload_kg) as pybullet_plant:
        plant = pybullet_plant if switch is None else PayloadChange(pybullet_plant, int(round(switch[0] * rate)),
                                                                    switch[1])
        r = run_closed_loop(stack.controller, bench_trajectory(trajectory_name, s), plant, rate,
                            force_limit_N=s.actuators.force_limit_N, payload_estimator=stack.payload_estimator)
    error = np.linalg.norm(r.error_ee_m, axis=1)
    t0, truth = (0.0, payload_kg) if switch is None else switch
    after = r.t >= t0
    out = {"max_error_mm": 1e3 * float(error[after].max()), "failure": r.failure}
    if switch is not None:
        out["max_error_before_mm"] = 1e3 * float(error[~after].max())
        out["max_error_from_0.2s_after_mm"] = 1e3 * float(error[r.t >= t0 + 0.2].max())
    if estimate:
        estimate_kg = r.payload_estimate_kg[:, 0]
        outside = np.nonzero(after & (np.abs(estimate_kg - truth) > TOLERANCE_KG))[0]
        settle = 0.0 if outside.size == 0 else float(r.t[min(outside[-1] + 1, len(r.t) - 1)] - t0)
        out.update({"estimate_within_0.2kg_after_s": settle, "final_estimate_kg": float(estimate_kg[-1])})
    return out


def cost_us() -> dict:
    """Mean wall time of one update [us], payload estimator and observers, same process and pose."""
    model = CorrectedModel(NominalModel.from_settings(bench_settings()))
    q, qd, f = np.array([0.1487, 0.0031, 0.01]), np.array([0.01, 0.02, -0.01]), np.array([-160.0, -190.0, 1.0])
    rng = np.random.default_rng(0)
    pe = PayloadEstimator(model, 1000.0, PayloadEstimationSettings(enabled=True))
    pe.update(q, qd, None)
    n = 3000
    figures = {"payload_estimator": timeit.timeit(lambda: pe.update(q, qd + rng.normal(0, 1e-3, 3), f), number=n)}
    for type_ in ("kalman", "kalman_disturbance"):
        observer = make_estimator(EstimatorSettings(type=type_), 1000.0, model=model)
        observer.reset(q)
        figures[type_] = timeit.timeit(lambda: observer.update(q, applied_force_N=f), number=n)
    return {k: 1e6 * v / n for k, v in figures.items()}


def main(argv=None) -> dict:
    args = bench_parser(__doc__, "payload_estimation.json").parse_args(argv)
    results = {
        "nominal_id_call_us": id_call_us(),
        "pick_and_place_4kg": {"plain": run("pick_and_place", 4.0, False),
                               "estimating": run("pick_and_place", 4.0, True)},
        "sine_2_switch_0_to_4kg_at_2s": {"plain": run("sine_2", 0.0, False, (2.0, 4.0)),
                                         "estimating": run("sine_2", 0.0, True, (2.0, 4.0))},
        "update_cost_us": cost_us(),
    }
    print(json.dumps(results, indent=2))
    write_result(args.out, results)
    return results


if __name__ == "__main__":
    main()
