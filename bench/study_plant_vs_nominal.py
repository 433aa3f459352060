"""Slider forces of the PyBullet plant against the nominal lumped plant (issue 3; docs/real_plant.md).

The PyBullet plant tracks ``sine_20`` under the nominal inverse dynamics plus a stiff PD. On the motion
it made, the force per period (midpoint state, mean acceleration) of ``nominal``
(``NominalModel.inverse_dynamics``) and ``independent`` (check_plant_dynamics.py's model, every 5th
period). Printed per payload and axis: RMS and peak force and their differences, with the nominal ID
call of the run. Writes bench/results/plant_vs_nominal.json.
"""

from __future__ import annotations

import numpy as np

from _common import bench_parser, bench_settings, bench_trajectory, id_call_us, write_result
from check_plant_dynamics import IndependentModel
from pantograph_control.core.dynamics import NominalModel
from pantograph_control.core.settings import nominal_masses_from
from pantograph_sim.plant import Plant

KP_N_M, KD_N_S_M = 1.0e6, 2.0e4


def independent_force(model, q, qd, qdd, h=1e-6):
    """f = M qdd + (Mdot qd - 1/2 d(qd^T M qd)/dq) + g from the independent model [N]."""
    M, g = model.mass_matrix_and_gravity(q)
    # dM/dt = dM along qd, then dM/dq_i along each axis (central differences)
    Mdot, *dM = [(model.mass_matrix_and_gravity(q + h * d)[0] - model.mass_matrix_and_gravity(q - h * d)[0]) / (2 * h)
                 for d in (qd, *np.eye(3))]
    return M @ qdd + Mdot @ qd - np.array([0.5 * qd @ dMi @ qd for dMi in dM]) + g


def study(payload_kg: float, mass_source: str | None, stride: int = 5) -> dict:
    settings = bench_settings()
    masses = settings.nominal_masses
    if mass_source is not None:
        masses = nominal_masses_from({"mass_source": mass_source}, settings.geometry, settings.mechanism)
    nominal = NominalModel(masses, a=settings.geometry.a_m, b=settings.geometry.b_m, payload=payload_kg)
    trajectory = bench_trajectory("sine_20", settings)
    period = settings.rates.control_period_s
    times = np.arange(0.0, trajectory.end_time_s + 0.5 * period, period)
    q_des, qd_des, qdd_des = trajectory.sample_many(times)
    n = len(times)
    q, qd, f = np.zeros((3, n, 3))
    with Plant(settings, payload_kg=payload_kg) as plant:
        plant.reset(q_des[0])
        for k in range(n):
            q[k], qd[k] = plant.true_state()
            if k == n - 1:
                break
            f[k] = (nominal.inverse_dynamics(q_des[k], qd_des[k], qdd_des[k]) + KP_N_M * (q_des[k] - q[k])
                    + KD_N_S_M * (qd_des[k] - qd[k]))
            plant.step(f[k])
        closure = plant.closure_error_m()
    q_mid = 0.5 * (q[1:] + q[:-1])
    qd_mid = 0.5 * (qd[1:] + qd[:-1])
    qdd = (qd[1:] - qd[:-1]) / period
    f_pyb = f[:-1]
    f_nom = np.array([nominal.inverse_dynamics(a, b, c) for a, b, c in zip(q_mid, qd_mid, qdd)])
    model = IndependentModel(settings.geometry, settings.mechanism, payload_kg)
    idx = np.arange(0, len(f_pyb), stride)
    f_ind = np.array([independent_force(model, q_mid[i], qd_mid[i], qdd[i]) for i in idx])

    def rms(x):
        return np.sqrt(np.mean(x**2, axis=0))

    return {
        "payload_kg": payload_kg,
        "nominal_masses_kg": {k: getattr(masses, k) for k in ("A_kg", "A1_kg", "B_kg", "D_kg", "E_kg")},
        "samples": len(f_pyb),
        "max_tracking_error_m": np.abs(q_des - q).max(axis=0).tolist(),
        "rms_force_N": rms(f_pyb).tolist(),
        "peak_force_N": np.abs(f_pyb).max(axis=0).tolist(),
        "rms_diff_nominal_N": rms(f_pyb - f_nom).tolist(),
        "peak_diff_nominal_N": np.abs(f_pyb - f_nom).max(axis=0).tolist(),
        "rms_diff_independent_N": rms(f_pyb[idx] - f_ind).tolist(),
        "peak_diff_independent_N": np.abs(f_pyb[idx] - f_ind).max(axis=0).tolist(),
        "final_closure_error_m": closure,
        "start_force_pybullet_N": f_pyb[0].tolist(),
        "start_force_nominal_N": f_nom[0].tolist(),
    }


def main(argv=None) -> int:
    parser = bench_parser(__doc__, "plant_vs_nominal.json")
    parser.add_argument("--payload", type=float, nargs="+", default=[0.0, 4.0])
    parser.add_argument("--mass-source", choices=["table1", "mechanism"], default=None,
                        help="nominal masses (default: nominal.mass_source of the config)")
    args = parser.parse_args(argv)
    id_us = id_call_us()
    rows = [study(p, args.mass_source) for p in args.payload]
    axes = "xyz"
    for r in rows:
        print(f"\npayload {r['payload_kg']} kg, sine_20 ({r['samples']} periods), "
              f"nominal masses {r['nominal_masses_kg']}")
        print(f"  max slider tracking error [um]: {', '.join(f'{1e6 * v:.1f}' for v in r['max_tracking_error_m'])}")
        print(f"  {'axis':>4} {'RMS f':>9} {'peak f':>9} {'RMS d nom':>10} {'peak d nom':>10} {'RMS d ind':>10} "
              f"{'peak d ind':>10}   [N]")
        for i, a in enumerate(axes):
            print(f"  {a:>4} {r['rms_force_N'][i]:9.2f} {r['peak_force_N'][i]:9.2f} {r['rms_diff_nominal_N'][i]:10.2f} "
                  f"{r['peak_diff_nominal_N'][i]:10.2f} {r['rms_diff_independent_N'][i]:10.3f} "
                  f"{r['peak_diff_independent_N'][i]:10.3f}")
    print(f"\nnominal ID call {id_us:.2f} us")
    write_result(args.out, {"mass_source": args.mass_source or "config", "nominal_id_call_us": id_us, "runs": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
