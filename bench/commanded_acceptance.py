"""Thread CPU of accepting the study's commanded motions: what the trajectory node's callback spends.

Per command of :mod:`pantograph_control.tools.study.commanded`: building the ``commanded`` trajectory and
checking its whole plan against the workspace and ``motion.*``, median thread CPU and in nominal ID calls
of the run. Writes ``bench/results/commanded_acceptance.json``.
"""

from __future__ import annotations

from _common import bench_parser, bench_settings, id_call_us, median_thread_cpu_ns, write_result
from pantograph_control.tools.study.commanded import COMMANDS, commanded_motion


def acceptance_s(settings, command: str, repeats: int = 21) -> float:
    """Median thread CPU time of building the trajectory and accepting ``command`` [s]."""
    return median_thread_cpu_ns(lambda: commanded_motion(settings, command), repeats) * 1e-9


def main(argv=None) -> dict:
    args = bench_parser(__doc__, "commanded_acceptance.json").parse_args(argv)
    settings = bench_settings()
    id_call_s = id_call_us(6000) * 1e-6
    report = {"nominal_id_call_us": id_call_s * 1e6,
              "limits": {"max_speed_m_s": settings.motion.max_speed_m_s,
                         "max_acceleration_m_s2": settings.motion.max_acceleration_m_s2},
              "acceptance": {}}
    for command in COMMANDS:
        cpu_s = acceptance_s(settings, command)
        report["acceptance"][command] = {"thread_cpu_ms": cpu_s * 1e3, "id_calls": cpu_s / id_call_s}
        print(f"accepting {command}: {cpu_s * 1e3:.3f} ms thread CPU = {cpu_s / id_call_s:.0f} ID calls")
    print(f"nominal inverse dynamics {id_call_s * 1e6:.2f} us/call")
    write_result(args.out, report)
    return report


if __name__ == "__main__":
    main()
