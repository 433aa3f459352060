"""Overload: tick cost, the overload verdict, the measured loop delay and the delay's gain schedule (fake clocks)."""

from pathlib import Path

import pytest

from ros_harness import ros_context, ros_domain  # noqa: F401 - fixtures of the node test below
from pantograph_control.core.schema import ConfigError
from pantograph_control.core.parameter_file import find_share_file
from pantograph_control.core.settings import Settings
from pantograph_control.core.gain_schedule import (
    DelayGainSchedule,
    GainScheduler,
    LoopDelayMonitor,
    load_delay_schedule,
    scheduled_settings,
)
from pantograph_control.core.loop_health import (
    OVERLOAD_ADVICE,
    OverloadMonitor,
    TickCost,
    nominal_id_call_ns,
    overload_message,
)

MS = 1_000_000
T = MS  # 1 kHz


# ------------------------------------------------------------------ tick cost
def test_tick_cost_reports_us_id_calls_and_share_of_the_period():
    cost = TickCost(T, id_call_ns=5_000.0)
    for cpu in [100_000] * 98 + [400_000, 900_000]:
        cost.add(cpu)
    r = cost.report()
    assert r["tick_cpu_p50_us"] == 100.0 and r["tick_cpu_p50_id_calls"] == 20.0
    assert r["tick_cpu_p99_us"] == 400.0 and r["tick_cpu_max_us"] == 900.0 and r["tick_cpu_max_id_calls"] == 180.0
    assert r["tick_cpu_period_fraction"] == 0.1 and r["nominal_id_call_us"] == 5.0
    assert "tick_cpu_p50_us" not in cost.report()  # reset by the report


def test_the_nominal_id_call_is_timed_once_per_process():
    first = nominal_id_call_ns()
    assert 0.0 < first < 1e6 and nominal_id_call_ns() == first


def test_bad_tick_cost_arguments_are_refused():
    with pytest.raises(ValueError, match="positive"):
        TickCost(0, 5_000.0)


# ------------------------------------------------------------- overload verdict
def _run(monitor, start_ns, seconds, cpu_ns=100_000, late_ns=0, skipped=0):
    """Feed 1 kHz ticks (and one answered state each, ``skipped`` unanswered before it) for ``seconds``."""
    events = []
    for k in range(int(seconds * 1000)):
        now = start_ns + k * T
        for event in (monitor.tick(now, cpu_ns, late_ns), monitor.states(now, 1, skipped)):
            if event is not None:
                events.append((now, event))
    return start_ns + int(seconds * 1000) * T, events


def test_an_overload_is_said_once_within_a_second_and_its_recovery_once_after_the_hold():
    monitor = OverloadMonitor(T, 5_000.0, overrun_fraction=0.2, unanswered_fraction=0.25, recovery_s=3.0)
    now, events = _run(monitor, 0, 2.0)
    assert events == [] and not monitor.overloaded
    load_at = now
    now, events = _run(monitor, now, 2.0, cpu_ns=1_500_000)  # every tick 1.5 ms of CPU
    assert len(events) == 1, "one ERROR, not one per tick"
    at, event = events[0]
    assert event.overloaded and at - load_at <= 1.1e9
    # at 0.2 s into the load: 70 % of the window at 0.1 ms, 30 % at 1.5 ms
    assert event.tick_cpu_us == pytest.approx(520.0, abs=2.0) and event.tick_cpu_p99_us == 1500.0
    assert event.tick_id_calls == pytest.approx(104.0, abs=0.5) and event.overrun_fraction > 0.2
    gone_at = now
    now, events = _run(monitor, now, 5.0)
    assert len(events) == 1 and not events[0][1].overloaded
    assert 3.0e9 <= events[0][0] - gone_at <= 4.1e9  # the hold after the load left the 1 s window
    now, events = _run(monitor, now, 2.0, late_ns=2 * T)  # a relapse: late ticks
    assert [e.overloaded for _, e in events] == [True] and monitor.episodes == 2


def test_unanswered_states_overload_the_controller():
    monitor = OverloadMonitor(T, 5_000.0, overrun_fraction=0.2, unanswered_fraction=0.25, recovery_s=3.0)
    _, events = _run(monitor, 0, 3.0, skipped=1)  # one state in two unanswered
    assert len(events) == 1 and events[0][1].unanswered_fraction == 0.5
    assert monitor.report()["overloaded"] == "yes"


def test_a_loop_that_stalls_outright_is_overloaded_at_its_next_tick():
    monitor = OverloadMonitor(T, 5_000.0, 0.2, 0.25, 3.0)
    now, _ = _run(monitor, 0, 1.5)
    event = monitor.tick(now + 3_000 * MS, 100_000, lateness_ns=3_000 * MS)  # 3 s without a tick
    event = event or monitor.tick(now + 3_100 * MS, 100_000, lateness_ns=2 * T)
    assert event is not None and event.overloaded and event.rate_hz < 10


def test_the_overload_line_gives_the_cost_the_rate_and_what_to_do():
    monitor = OverloadMonitor(T, 5_000.0, 0.2, 0.25, 3.0)
    _, events = _run(monitor, 0, 2.0, cpu_ns=1_200_000)
    text = overload_message(events[0][1], T)
    for part in (" us of CPU on average", " nominal ID calls", "p99 1200 us", "rate held", "Hz of 1000", "states unanswered",
                 OVERLOAD_ADVICE, "--composed", "rates.control_hz"):
        assert part in text
    assert overload_message(monitor.last.__class__(**{**monitor.last.__dict__, "overloaded": False}), T).startswith(
        "recovered")


@pytest.mark.parametrize("kwargs", [dict(overrun_fraction=1.5), dict(unanswered_fraction=-0.1), dict(recovery_s=-1)])
def test_bad_overload_thresholds_are_refused(kwargs):
    arguments = dict(period_ns=T, id_call_ns=5_000.0, overrun_fraction=0.2, unanswered_fraction=0.25, recovery_s=3.0)
    with pytest.raises(ValueError):
        OverloadMonitor(**{**arguments, **kwargs})


# -------------------------------------------------------------- the loop delay
def test_the_loop_delay_is_the_gap_plus_the_periods_before_the_answer_acts():
    monitor = LoopDelayMonitor(T)
    assert monitor.answer(0, 0) is None  # the first answer has no previous one
    assert monitor.answer(T, 0) == 1  # composed, every state answered: the lockstep loop
    assert monitor.answer(4 * T, 0) == 3  # two states unanswered: the command of t = T drove 3 periods
    assert monitor.answer(5 * T, 1) == 2  # three processes: acts from the next plant tick
    assert monitor.answer(6 * T, 3) == 4
    assert monitor.answer(5 * T, 0) is None and monitor.answer(7 * T, 0) == 1  # an older stamp changes nothing
    assert monitor.answer(200 * T, 0) is None  # a restart after a long gap measures nothing


def test_the_p90_moves_every_100_ms_over_the_last_second():
    monitor = LoopDelayMonitor(T)
    for k in range(1500):
        monitor.answer(k * T, 0 if k < 1200 else 3)  # d = 1, then 4 for 0.3 s
    assert monitor.p90 == 4 and monitor.recent_median() == 4
    assert monitor.report() == {"loop_delay_p90_periods": 4, "loop_delay_max_periods": 4}


# ---------------------------------------------------------------- the scheduler
def test_the_scheduler_goes_up_at_once_and_down_only_after_the_hold():
    s = GainScheduler(base=1, delays=range(1, 9), recovery_s=5.0)
    assert s.update(0, 1) is None
    assert s.update(100 * MS, 1, 6) == 6  # the recent median alone takes it up
    assert s.update(200 * MS, 9) == 8  # beyond the schedule: its largest delay
    assert s.update(300 * MS, 3) is None and s.current == 8
    assert s.update(3_000 * MS, 4) is None
    assert s.update(5_299 * MS, 2) is None
    assert s.update(5_300 * MS, 2) == 4  # 5 s below 8: down to the largest delay seen meanwhile
    assert s.update(5_400 * MS, 1) is None and s.update(10_400 * MS, 1) == 1
    assert s.switches == 4


def test_the_scheduler_never_goes_below_the_files_design_delay():
    s = GainScheduler(base=8, delays=range(1, 9), recovery_s=0.0)
    assert s.delays == [] and s.update(0, 12) is None and s.update(MS, 1) is None and s.current == 8


# ---------------------------------------------------------------- the schedule
def _document():
    from pantograph_control.core.parameter_file import read_parameter_file

    return read_parameter_file(find_share_file("config/pantograph.yaml"))


def test_the_shipped_schedule_has_a_design_for_each_delay_and_slower_gains_for_longer_ones():
    schedule = load_delay_schedule()
    assert sorted(schedule) == list(range(1, 9))
    kp = [schedule[d]["ffopid"].Kp[0] for d in range(1, 9)]
    assert kp == sorted(kp, reverse=True)
    assert schedule[1]["ffopid"] == Settings.from_document(_document()).controller.ffopid  # d = 1: the file's own


def test_scheduled_settings_keep_the_type_and_the_payload_estimation():
    settings = Settings.from_document(_document())
    gains = load_delay_schedule()[4]
    scheduled = scheduled_settings(settings, gains).controller
    assert scheduled.type == settings.controller.type
    assert scheduled.payload_estimation == settings.controller.payload_estimation
    assert scheduled.nric == gains["nric"] and settings.controller.nric != gains["nric"]


@pytest.mark.parametrize("text, match", [
    ("other: 1\n", "non-empty 'schedule:'"),
    ("schedule:\n  - loop_delay_periods: 0\n    controller: {}\n", "integer loop_delay_periods >= 1"),
    ("schedule:\n  - loop_delay_periods: 2\n    controller: {}\n  - loop_delay_periods: 2\n    controller: {}\n",
     "new integer"),
    ("schedule:\n  - loop_delay_periods: 2\n", "no controller"),
    ("schedule:\n  - loop_delay_periods: 2\n    controller: {nric: {k9: 1.0}}\n",
     r"entry 0 \(d = 2\): unknown key\(s\) \['k9'\] in section 'controller.nric'"),
])
def test_a_bad_schedule_file_is_refused_with_its_reason(tmp_path, text, match):
    path = tmp_path / "schedule.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_delay_schedule(path)
    with pytest.raises(ConfigError, match="gain schedule"):
        load_delay_schedule(tmp_path / "missing.yaml")


def test_a_schedule_is_used_only_at_the_rate_it_was_designed_for():
    # Its delays count periods: the 1 kHz designs at 250 Hz would run gains for a quarter of the delay.
    assert sorted(load_delay_schedule(control_hz=1000.0)) == list(range(1, 9))
    with pytest.raises(ConfigError, match="designed for control_hz 1000.0 Hz, the loop runs at 250 Hz"):
        load_delay_schedule(control_hz=250.0)


def test_the_prebuilt_configurations_are_handed_out_by_reference():
    from pantograph_control.core.control_loop import build_controller_config

    built = []

    def build(settings):
        built.append(settings)
        return build_controller_config(settings)

    settings = Settings.from_document(_document())
    schedule = DelayGainSchedule(build, settings, load_delay_schedule(), base=1, hold_s=5.0, period_ns=T)
    assert sorted(schedule.configs) == list(range(1, 9)) and len(built) == 8
    switch = None
    for k in range(20):
        switch = switch or schedule.answer(k * T, 0 if k < 10 else 5)  # the delay becomes 6
    d, config = switch
    assert d == 6 and config is schedule.configs[6] and len(built) == 8  # nothing built in a tick
    assert config.settings.controller.gains("ffopid").Kp[0] < schedule.configs[1].settings.controller.gains("ffopid").Kp[0]
    assert schedule.report()["gain_schedule_delay_periods"] == 6
    again = schedule.rebuild(settings)  # a parameter change: rebuilt outside the tick, the delay kept
    assert schedule.current == 6 and again is schedule.configs[6] and len(built) == 16
    assert schedule.rebuild(settings, base_config=schedule.configs[1]) is schedule.configs[6] and len(built) == 23


# --------------------------------------------------- regenerating the schedule
def test_the_shipped_schedule_is_regenerated_by_the_command_in_its_header(tmp_path):
    """The header's command, for one of its delays (the whole file takes about a minute of CPU)."""
    from pantograph_control.tools.tuning import DELAY_SCHEDULE_COMMAND, main

    shipped = Path(find_share_file("config/delay_schedule.yaml")).read_text()
    assert "#   " + DELAY_SCHEDULE_COMMAND in shipped
    out = tmp_path / "schedule.yaml"
    assert main(["--write-delay-schedule", str(out), "--schedule-delays", "2-2"]) == 0
    header, _, entry = out.read_text().partition("schedule:\n")
    assert shipped.startswith(header + "schedule:\n") and entry.startswith("  - loop_delay_periods: 2\n")
    assert entry in shipped


# -------------------------------------------- the closed loop with a growing delay
@pytest.mark.parametrize("d", [6, 8])
def test_with_the_schedule_a_growing_delay_tracks_within_1_5x_of_its_design_and_without_it_far_worse(d):
    """The loop delay jumps from 1 to ``d`` at 0.3 s (sine_6, the nominal plant, ControlLoop's handover)."""
    from pantograph_control.core.settings import load_settings
    from pantograph_control.tools.schedule_study import run_scheduled, step_delay

    settings, delay = load_settings(), step_delay(1, d, 300)
    designed = run_scheduled(settings, delay, 0.6, schedule=False, design_delay=d).max_error_m
    scheduled = run_scheduled(settings, delay, 0.6)
    lockstep_gains = run_scheduled(settings, delay, 0.6, schedule=False).max_error_m
    assert scheduled.switches and scheduled.switches[0][1] == d and scheduled.switches[0][0] <= 0.31
    assert scheduled.max_error_m <= 1.5 * designed
    assert lockstep_gains > 3.0 * designed


# ------------------------------------------------------- the node's side, the launcher's end
class _Logger:
    def __init__(self):
        self.lines = []

    def error(self, text):
        self.lines.append(("ERROR", text))

    def info(self, text):
        self.lines.append(("INFO", text))


def test_a_node_logs_one_error_line_for_an_overload_and_reports_it(monkeypatch):
    from pantograph_control.nodes import diagnostics

    clock = {"now": 0}
    monkeypatch.setattr(diagnostics.time, "monotonic_ns", lambda: clock["now"])
    logger = _Logger()
    health = diagnostics.LoopHealth(logger, T, overrun_fraction=0.2, recovery_s=3.0)
    for k in range(3000):
        clock["now"] = k * T
        health.lateness_ns = 2 * T if k >= 1000 else 0  # late from 1 s on
        health.tick(50_000)
    assert [level for level, _ in logger.lines] == ["ERROR"]
    assert "OVERLOADED" in logger.lines[0][1] and OVERLOAD_ADVICE in logger.lines[0][1]
    values = health.report()
    assert values["overloaded"] == "yes" and values["tick_cpu_p50_us"] == 50.0 and health.overloaded
    assert health.summary().startswith("OVERLOADED 1 time(s)") and "What to do" not in health.summary()
    assert diagnostics.LoopHealth(logger, 50 * MS).summary() == ""  # cost only


def test_timed_tick_measures_the_thread_cpu_of_a_method():
    from pantograph_control.nodes.diagnostics import timed_tick

    class Node:
        def __init__(self):
            self.health = type("H", (), {"tick": lambda _, cpu: self.cpu.append(cpu)})()
            self.cpu = []

        @timed_tick
        def work(self):
            return sum(i * i for i in range(20000))

    node = Node()
    assert node.work() > 0 and len(node.cpu) == 1 and node.cpu[0] > 0


class _Process:
    def __init__(self, lines):
        self.lines = lines


def test_the_launcher_ends_a_degraded_run_with_exit_code_3_and_the_reason():
    from pantograph_control.core.loop_health import DEGRADED_EXIT_CODE
    from pantograph_control.tools.launcher import run_report

    degraded = _Process(["[INFO] start",
                         "controller_node: run summary: 10 commands; OVERLOADED 1 time(s), 2.0 s in all; "
                         "last: tick 900 us of CPU on average, rate held 12 Hz of 1000",
                         "plant_node: run summary: 3.0 s simulated; brake engaged 1 time(s), released 0; never overloaded"])
    lines, code = run_report([degraded], {"composed": DEGRADED_EXIT_CODE}, "composed", 8.0)
    assert code == DEGRADED_EXIT_CODE == 3
    assert lines[-1].startswith("[pantograph_launch] DEGRADED run (exit code 3): composed")
    assert "controller_node: tick 900 us of CPU on average, rate held 12 Hz" in lines[-1] and OVERLOAD_ADVICE in lines[-1]
    assert any(line.split()[1:3] == ["brake", "engaged"] and "1 time(s), released 0" in line for line in lines)
    lines, code = run_report([_Process(["plant_node: run summary: never overloaded"])], {"plant": 0}, "x", 1.0)
    assert code == 0 and lines[-1] == "[pantograph_launch] run OK: every loop held its rate"
    lines, code = run_report([], {"plant": -9, "controller": DEGRADED_EXIT_CODE}, "x", 1.0)
    assert code == 9 and "DEGRADED" in lines[-1]


def test_the_controller_node_switches_to_the_gains_for_the_delay_it_measures_and_reports_it(ros_context):
    """Composed wiring, callbacks called directly: answers two periods apart (one state in two unanswered)
    measure d = 2, the node hands the prebuilt d = 2 configuration to its loop, and its diagnostics say so."""
    import threading
    from types import SimpleNamespace

    import numpy as np
    from rclpy.parameter import Parameter

    from pantograph_control.core.setpoints import SetpointWindow
    from pantograph_control.nodes.controller_node import ControllerNode

    node = ControllerNode(parameter_overrides=[Parameter("clock_mode", value="realtime")], context=ros_context)
    try:
        applied, diagnostics, warnings = [], [], []
        node.hand_commands_to(lambda stamp_ns, force: applied.append(stamp_ns), threading.RLock())
        node.pub_diag = SimpleNamespace(publish=diagnostics.append)
        node.get_logger().warning = warnings.append  # noqa: the node's logger, captured
        q0 = np.array([0.1487, 0.0031, 0.0])
        n = 200
        node.on_window(SetpointWindow(np.arange(n) * T, np.tile(q0, (n, 1)), np.zeros((n, 3)), np.zeros((n, 3))))
        assert node.schedule is not None and node.schedule.current == 1
        for k in range(0, 20, 2):
            node.on_plant_state(k * T, q0, np.zeros(3), False)
        assert len(applied) == 10 and node.schedule.current == 2 and node.schedule.switches == 1
        assert node.loop._pending is node.schedule.configs[2] or node.loop.config is node.schedule.configs[2]
        node._publish_diagnostics()
        values = {kv.key: kv.value for kv in diagnostics[-1].status[0].values}
        assert values["gain_schedule_delay_periods"] == "2" and values["gain_schedule_switches"] == "1"
        assert float(values["tick_cpu_p50_us"]) > 0 and float(values["tick_cpu_p50_id_calls"]) > 0
        assert values["overloaded"] == "no" and diagnostics[-1].status[0].level != b"\x02"
        degraded, summary = node.run_summary()
        assert not degraded and "9 of 19 states unanswered" in summary and "gains switched 1 time(s)" in summary
    finally:
        node.destroy_node()


def test_a_controller_switch_under_a_measured_delay_keeps_it_and_runs_the_new_controllers_gains_for_it(ros_context):
    """Answers three periods apart measure d = 3; `controller.type` set to nric keeps d = 3 and starts NRIC on the
    schedule's d = 3 gains (bumpless, at the next tick); a gain the user sets then is the d = 1 gain, and the log
    says so. The schedule neither restarts nor switches again while the delay stays."""
    import threading

    import numpy as np
    from rclpy.parameter import Parameter

    from pantograph_control.core.setpoints import SetpointWindow
    from pantograph_control.nodes.controller_node import ControllerNode

    node = ControllerNode(parameter_overrides=[Parameter("clock_mode", value="realtime")], context=ros_context)
    try:
        infos = []
        node.hand_commands_to(lambda stamp_ns, force: None, threading.RLock())
        node.get_logger().info = infos.append  # noqa: the node's logger, captured
        q0 = np.array([0.1487, 0.0031, 0.0])
        n = 400
        node.on_window(SetpointWindow(np.arange(n) * T, np.tile(q0, (n, 1)), np.zeros((n, 3)), np.zeros((n, 3))))
        stamps = iter(range(0, n, 3))
        for k in range(12):
            node.on_plant_state(next(stamps) * T, q0, np.zeros(3), False)
        schedule = node.schedule
        assert schedule.current == 3 and schedule.switches == 1 and node.loop.config.name == "ffopid"
        assert all(result.successful for result in node.set_parameters([Parameter("controller.type", value="nric")]))
        new = node.loop._pending
        assert schedule.current == 3 and new is schedule.configs[3] and new.name == "nric"
        designed = load_delay_schedule()[3]["nric"]
        gains = new.settings.controller.gains()
        assert list(gains.Kp) == list(designed.Kp) and list(gains.k1) == list(designed.k1)
        assert list(gains.Kp) != list(schedule.configs[1].settings.controller.gains().Kp)
        assert "d = 3" in infos[-1] and "are the gains for" not in infos[-1]
        switches = node.loop.switches
        for k in range(12):
            node.on_plant_state(next(stamps) * T, q0, np.zeros(3), False)
        assert node.loop.config is schedule.configs[3] and node.loop.switches == switches + 1  # the handover
        assert schedule.current == 3 and schedule.switches == 1
        k1 = [90.0, 90.0, 90.0]  # the user's gain: the design delay's (d = 1)
        assert node.set_parameters([Parameter("controller.nric.k1", value=k1)])[0].successful
        assert node.loop._pending is schedule.configs[3] and list(schedule.configs[1].settings.controller.gains().k1) == k1
        assert list(node.loop._pending.settings.controller.gains().k1) == list(designed.k1)
        assert "['controller.nric.k1'] are the gains for d = 1" in infos[-1] and "d = 3" in infos[-1]
    finally:
        node.destroy_node()


def test_a_controller_at_a_rate_without_a_schedule_runs_without_one_and_says_why(ros_context):
    from rclpy.parameter import Parameter

    from pantograph_control.nodes.controller_node import ControllerNode

    node = ControllerNode(parameter_overrides=[Parameter("clock_mode", value="realtime"),
                                               Parameter("rates.control_hz", value=250.0)], context=ros_context)
    try:
        assert node.schedule is None
    finally:
        node.destroy_node()


def test_a_command_acts_in_its_states_period_in_process_and_from_the_next_plant_tick_across_processes():
    monitor = LoopDelayMonitor(1_000_000)
    assert monitor.acts_after_periods(2_500_000, handed_over=True) == 0
    assert [monitor.acts_after_periods(age, handed_over=False) for age in (0, 300_000, 1_000_000, 1_000_001,
                                                                          2_500_000)] == [1, 1, 1, 2, 3]
