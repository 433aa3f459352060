"""``pantograph_launch --check`` (tools/selfcheck.py): the decision rule on made-up costs, and the real check's output."""

import os
import re
import subprocess
import sys

import pytest

from pantograph_control.core.parameter_file import find_share_file
from pantograph_control.tools.selfcheck import LAYOUTS, RATES_HZ, Candidate, decide, launch_command
from pantograph_control.tools.tuning import overlay_path


def _candidates(composed_ms, plant_ms, controller_ms, round_trip_ms=2.0, delays=None, tail=1.5):
    """Made-up median costs [ms] per rate (the same ms at every rate unless a dict by rate is given), p99 = tail x."""
    def at(value, rate):
        return value[rate] if isinstance(value, dict) else value

    def costs(**medians):
        return medians, {name: tail * ms for name, ms in medians.items()}

    delays = delays or {1000.0: 8, 500.0: 4, 250.0: 2}
    out = []
    for rate in RATES_HZ:
        out.append(Candidate("composed", rate, *costs(composed=at(composed_ms, rate))))
        out.append(Candidate("processes", rate, *costs(plant=at(plant_ms, rate), controller=at(controller_ms, rate)),
                             at(round_trip_ms, rate), delays[rate]))
    return out


def test_a_composed_tick_with_a_median_within_half_the_period_holds_1khz():
    decision = decide(_candidates(0.45, 0.5, 0.4), core_share=0.95, cpu_count=2)
    assert decision.holds_1khz
    assert (decision.chosen.layout, decision.chosen.rate_hz) == ("composed", 1000.0)


def test_the_limits_are_strict_and_a_slower_machine_gets_a_lower_rate():
    # A median of 0.5 ms at 1 kHz is 50 %: not below the limit; 0.9 ms at 500 Hz is 45 %: holds.
    decision = decide(_candidates({1000.0: 0.5, 500.0: 0.9, 250.0: 1.3}, 0.9, 0.7), core_share=0.95, cpu_count=2)
    assert not decision.holds_1khz
    assert (decision.chosen.layout, decision.chosen.rate_hz) == ("composed", 500.0)
    holds, why = decision.verdicts[("composed", 1000.0)]
    assert not holds and "median" in why and "50%" in why
    # A tail beyond one period fails too, whatever the median: the plant would catch up at every p99 tick.
    tail = decide(_candidates(0.3, 0.9, 0.7, tail=3.4), core_share=0.95, cpu_count=2)
    holds, why = tail.verdicts[("composed", 1000.0)]
    assert not holds and "p99" in why and "100%" in why


def test_three_processes_need_a_third_cpu_or_to_fit_together_and_a_round_trip_within_the_design_delay():
    candidates = _candidates(0.8, 0.3, 0.25, round_trip_ms=2.0)  # composed fails at 1 kHz
    on_two = decide(candidates, core_share=0.95, cpu_count=2)
    assert not on_two.verdicts[("processes", 1000.0)][0]  # medians 0.55 ms together on one core
    on_four = decide(candidates, core_share=0.95, cpu_count=4)
    assert on_four.holds_1khz and on_four.chosen.layout == "processes"
    late = decide(_candidates(0.8, 0.3, 0.25, round_trip_ms=9.0), core_share=0.95, cpu_count=4)
    holds, why = late.verdicts[("processes", 1000.0)]
    assert not holds and "round trip" in why
    unmeasured = decide(_candidates(0.8, 0.3, 0.25, round_trip_ms=None), core_share=0.95, cpu_count=4)
    assert not unmeasured.verdicts[("processes", 1000.0)][0]


@pytest.mark.parametrize("core_share, cpu_count", [(0.3, 2), (0.95, 1)])
def test_no_core_free_holds_nothing(core_share, cpu_count):
    decision = decide(_candidates(0.1, 0.1, 0.1), core_share=core_share, cpu_count=cpu_count)
    assert decision.chosen is None and not decision.holds_1khz
    assert not any(holds for holds, _ in decision.verdicts.values())


def test_every_layout_and_rate_has_its_overlay_and_command():
    for layout in LAYOUTS:
        for rate in RATES_HZ:
            assert find_share_file(overlay_path(layout, rate)).is_file()
    assert launch_command("composed", 1000.0) == "pantograph_launch --composed"
    assert launch_command("processes", 1000.0) == "pantograph_launch"
    command = launch_command("composed", 500.0, share=lambda path: path)
    assert command == ("pantograph_launch --composed --no-realtime-gains --params-file config/pantograph.yaml "
                       "--params-file config/realtime_composed_500hz.yaml")


def test_the_real_check_prints_a_row_per_layout_and_rate_a_verdict_and_a_command():
    """Structure only: the figures depend on the machine and its load."""
    result = subprocess.run([sys.executable, "-m", "pantograph_control.tools.launcher", "--check", "--check-seconds",
                             "0.5"], capture_output=True, text=True, timeout=120, env=dict(os.environ))
    out = result.stdout
    assert result.returncode in (0, 1), result.stderr
    assert re.search(r"nominal ID call \d+\.\d+ us", out), out
    for layout, threads in (("composed", ("composed",)), ("processes", ("processes: plant", "processes: controller"))):
        for rate in RATES_HZ:
            for label in threads:
                assert re.search(rf"^{label}\s+{rate:.0f} Hz\s+\d+ /\s+\d+\s+\d+\s+\d+%", out, re.M), (label, rate, out)
    assert len(re.findall(r"-> (yes|no): ", out)) == len(LAYOUTS) * len(RATES_HZ)
    verdict = re.search(r"^verdict: (.*)$", out, re.M).group(1)
    assert verdict.startswith("1 kHz holds") == (result.returncode == 0)
    assert re.search(r"^run: pantograph_launch", out, re.M)
    assert re.search(r"^real-time scheduling: (permitted|not permitted)", out, re.M)


def test_the_module_runs_the_check_through_the_launcher():
    result = subprocess.run([sys.executable, "-m", "pantograph_control.tools.selfcheck", "--check-seconds", "0"],
                            capture_output=True, text=True, timeout=120, env=dict(os.environ))
    assert result.returncode == 2 and "--check-seconds must be > 0" in result.stderr, result


def test_bad_check_or_rate_options_are_refused():
    from pantograph_control.tools import launcher, tuning

    with pytest.raises(SystemExit) as stop:
        launcher.main(["--check", "--check-seconds", "0"])
    assert stop.value.code == 2
    with pytest.raises(SystemExit) as stop:  # 2 kHz physics is no integer multiple of 300 Hz
        tuning.main(["--control-hz", "300", "--layout", "composed", "--write-overlay", os.devnull])
    assert stop.value.code == 2
