"""The controller node's rules without ROS: stale states, lockstep waits and repeats, degraded loop, brake warm-up."""

from __future__ import annotations

import numpy as np
import pytest

from pantograph_control.core.control_loop import RELEASE_WARMUP_S, ControlLoop, ReleaseWarmup, build_controller_config
from pantograph_control.core.setpoints import SetpointWindow
from pantograph_control.core.settings import Settings
from pantograph_control.core.supervisor import REPEAT, STALE, ControllerSupervisor, degraded_reason
from pantograph_control.nodes.parameters import load_defaults

MS = 1_000_000  # ns
Q0 = np.array([0.1487, 0.0031, 0.0])
ZERO = np.zeros(3)
TIMEOUT_NS = int(load_defaults().get("state_timeout_s", 0.05) * 1e9)


def _still_window(n: int) -> SetpointWindow:
    return SetpointWindow(np.arange(n) * MS, np.tile(Q0, (n, 1)), np.zeros((n, 3)), np.zeros((n, 3)))


def _supervisor(lockstep: bool, warnings=None) -> ControllerSupervisor:
    loop = ControlLoop(build_controller_config(Settings.from_document(load_defaults())),
                       hold_when_uncovered=not lockstep)
    return ControllerSupervisor(loop, lockstep, warn=None if warnings is None else warnings.append)


# ---------------------------------------------------------------- real time: stale states
def test_stale_states_stop_commanding_and_suspend_the_loop_once_warned():
    warnings = []
    sup = _supervisor(lockstep=False, warnings=warnings)
    assert sup.stale(0) and sup.status == "waiting for joint states"
    sup.window(_still_window(1000))
    sup.realtime_state(10 * MS, Q0, ZERO, arrival_ns=10 * MS, braked=False)
    assert not sup.stale(10 * MS + TIMEOUT_NS)  # exactly the timeout: still fresh
    answer = sup.answer_newest()
    assert answer.command_stamp_ns == answer.tick_ns == 10 * MS and sup.status == "tracking"
    assert sup.loop.last_force_N is not None
    for late in (1, 2, 3):
        assert sup.stale(10 * MS + TIMEOUT_NS + late)
    assert sup.status == STALE and sup.counters["stale_ticks"] == 3 and len(warnings) == 1
    assert sup.loop.last_force_N is None  # suspended: the next tick starts cold, nothing wound up
    # Fresh states resume the commanding, with the setpoint of a timer tick's time if given.
    sup.realtime_state(100 * MS, Q0, ZERO, arrival_ns=100 * MS, braked=False)
    assert not sup.stale(100 * MS)
    answer = sup.answer_newest(tick_ns=101 * MS)
    assert (answer.command_stamp_ns, answer.tick_ns) == (100 * MS, 101 * MS)
    assert sup.counters["commands"] == 2


def test_realtime_without_a_setpoint_says_why_and_counts_it():
    sup = _supervisor(lockstep=False)
    sup.realtime_state(0, Q0, ZERO, arrival_ns=0, braked=False)
    assert sup.answer_newest() is None
    assert sup.status == "waiting for a trajectory" and sup.counters["no_setpoint_ticks"] == 1


# ---------------------------------------------------------------- lockstep
def test_lockstep_state_waits_for_its_window_and_a_repeated_state_gets_the_cached_answer():
    sup = _supervisor(lockstep=True)
    assert sup.lockstep_state(0, Q0, ZERO) is None
    assert sup.status == "waiting for a setpoint covering the state's time"
    answer = sup.window(_still_window(100))  # the window answers the waiting state
    assert answer.command_stamp_ns == 0 and sup.counters["commands"] == 1
    assert sup.window(_still_window(100)) is None  # nothing waits any more
    assert sup.lockstep_state(0, Q0, ZERO) is REPEAT and sup.counters["repeats"] == 1
    assert sup.lockstep_state(MS, Q0, ZERO).command_stamp_ns == MS
    assert sup.lockstep_state(0, Q0, ZERO) is None  # older than the last answer: ignored
    assert sup.counters["commands"] == 2 and sup.counters["no_setpoint_ticks"] == 0


# ---------------------------------------------------------------- degraded loop
@pytest.mark.parametrize("values, design_delay, expected", [
    ({}, 1, ""),
    ({"states_answered_fraction": 0.9, "state_to_command_p50_ms": 1.0}, 1, ""),
    ({"states_answered_fraction": 0.5}, 1, "50 % of the states answered"),
    ({"state_to_command_p50_ms": 1.01}, 1, "state-to-command latency p50 1.01 ms"),  # bound d = 1 period
    ({"state_to_command_p50_ms": 1.9}, 2, ""),  # bound 2 periods: a loop delay of 2 at most
    ({"states_answered_fraction": 0.2, "state_to_command_p50_ms": 2.5}, 2,
     "20 % of the states answered, state-to-command latency p50 2.50 ms"),
])
def test_degraded_reason(values, design_delay, expected):
    assert degraded_reason(values, design_delay, MS) == expected


# ---------------------------------------------------------------- brake warm-up
def _drive_braked(sup: ControllerSupervisor, pattern):
    """Feed braked states at ``(stamp_ns, arrival_ns)``, a 5 ms watchdog in between; first answer or None."""
    watchdog_ns = 0
    for stamp_ns, arrival_ns in pattern:
        while watchdog_ns < arrival_ns:  # the watchdog ticks that ran before this state arrived
            sup.stale(watchdog_ns)
            watchdog_ns += 5 * MS
        sup.realtime_state(stamp_ns, Q0, ZERO, arrival_ns, braked=True)
        answer = sup.answer_newest()
        if answer is not None:
            return answer
        assert sup.status in ("plant braked: warming up before asking for the release", STALE)
    return None


def _loaded_pattern(seed: int, burst_s: float, gap_s: float, total_s: float):
    """States in bursts (1-3 ms apart: plant catch-up and lost states), a stale gap after each burst.

    Each state arrives 0-20 ms after its stamp (late), in order.
    """
    rng = np.random.default_rng(seed)
    pattern, t, burst_start = [], 0, 0
    while t < total_s * 1e9:
        if t - burst_start >= burst_s * 1e9:
            t += int(gap_s * 1e9)
            burst_start = t
        pattern.append((t, t + int(rng.uniform(0, 20) * MS)))
        t += int(rng.integers(1, 4)) * MS
    arrivals = np.maximum.accumulate([a for _, a in pattern])  # a queue delivers in order
    return [(s, int(a)) for (s, _), a in zip(pattern, arrivals)]


def test_release_happens_under_a_loaded_pattern_of_late_and_stale_states():
    """Bursts of 150 ms with an 80 ms stale gap after each: a warm-up that restarted at every suspension
    (the stale gaps come more often than every RELEASE_WARMUP_S) would keep the robot braked forever."""
    burst_s, gap_s = 0.15, 0.08  # with up to 20 ms of lateness every gap is still > state_timeout_s
    assert burst_s < RELEASE_WARMUP_S and (gap_s - 0.02) * 1e9 > TIMEOUT_NS
    sup = _supervisor(lockstep=False)
    sup.window(SetpointWindow(np.arange(3000) * MS, np.tile(Q0, (3000, 1)), np.zeros((3000, 3)),
                              np.zeros((3000, 3))))
    answer = _drive_braked(sup, _loaded_pattern(0, burst_s, gap_s, total_s=2.5))
    assert sup.counters["stale_ticks"] > 0  # the gaps were seen as stale and suspended the loop
    assert answer is not None, "the warm-up never completed: the robot stays braked under load"
    # Kept up for RELEASE_WARMUP_S of plant time over two bursts: released in the second one.
    assert RELEASE_WARMUP_S * 1e9 < answer.command_stamp_ns < 2 * (burst_s + gap_s) * 1e9
    # The first command to the braked plant is the holding force at the braked robot.
    gravity = sup.loop.config.stack.model.gravity(Q0)
    assert np.abs(answer.output.force_N - gravity).max() < 1.0


def test_no_release_to_a_loop_that_never_keeps_up():
    """States 60 ms apart (every gap stale): no stretch of kept-up plant time, so the brake stays."""
    sup = _supervisor(lockstep=False)
    sup.window(SetpointWindow(np.arange(3000) * MS, np.tile(Q0, (3000, 1)), np.zeros((3000, 3)),
                              np.zeros((3000, 3))))
    pattern = [(k * 60 * MS, k * 60 * MS + 2 * MS) for k in range(40)]
    assert _drive_braked(sup, pattern) is None


def test_release_warmup_counts_kept_up_plant_time_and_restarts_after_a_release():
    warmup = ReleaseWarmup(200 * MS)
    assert not warmup.braked_state(0, 50 * MS)
    assert not warmup.braked_state(100 * MS, 50 * MS)  # a 100 ms gap: not kept up, not counted
    assert warmup.progress_ns == 0
    done = [warmup.braked_state(t * MS, 50 * MS) for t in range(110, 301, 10)]  # 100 -> 300 ms: kept up
    assert warmup.progress_ns == 200 * MS and done[-1] and not any(done[:-1])
    warmup.reset()  # the plant was released
    assert warmup.progress_ns == 0 and not warmup.done
    warmup.braked_state(0, 50 * MS)
    warmup.braked_state(40 * MS, 50 * MS)
    warmup.pause()  # stale: paused, kept
    warmup.braked_state(45 * MS, 50 * MS)
    assert warmup.progress_ns == 40 * MS
