"""Sensitivity of the tracking error to the gain level, and the noise case (docs/tuning.md).

Sensitivity: max E error on ``sine_20`` (1 kHz, measured velocity), 0 and 4 kg unknown to the model, for
the shipped design with its poles scaled by ``s`` = 0.5 / 1 / 2 (``choi_gains(TUNED_EFFECTIVE_MASS_KG, s p,
s w, gamma)``) on the nominal and the PyBullet plant, with the tuning's bound (b) margin and bound (d) noise
force per scale. Noise case: FFOPID and IPID, 4 kg, position noise of ``estimator.position_noise_variance_m2``,
velocity ``measured``, ``difference`` or ``kalman``: max error, saturated share, RMS df/dt. Writes
bench/results/sensitivity_gains.json, with the nominal ID call of the run.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import replace

import numpy as np

from _common import bench_parser, bench_settings, bench_trajectory, id_call_us, write_result
from pantograph_control.core.closed_loop import NominalSimulatedPlant, run_closed_loop
from pantograph_control.core.composition import build_control_stack
from pantograph_control.core.controllers import ControllerSettings, choi_gains
from pantograph_control.core.controllers.gains import (
    DEFAULT_ERROR_POLE_RAD_S,
    DEFAULT_GAMMA,
    DEFAULT_SLIDING_POLE_RAD_S,
    TUNED_EFFECTIVE_MASS_KG,
)
from pantograph_control.core.dynamics import NominalModel
from pantograph_control.core.kalman_gains import steady_state_gain
from pantograph_control.tools.tuning import coupled_loop, gain_margin, noise_force_rms, tune

SCALES = (0.5, 1.0, 2.0)
CONTROLLERS = ("nric", "ipid", "ffopid")
PAYLOADS = (0.0, 4.0)
TRAJECTORY = "sine_20"


def gains_at(scale: float) -> ControllerSettings:
    """The shipped design's gains with both poles scaled by ``scale``."""
    p, w = scale * DEFAULT_SLIDING_POLE_RAD_S, scale * DEFAULT_ERROR_POLE_RAD_S
    gains = {name: choi_gains(TUNED_EFFECTIVE_MASS_KG, p, w, DEFAULT_GAMMA, key=f"controller.{name}",
                              **({"nominal_pole_rad_s": w} if name == "nric" else {})) for name in CONTROLLERS}
    return ControllerSettings(**gains)


def linear_figures(s, cs: ControllerSettings, M_worst) -> dict:
    T = 1.0 / s.rates.control_hz
    L, _ = steady_state_gain(T, s.estimator.acceleration_noise_variance_m2_s4, s.estimator.position_noise_variance_m2)
    g = cs.ffopid
    mu = float(np.linalg.eigvals(np.linalg.solve(M_worst, np.diag(g.Kd))).real.max())
    sigma = math.sqrt(s.estimator.position_noise_variance_m2)
    out = {"fastest_mode_rad_s": mu}
    for hint in ("model", "desired", "measured"):
        out[f"gain_margin_{hint}"] = gain_margin(mu, g.Kp[0], g.Ki[0], T, None if hint == "measured" else L, hint)
    sf = noise_force_rms(*coupled_loop(M_worst, g.Kd, g.Kp, g.Ki, T, L, "model"), sigma)
    out["noise_force_rms_N"] = [float(x) for x in sf]
    return out


def make_plant(which: str, s, payload: float, noise_std: float = 0.0, seed: int = 0):
    rate = s.rates.control_hz
    if which == "nominal":
        truth = NominalModel.from_settings(s)
        truth.payload = payload
        return NominalSimulatedPlant(truth, rate, s.rates.physics_substeps, noise_std, seed=seed)
    from pantograph_sim.plant import Plant
    from pantograph_control.core.mechanism import PlantSettings

    ps = replace(s.plant or PlantSettings(), noise_variance_m2=noise_std**2, noise_seed=seed)
    return Plant(s, plant=ps, payload_kg=payload)


def run(s, cs, controller: str, plant_name: str, payload: float, estimator_type=None, noise_std=0.0) -> dict:
    """One run on ``TRAJECTORY``; the payload is unknown to the controllers (and to the observer)."""
    stack = build_control_stack(replace(s, controller=cs), controller_type=controller, model_payload_kg=0.0,
                                use_estimator=estimator_type is not None, estimator_type=estimator_type)
    plant = make_plant(plant_name, s, payload, noise_std)
    try:
        r = run_closed_loop(stack.controller, bench_trajectory(TRAJECTORY, s), plant, s.rates.control_hz, None,
                            stack.estimator)
    finally:
        getattr(plant, "close", lambda: None)()
    m = r.metrics
    return {"controller": controller, "plant": plant_name, "payload_kg": payload,
            "estimator": estimator_type or "none (true velocity)", "max_error_mm": 1e3 * m.max_error_m,
            "saturation_fraction": m.saturation_fraction, "peak_force_N": [float(x) for x in m.peak_force_N],
            "rms_force_rate_N_s": [float(x) for x in m.rms_force_rate_N_s], "failure": r.failure}


def main(argv=None) -> int:
    ap = bench_parser(__doc__, "sensitivity_gains.json")
    ap.add_argument("--plants", nargs="+", default=["nominal", "pybullet"], choices=["nominal", "pybullet"])
    ap.add_argument("--no-noise", action="store_true", help="skip the noise-case table")
    ap.add_argument("--noise-scales", nargs="+", type=float, default=[1.0, 2.0], help="pole scales of the noise case")
    args = ap.parse_args(argv)

    s = bench_settings()
    rep = tune(s)
    assert abs(rep.sliding_pole_rad_s - DEFAULT_SLIDING_POLE_RAD_S) < 1e-9, "code defaults differ from tune()"
    M_worst = NominalModel.from_settings(s).mass_matrix(rep.worst_pose_m)
    t0 = time.perf_counter()
    design = {"sliding_pole_rad_s": DEFAULT_SLIDING_POLE_RAD_S, "error_pole_rad_s": DEFAULT_ERROR_POLE_RAD_S,
              "gamma": DEFAULT_GAMMA, "effective_mass_kg": list(TUNED_EFFECTIVE_MASS_KG),
              "worst_pose_m": list(rep.worst_pose_m)}
    results = {"nominal_id_call_us": id_call_us(), "trajectory": TRAJECTORY, "rate_hz": s.rates.control_hz,
               "design": design, "sensitivity": [], "noise": []}
    for scale in SCALES:
        cs = gains_at(scale)
        lin = linear_figures(s, cs, M_worst)
        row = {"scale": scale, "p_rad_s": scale * DEFAULT_SLIDING_POLE_RAD_S,
               "w_rad_s": scale * DEFAULT_ERROR_POLE_RAD_S, **lin, "runs": []}
        print(f"x{scale:g}: p = {row['p_rad_s']:.1f} rad/s, fastest mode {lin['fastest_mode_rad_s']:.1f} rad/s, "
              f"GM model {lin['gain_margin_model']:.2f} / desired {lin['gain_margin_desired']:.2f} / "
              f"measured {lin['gain_margin_measured']:.2f}, sigma_f {np.round(lin['noise_force_rms_N']).tolist()} N",
              flush=True)
        for plant_name in args.plants:
            cells = []
            for payload in PAYLOADS:
                for name in CONTROLLERS:
                    r = run(s, cs, name, plant_name, payload)
                    row["runs"].append(r)
                    flag = f" FAILED: {r['failure']}" if r["failure"] else ""
                    cells.append(f"{name}@{payload:g}kg {r['max_error_mm']:.4g} mm"
                                 f" sat {100 * r['saturation_fraction']:.1f}%{flag}")
            print(f"  {plant_name}: " + " | ".join(cells), flush=True)
        results["sensitivity"].append(row)

    if not args.no_noise:
        sigma = math.sqrt(s.estimator.position_noise_variance_m2)
        for scale in args.noise_scales:
            cs = gains_at(scale)
            for name in ("ffopid", "ipid"):
                for est in (None, "difference", "kalman"):
                    r = run(s, cs, name, "nominal", 4.0, est, sigma)
                    r.update(scale=scale, noise_std_m=sigma)
                    results["noise"].append(r)
                    print(f"noise x{scale:g} {name} {r['estimator']}: {r['max_error_mm']:.4g} mm, "
                          f"sat {100 * r['saturation_fraction']:.1f} %, rms df/dt "
                          f"{np.round(np.array(r['rms_force_rate_N_s']) / 1e3).astype(int).tolist()} kN/s"
                          f"{' FAILED: ' + r['failure'] if r['failure'] else ''}", flush=True)
    results["wall_time_s"] = time.perf_counter() - t0
    print(f"nominal ID call {results['nominal_id_call_us']:.2f} us; {results['wall_time_s']:.0f} s")
    write_result(args.out, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
