"""``pantograph_launch --check``: does real time hold on this machine, in which layout, at which rate? The hot
path timed (:mod:`.selfcheck_timing`) for both layouts at each of :data:`RATES_HZ`, the rule of :func:`decide`
(docs/ros_interface.md, "pantograph_launch --check"); the first candidate that holds is the verdict."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from pantograph_control.core.parameter_file import find_share_file
from pantograph_control.tools import selfcheck_timing as timing
from pantograph_control.tools.selfcheck_timing import LAYOUTS
from pantograph_control.tools.realtime_overlays import overlay_path

#: A rate holds when the median of each loop thread's CPU per tick is below this fraction of the period,
HOLD_FRACTION = 0.5
#: and its p99 below this one.
TAIL_FRACTION = 1.0
#: "A core free": the share of the wall time the check's thread got while it timed the ticks.
MIN_CORE_SHARE = 0.8
#: The budget of the composed tick on a good machine: a fraction of the period, and in ID calls.
BUDGET_FRACTION = 0.2
BUDGET_ID_CALLS = 35.0
#: Control rates tried, fastest first; each has an overlay per layout (tools.tuning --control-hz).
RATES_HZ = (1000.0, 500.0, 250.0)


@dataclass(frozen=True)
class Candidate:
    """One layout at one rate, as measured: medians and p99 of each loop thread's CPU per tick [ms]
    (``TickCosts.thread_costs``), the round trip of three processes [ms] (None: not measured) and the loop
    delay the rate's gains are designed for [periods]."""

    layout: str
    rate_hz: float
    p50_ms: Mapping[str, float]
    p99_ms: Mapping[str, float]
    round_trip_ms: float | None = None
    design_delay_periods: int = 1

    @property
    def period_ms(self) -> float:
        """Control period [ms]."""
        return 1000.0 / self.rate_hz


@dataclass(frozen=True)
class Decision:
    """What :func:`decide` concluded: each candidate's verdict and reason, and the first that holds."""

    verdicts: dict  # (layout, rate_hz) -> (holds, reason)
    chosen: Candidate | None

    @property
    def holds_1khz(self) -> bool:
        """True when some layout holds 1 kHz."""
        return self.chosen is not None and self.chosen.rate_hz == 1000.0


def _verdict(c: Candidate, core_share: float, cpu_count: int) -> tuple[bool, str]:
    """``(holds, why)`` of one candidate: each thread's median and p99 within the period's fractions, a core
    free (three processes: a third CPU or both medians together within it), the round trip within the
    design delay."""
    limit, tail = HOLD_FRACTION * c.period_ms, TAIL_FRACTION * c.period_ms
    over = [f"{name} median {ms:.3g} ms >= {HOLD_FRACTION:.0%} of {c.period_ms:g} ms"
            for name, ms in c.p50_ms.items() if not ms < limit]
    over += [f"{name} p99 {ms:.3g} ms >= {TAIL_FRACTION:.0%} of {c.period_ms:g} ms"
             for name, ms in c.p99_ms.items() if not ms < tail]
    if over:
        return False, ", ".join(over)
    if cpu_count < 2:
        return False, f"{cpu_count} CPU: no core free beside the loop"
    if core_share < MIN_CORE_SHARE:
        return False, f"no core free: the check's thread got {core_share:.0%} of the wall time (< {MIN_CORE_SHARE:.0%})"
    if c.layout == "processes":
        total = sum(c.p50_ms.values())
        if cpu_count < 3 and not total < limit:
            return False, (f"{cpu_count} CPUs for two loop processes: together median {total:.3g} ms >= "
                           f"{HOLD_FRACTION:.0%} of the period")
        budget = c.design_delay_periods * c.period_ms
        if c.round_trip_ms is None:
            return False, "round trip not measured (no DDS echo)"
        if c.round_trip_ms > budget:
            return False, (f"round trip {c.round_trip_ms:.3g} ms > design delay {c.design_delay_periods} x "
                           f"{c.period_ms:g} ms")
    return True, (f"median {max(c.p50_ms.values()) / c.period_ms:.0%}, p99 {max(c.p99_ms.values()) / c.period_ms:.0%}"
                  " of the period")


def decide(candidates: Sequence[Candidate], core_share: float, cpu_count: int) -> Decision:
    """Apply the rule to every candidate; choose the first that holds in the order of :data:`RATES_HZ`, then
    :data:`LAYOUTS` (composed first at each rate)."""
    verdicts = {(c.layout, c.rate_hz): _verdict(c, core_share, cpu_count) for c in candidates}
    order = sorted(candidates, key=lambda c: (-c.rate_hz, LAYOUTS.index(c.layout)))
    chosen = next((c for c in order if verdicts[(c.layout, c.rate_hz)][0]), None)
    return Decision(verdicts, chosen)


def launch_command(layout: str, rate_hz: float, share=None) -> str:
    """The ``pantograph_launch`` command of ``layout`` at ``rate_hz`` (its overlay layered explicitly below 1 kHz)."""
    composed = " --composed" if layout == "composed" else ""
    if rate_hz == 1000.0:  # pantograph_launch adds the layout's 1 kHz overlay itself
        return f"pantograph_launch{composed}"
    share = share or (lambda relative: str(find_share_file(relative)))
    return (f"pantograph_launch{composed} --no-realtime-gains --params-file {share('config/pantograph.yaml')} "
            f"--params-file {share(overlay_path(layout, rate_hz))}")


@dataclass
class Measurement:
    """Everything :func:`measure` timed, in the same process and run."""

    id_call_us: float  # median of the timings before and after each rate's ticks
    ticks: list  # TickCosts per rate
    executor_us: float
    one_way_ms: float | None
    core_share: float
    cpu_count: int
    load_average: tuple
    design_delays: dict  # (layout, rate_hz) -> d of its overlay [periods]

    def candidates(self) -> list[Candidate]:
        """Each layout at each rate as :func:`decide` takes it."""
        out = []
        for costs in self.ticks:
            for layout in LAYOUTS:
                threads = costs.thread_costs(layout, self.executor_us * 1e3)
                p50 = {name: float(np.median(v)) * 1e-6 for name, v in threads.items()}
                p99 = {name: float(np.percentile(v, 99)) * 1e-6 for name, v in threads.items()}
                round_trip = None
                if layout == "processes" and self.one_way_ms is not None:
                    round_trip = 2.0 * self.one_way_ms + float(np.median(threads["controller"])) * 1e-6
                out.append(Candidate(layout, costs.rate_hz, p50, p99, round_trip,
                                     self.design_delays[layout, costs.rate_hz]))
        return out


def measure(seconds: float = 10.0) -> Measurement:
    """Time the hot path for about ``seconds`` of CPU in all."""
    echo = timing.start_echo()
    try:
        settings = {(layout, rate): timing.overlay_settings(layout, rate) for rate in RATES_HZ for layout in LAYOUTS}
        id_us, ticks = [], []
        with timing.loop_publishers() as publishers:
            for rate in RATES_HZ:  # the unit timed beside each rate's ticks: the CPU's clock may change meanwhile
                id_us.append(timing.nominal_id_call_us(0.015 * seconds))
                ticks.append(timing.time_ticks(settings["composed", rate], 0.18 * seconds, publishers))
            id_us.append(timing.nominal_id_call_us(0.015 * seconds))
        executor_us = timing.executor_overhead_us(0.1 * seconds)
        one_way = timing.ping_pong_one_way_ms(0.1 * seconds)
    finally:
        echo.stop()
    wall = sum(t.wall_ns for t in ticks)
    share = sum(t.cpu_ns for t in ticks) / wall if wall else 0.0
    return Measurement(float(np.median(id_us)), ticks, executor_us, one_way, min(share, 1.0), os.cpu_count() or 1,
                       os.getloadavg(), {key: s.realtime.design_delay_periods for key, s in settings.items()})


def format_report(m: Measurement, decision: Decision) -> str:
    """The table, the verdict and the command to run."""
    fifo = timing.fifo_permitted()
    one_way = "not measured" if m.one_way_ms is None else f"{m.one_way_ms:.3f} ms"
    lines = [
        f"pantograph_launch --check: {m.cpu_count} CPUs, load {' '.join(f'{x:.2f}' for x in m.load_average)}; "
        f"nominal ID call {m.id_call_us:.2f} us (the unit of the 'ID calls' column)",
        f"core share of the check's thread {m.core_share:.0%}; EventsExecutor per tick {m.executor_us:.0f} us; "
        f"DDS one way {one_way}",
        f"rule: holds when each loop thread's CPU per tick has a median < {HOLD_FRACTION:.0%} and a p99 < "
        f"{TAIL_FRACTION:.0%} of the period and a core is free "
        f"(>= 2 CPUs, core share >= {MIN_CORE_SHARE:.0%}); budget on a good machine: composed <= "
        f"{BUDGET_FRACTION:.0%} of the period and <= {BUDGET_ID_CALLS:g} ID calls",
        "",
        f"{'layout':22s} {'rate':>7s} {'cost p50 / p99 [us]':>21s} {'ID calls p99':>13s} {'p99 % of period':>16s}",
    ]
    for c in m.candidates():  # by rate, then layout
        for name, p50_ms in c.p50_ms.items():
            p50, p99 = p50_ms * 1e3, c.p99_ms[name] * 1e3
            label = c.layout if name == c.layout else f"{c.layout}: {name}"
            lines.append(f"{label:22s} {c.rate_hz:5.0f} Hz {p50:9.0f} / {p99:9.0f} {p99 / m.id_call_us:13.0f} "
                         f"{p99 * 1e-3 / c.period_ms:15.0%}")
        holds, why = decision.verdicts[(c.layout, c.rate_hz)]
        extra = "" if c.round_trip_ms is None else f"; round trip {c.round_trip_ms:.2f} ms"
        lines.append(f"{'':22s} {'':7s} -> {'yes' if holds else 'no'}: {why}{extra}")
    lines.append("")
    lines.append("composed 1 kHz tick, p50 per part [us / ID calls]: " + ", ".join(
        f"{name} {np.median(v) * 1e-3:.0f} / {np.median(v) * 1e-3 / m.id_call_us:.1f}"
        for name, v in m.ticks[0].parts.items()))
    chosen = decision.chosen
    if chosen is None:
        lines += ["verdict: real time does not hold on this machine now, not even at 250 Hz: the loop would degrade "
                  "(brake, unanswered states). Run in lockstep, or free the machine and check again.",
                  "run: pantograph_launch --clock-mode lockstep"]
    else:
        what = "1 kHz holds" if chosen.rate_hz == 1000.0 else "1 kHz does not hold"
        layout = "composed (one process)" if chosen.layout == "composed" else "three processes"
        lines += [f"verdict: {what}; use {layout} at {chosen.rate_hz:g} Hz, overlay "
                  f"{overlay_path(chosen.layout, chosen.rate_hz)}",
                  f"run: {launch_command(chosen.layout, chosen.rate_hz)}"]
    lines.append("real-time scheduling: " + (
        "permitted here: add --params-file " + str(find_share_file("config/realtime_scheduling.yaml"))
        + " (SCHED_FIFO 50 for the loop thread, locked memory; docs/ros_interface.md)" if fifo is None
        else f"not permitted ({fifo}); normal scheduling (docs/ros_interface.md, 'Real-time scheduling')"))
    return "\n".join(lines)


def run_check(seconds: float = 10.0) -> int:
    """``pantograph_launch --check``: time for about ``seconds`` and print the report; exit 0 if some layout holds
    1 kHz, 1 if none, 2 if the hot path could not be timed."""
    try:
        m = measure(seconds)
    except Exception as exc:  # noqa: BLE001 - a check that cannot run says why and fails
        print(f"pantograph_launch --check: could not time the hot path: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    decision = decide(m.candidates(), m.core_share, m.cpu_count)
    print(format_report(m, decision), flush=True)
    return 0 if decision.holds_1khz else 1


if __name__ == "__main__":
    from pantograph_control.tools import launcher

    sys.exit(launcher.main(["--check", *sys.argv[1:]]))
