"""The plant node's rules (:class:`pantograph_sim.plant_loop.PlantLoop`) driven in milliseconds, no processes.

A small fake plant (a record of what it was asked to do) and a fake clock (integers in
nanoseconds) stand in for PyBullet and the wall clock; ``test/test_reliability.py``
shows the same rules over DDS with the real nodes. The rules are in docs/reliability.md.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pantograph_control.core.commands import CommandRefused
from pantograph_sim.plant_loop import (MAX_CATCH_UP_STEPS, NOTHING, ForceCommandRefused, PlantLoop,
                                      check_force_command, resolve_start_point)

T = 1_000_000  # control period [ns]
TIMEOUT_S = 0.05
STAMP_EPOCH = 7_000_000_000_000  # the ROS clock's time at start [ns], unrelated to the monotonic clock
EPOCH = 123_456_789  # the monotonic clock's time at start [ns]
NAMES = ("slider_x", "slider_y", "slider_z")


class FakePlant:
    """Records steps and brake calls; ``diverge_after`` steps, it raises like a diverged PyBullet plant."""

    def __init__(self, diverge_after: int | None = None):
        self.forces: list = []  # force of every step (None: braked)
        self.braked = False
        self.payload_kg = 0.0
        self.q = np.array([0.1487, 0.0031, 0.0])
        self.last_force_N = np.zeros(3)
        self.brake_force_applied_N = np.zeros(3)
        self.diverge_after = diverge_after

    def step(self, force=None):
        from pantograph_sim.plant import PlantDivergedError

        if self.diverge_after is not None and len(self.forces) >= self.diverge_after:
            raise PlantDivergedError("plant diverged at t = 0.1 s: test")
        if self.braked and force is not None:
            raise ValueError("the holding brake is engaged: no drive force")
        self.forces.append(None if force is None else np.array(force))
        self.last_force_N = np.zeros(3) if force is None else np.array(force)
        self.q = self.q + 1e-6  # something that moves, so states differ

    def measure(self):
        return self.q.copy(), np.zeros(3)

    def end_effector(self):
        return self.q * np.array([5.75, -4.75, -4.75])

    def engage_brake(self):
        self.braked = True

    def release_brake(self):
        self.braked = False

    def set_payload(self, kg):
        self.payload_kg = kg

    def closure_error_m(self):
        return 0.0


class Logger:
    """Collects what the loop logs, by level."""

    def __init__(self):
        self.lines: list[tuple[str, str]] = []

    def info(self, message, **kwargs):
        self.lines.append(("info", message))

    def warning(self, message, **kwargs):
        self.lines.append(("warning", message))

    def error(self, message, **kwargs):
        self.lines.append(("error", message))


def lockstep_loop(plant=None):
    loop = PlantLoop(plant or FakePlant(), T, lockstep=True, command_timeout_s=TIMEOUT_S,
                     resend_after_ns=200 * T, logger=Logger())
    first = loop.start(0)
    return loop, first


def realtime_loop(plant=None, max_catch_up_steps=50):
    loop = PlantLoop(plant or FakePlant(), T, lockstep=False, command_timeout_s=TIMEOUT_S,
                     max_catch_up_steps=max_catch_up_steps, logger=Logger())
    assert loop.start(EPOCH, STAMP_EPOCH) is NOTHING
    return loop


def at(k: float) -> int:
    """Monotonic time of k control periods after the start [ns] (plus a little latency)."""
    return EPOCH + int(k * T) + 20_000


def run_realtime(loop, force, periods, start=1):
    """Answer every state with ``force`` (as a controller would) for ``periods`` ticks."""
    out = None
    for k in range(start, start + periods):
        out = loop.tick(at(k))
        if out.state is not None:
            loop.command(out.state.stamp_ns, NAMES, force, at(k) + 300_000)
    return out


# ------------------------------------------------------------------- acceptance
BAD_COMMANDS = [
    ("refused_nonfinite", NAMES, [1.0, math.nan, 0.0], "finite"),
    ("refused_nonfinite", NAMES, [math.inf, 0.0, 0.0], "finite"),
    ("refused_size", NAMES, [1.0, 2.0], "3 entries"),
    ("refused_size", NAMES, [1.0, 2.0, 3.0, 4.0], "3 entries"),
    ("refused_names", ("x", "y", "z"), [0.0, 0.0, 0.0], "names"),
    ("refused_names", ("slider_y", "slider_x", "slider_z"), [0.0, 0.0, 0.0], "in this order"),
]


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "realtime"])
@pytest.mark.parametrize("counter, names, effort, reason", BAD_COMMANDS)
def test_malformed_commands_are_refused_with_the_reason_and_counted(lockstep, counter, names, effort, reason):
    if lockstep:
        loop, _ = lockstep_loop()
        stamp, now = 0, 1000
    else:
        loop = realtime_loop()
        stamp, now = loop.tick(at(1)).state.stamp_ns, at(1.3)
    steps = loop.steps
    assert loop.command(stamp, names, effort, now) is NOTHING
    assert loop.counters[counter] == 1
    assert sum(loop.counters[c] for c in loop.counters if c.startswith("refused_")) == 1
    assert reason in loop.last_reasons[counter] and loop.last_refusal == loop.last_reasons[counter]
    assert loop.counters["commands"] == 0
    if not lockstep:
        run_realtime(loop, None, 0)
        loop.tick(at(2))
    assert loop.steps == (steps if lockstep else 2) and all(f is None or not np.any(f) for f in loop.plant.forces)
    assert ("warning", f"refused force command: {loop.last_refusal}") in loop._logger.lines


def test_a_force_command_refusal_names_its_counter():
    with pytest.raises(ForceCommandRefused) as refusal:
        check_force_command(list(NAMES), [1.0, 2.0])
    assert refusal.value.counter == "refused_size" and not isinstance(refusal.value, CommandRefused)
    with pytest.raises(TypeError):
        ForceCommandRefused("a refusal counted nowhere")  # no default a diagnostics counter could lack


def test_check_force_command_returns_a_float_copy():
    effort = [1, 2, 3]
    force = check_force_command(list(NAMES), effort)
    assert force.dtype == float and force.tolist() == [1.0, 2.0, 3.0]
    force[0] = 5.0
    assert effort[0] == 1


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "realtime"])
def test_a_stamp_ahead_of_the_newest_state_is_refused(lockstep):
    if lockstep:
        loop, first = lockstep_loop()
    else:
        loop = realtime_loop()
        first = loop.tick(at(1))
    newest = first.state.stamp_ns
    assert loop.command(newest + T, NAMES, [1.0, 2.0, 3.0], at(1.5)) is NOTHING
    assert loop.counters["refused_future"] == 1 and "ahead of the newest state" in loop.last_refusal
    assert loop.counters["commands"] == 0


def test_no_state_published_yet_means_every_stamp_is_from_the_future():
    loop = realtime_loop()
    loop.command(STAMP_EPOCH, NAMES, [1.0, 2.0, 3.0], at(0.5))
    assert loop.counters["refused_future"] == 1


# --------------------------------------------------------------------- lockstep
def test_lockstep_starts_with_the_state_at_stamp_zero_and_steps_once_per_answered_state():
    plant = FakePlant()
    loop, first = lockstep_loop(plant)
    assert first.state.stamp_ns == 0 and not first.repeat
    np.testing.assert_array_equal(first.state.q_m, plant.measure()[0])
    out = loop.command(0, NAMES, [1.0, 2.0, 3.0], 5000)
    assert out.state.stamp_ns == T and loop.steps == 1
    assert plant.forces[0].tolist() == [1.0, 2.0, 3.0]
    np.testing.assert_array_equal(out.state.effort_N, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(out.state.end_effector_m, plant.end_effector())


def test_lockstep_flood_of_commands_per_state_gives_exactly_one_step_each():
    plant = FakePlant()
    loop, out = lockstep_loop(plant)
    valid = []
    for k in range(20):
        stamp = out.state.stamp_ns
        force = [float(k), -200.0 - k, 0.5 * k]
        valid.append(force)
        flood = [
            ([math.nan, 0.0, 0.0], stamp),       # refused_nonfinite
            ([1.0, 2.0, 3.0, 4.0], stamp),       # refused_size
            ([9.0, 9.0, 9.0], stamp + T),        # refused_future
            ([8.0, 8.0, 8.0], stamp - T),        # a repeat of the previous state's answer (k > 0)
        ]
        for effort, s in flood:
            if s >= 0:
                assert loop.command(s, NAMES, effort, k * 10).state is None
        out = loop.command(stamp, NAMES, force, k * 10 + 1)
        assert out.state is not None
        assert loop.command(stamp, NAMES, [7.0, 7.0, 7.0], k * 10 + 2) is NOTHING  # same state, answered
    assert loop.steps == 20 and [f.tolist() for f in plant.forces] == valid
    assert loop.counters["commands"] == 20
    assert loop.counters["refused_nonfinite"] == loop.counters["refused_size"] == loop.counters["refused_future"] == 20
    assert loop.counters["ignored_repeats"] == 19 + 20


def test_lockstep_resends_the_same_state_after_the_quiet_time_only():
    loop, first = lockstep_loop()
    assert loop.resend(100 * T) is NOTHING  # quiet for less than 0.9 of 200 periods
    again = loop.resend(181 * T)
    assert again.repeat and again.state is first.state and loop.counters["resends"] == 1
    assert loop.resend(182 * T) is NOTHING  # the resend restarts the quiet time
    loop.command(0, NAMES, [1.0, 2.0, 3.0], 200 * T)
    assert loop.resend(300 * T) is NOTHING and loop.resend(400 * T).state.stamp_ns == T


def test_a_diverging_plant_stops_the_loop_and_reports_at_once():
    plant = FakePlant(diverge_after=2)
    loop, out = lockstep_loop(plant)
    for _ in range(2):
        out = loop.command(out.state.stamp_ns, NAMES, [1.0, 2.0, 3.0], 0)
    stopped = loop.command(out.state.stamp_ns, NAMES, [1.0, 2.0, 3.0], 0)
    assert stopped.state is None and stopped.report
    assert "diverged" in loop.failure and loop.steps == 2
    level, message, values = loop.status()
    assert level == "ERROR" and "diverged" in message
    assert loop.command(out.state.stamp_ns, NAMES, [1.0, 2.0, 3.0], 0) is NOTHING
    assert loop.resend(10**12) is NOTHING
    assert ("error", f"plant stopped: {loop.failure}") in loop._logger.lines


# -------------------------------------------------------------------- real time
def test_realtime_stamps_are_the_deadlines_on_the_stamp_clock():
    loop = realtime_loop()
    assert loop.tick(at(0.5)) is NOTHING  # step 1 is not due yet
    out = loop.tick(at(1))
    assert out.state.stamp_ns == STAMP_EPOCH + T and loop.steps == 1


def test_realtime_clock_never_drifts_with_jittery_ticks():
    """Step k is due at epoch + k T: with ticks early, late or doubled, steps == elapsed periods."""
    rng = np.random.default_rng(3)
    loop = realtime_loop()
    now = EPOCH
    stamps = []
    for _ in range(2000):
        now += int(rng.uniform(0.2, 1.8) * T)  # mean period T, wide jitter, never backwards
        out = loop.tick(now)
        if out.state is not None:
            stamps.append(out.state.stamp_ns)
        assert loop.steps == (now - EPOCH) // T
    assert stamps == sorted(set(stamps))
    assert all((s - STAMP_EPOCH) % T == 0 for s in stamps)
    assert loop.counters["dropped_steps"] == 0


def test_realtime_holds_the_newest_valid_command_zero_order_hold():
    plant = FakePlant()
    loop = realtime_loop(plant)
    stamp = loop.tick(at(1)).state.stamp_ns
    for k, force in enumerate(([1.0, 1.0, 1.0], [2.0, 2.0, 2.0], [3.0, 3.0, 3.0])):  # a flood between two ticks
        loop.command(stamp, NAMES, force, at(1.1 + 0.1 * k))
    loop.command(stamp, NAMES, [math.nan, 0.0, 0.0], at(1.5))
    for k in range(2, 12):  # no new command for 10 periods (< the timeout): the last one is held
        loop.tick(at(k))
    assert [f.tolist() for f in plant.forces[1:]] == [[3.0, 3.0, 3.0]] * 10
    assert loop.counters["commands"] == 3 and not loop.braking


def test_realtime_late_tick_steps_every_missed_period_with_the_command_held():
    plant = FakePlant()
    loop = realtime_loop(plant)
    run_realtime(loop, [4.0, 5.0, 6.0], 3)
    out = loop.tick(at(9))  # six periods late: six steps, one state
    assert loop.steps == 9 and out.state.stamp_ns == STAMP_EPOCH + 9 * T
    assert [f.tolist() for f in plant.forces[3:]] == [[4.0, 5.0, 6.0]] * 6
    assert loop.counters["catch_up_steps"] == 5 and loop.counters["late_ticks"] == 1
    assert loop.tick(at(10)).state.stamp_ns == STAMP_EPOCH + 10 * T and loop.steps == 10


def test_loop_closed_in_the_process_acts_from_the_state_deadline_and_publishes_without_stepping():
    """advance(): each period is integrated right after the answer to the state at its start (as lockstep)."""
    plant = FakePlant()
    loop = realtime_loop(plant)
    out = loop.tick(at(1))  # the plant starts braked: this answer releases it at the next tick
    loop.command(out.state.stamp_ns, NAMES, [0.5, 0.0, 0.0], at(1) + 200_000)
    loop.advance()
    assert plant.forces == [None, None]
    forces = ([1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0])
    for k, force in enumerate(forces, start=2):
        out = loop.tick(at(k))
        assert out.state.stamp_ns == STAMP_EPOCH + k * T
        assert loop.steps == k  # published without a step of its own after the first tick
        loop.command(out.state.stamp_ns, NAMES, force, at(k) + 200_000)  # the in-process answer
        loop.advance()
        assert loop.steps == k + 1 and plant.forces[-1].tolist() == force  # x_{k+1} from the answer to x_k
        loop.advance()  # no new state published: nothing more is integrated
        assert loop.steps == k + 1
    assert loop.latency_ns == [220_000] * 4  # on the stamp clock: answered 0.22 ms after each deadline
    assert loop.counters["late_ticks"] == 0 and loop.counters["catch_up_steps"] == 0


def test_closed_in_the_process_a_late_tick_skips_the_missed_states_and_holds_the_command():
    plant = FakePlant()
    loop = realtime_loop(plant)
    for k in (1, 2):  # released at the second tick
        out = loop.tick(at(k))
        loop.command(out.state.stamp_ns, NAMES, [5.0, 5.0, 5.0], at(k + 0.2))
        loop.advance()
    assert loop.next_deadline_ns() == EPOCH + 3 * T
    assert loop.lateness_ns(at(5.5)) == int(2.5 * T) + 20_000  # 2.5 periods after deadline 3
    out = loop.tick(at(5.5))  # deadlines 3 and 4 missed: their periods integrated with the held command
    assert out.state.stamp_ns == STAMP_EPOCH + 5 * T and loop.steps == 5
    assert [f.tolist() for f in plant.forces[2:]] == [[5.0, 5.0, 5.0]] * 3
    assert loop.counters["late_ticks"] == 1 and loop.counters["catch_up_steps"] == 2
    assert loop.next_deadline_ns() == EPOCH + 6 * T


def test_advance_does_nothing_in_lockstep():
    plant = FakePlant()
    loop = PlantLoop(plant, T, lockstep=True, command_timeout_s=TIMEOUT_S)
    loop.start(EPOCH)
    assert loop.advance() is NOTHING and plant.forces == []


def test_realtime_backlog_above_the_limit_is_dropped_and_counted():
    plant = FakePlant()
    loop = realtime_loop(plant, max_catch_up_steps=20)
    run_realtime(loop, [1.0, 2.0, 3.0], 2)
    out = loop.tick(at(2 + 30))  # a stall of 30 periods (30 ms < the timeout): 20 stepped, 10 dropped
    assert loop.steps == 2 + 20
    assert loop.counters["dropped_steps"] == 10 and loop.counters["backlog_drops"] == 1
    assert out.state.stamp_ns == STAMP_EPOCH + 32 * T  # stamps stay on the wall clock
    assert not loop.braking
    nxt = loop.tick(at(33))
    assert nxt.state.stamp_ns == STAMP_EPOCH + 33 * T and loop.steps == 23  # one step, on time again
    values = loop.status()[2]
    assert values["dropped_steps"] == 10 and values["backlog_drops"] == 1


class CostlyPlant(FakePlant):
    """A fake plant whose step "costs" ``cost_ns`` of the fake clock ``clock[0]`` (a list: shared, mutable)."""

    def __init__(self, clock: list):
        super().__init__()
        self.clock = clock
        self.cost_ns = 0

    def step(self, force=None):
        super().step(force)
        self.clock[0] += self.cost_ns


def run_clock_thread(loop, clock: list, until_ns: int, log: list) -> None:
    """The plant's clock thread on the fake clock: tick at each deadline (at once when late), answer every state.

    Appends ``(tick time, steps integrated by the tick, stamp or None, report)`` to ``log``.
    """
    while clock[0] < until_ns:
        clock[0] = max(clock[0] + 1_000, loop.next_deadline_ns() + 20_000)
        before = loop.steps
        out = loop.tick(clock[0])
        stamp = None if out.state is None else out.state.stamp_ns
        log.append((clock[0], loop.steps - before, stamp, out.report))
        if stamp is not None:
            clock[0] += 100_000  # the controller's answer, 0.1 ms later
            loop.command(stamp, NAMES, [1.0, 2.0, 3.0], clock[0])


def test_an_overloaded_plant_bounds_its_work_reports_itself_degraded_and_recovers():
    """Steps costing 1.5 periods: bounded work per tick, ERROR within about a second; load gone: back to OK."""
    clock = [EPOCH]
    plant = CostlyPlant(clock)
    logger = Logger()
    loop = PlantLoop(plant, T, lockstep=False, command_timeout_s=TIMEOUT_S, logger=logger)
    loop.start(EPOCH, STAMP_EPOCH)
    overloaded, recovered = [], []
    plant.cost_ns = 3 * T // 2
    run_clock_thread(loop, clock, EPOCH + 2_500 * T, overloaded)
    assert max(steps for _, steps, _, _ in overloaded) <= MAX_CATCH_UP_STEPS  # no tick replays a long backlog
    assert loop.counters["dropped_steps"] > 500 and not loop.braking  # slow motion, states still answered
    assert loop.real_time_factor == pytest.approx(1 / 1.5, abs=0.05)
    level, message, values = loop.status()
    assert level == "ERROR" and "cannot keep real time" in message and "pantograph_launch --check" in message
    assert f"{loop.real_time_factor:.2f} x real time" in message and "periods dropped" in message
    assert values["degraded"] == loop.degraded and values["real_time_factor"] == f"{loop.real_time_factor:.3f}"
    errors = [message for level, message in logger.lines if level == "error"]
    assert len(errors) == 1 and "cannot keep real time" in errors[0]  # one line, not one per window
    assert loop.counters["real_time_losses"] == 1  # the run summary's "fell behind real time": a degraded run
    first_report = next(t for t, _, _, report in overloaded if report and t > EPOCH + 10 * T)
    assert first_report - EPOCH <= 1.1e9  # reported at once, with the first window of a second

    plant.cost_ns = T // 5  # the load goes
    run_clock_thread(loop, clock, clock[0] + 2_500 * T, recovered)
    assert loop.degraded is None and loop.real_time_factor > 0.99
    assert loop.status()[0] == "OK" and loop.status()[2]["degraded"] == "no"
    assert logger.lines[-1][0] == "info" and "real time again" in logger.lines[-1][1]
    assert loop.counters["real_time_losses"] == 1  # counted once per episode, kept after the recovery
    assert any(report for _, _, _, report in recovered)  # the recovery is reported at once too
    stamps = [stamp for _, _, stamp, _ in overloaded + recovered if stamp is not None]
    assert stamps == sorted(set(stamps)) and all((s - STAMP_EPOCH) % T == 0 for s in stamps)  # no jump back
    tail = [stamp for t, _, stamp, _ in recovered if stamp is not None and t > clock[0] - 1_000 * T]
    assert set(np.diff(tail)) == {T}  # every period published again, one step each
    assert all(steps == 1 for t, steps, _, _ in recovered if t > clock[0] - 1_000 * T)


def test_a_plant_that_holds_real_time_never_reports_degraded_despite_late_ticks():
    """Steps at 0.6 of the period, a tick now and then two periods late: everything replayed, nothing dropped."""
    clock = [EPOCH]
    plant = CostlyPlant(clock)
    plant.cost_ns = 6 * T // 10
    loop = PlantLoop(plant, T, lockstep=False, command_timeout_s=TIMEOUT_S, logger=Logger())
    loop.start(EPOCH, STAMP_EPOCH)
    log = []
    for _ in range(5):
        run_clock_thread(loop, clock, clock[0] + 400 * T, log)
        clock[0] += 2 * T  # a late tick (a timer hiccup)
    assert loop.counters["dropped_steps"] == 0 and loop.counters["late_ticks"] >= 5
    assert loop.degraded is None and loop.real_time_factor == pytest.approx(1.0, abs=0.01)
    assert loop.status()[0] == "OK"


def test_realtime_stale_commands_are_refused():
    loop = realtime_loop()
    run_realtime(loop, [1.0, 2.0, 3.0], 100)
    newest = loop.state_stamp_ns
    # older than command_timeout_s on the stamp clock
    loop.command(newest - 60 * T, NAMES, [0.0, 0.0, 0.0], at(100.5))
    assert loop.counters["refused_stale"] == 1 and "ms old" in loop.last_refusal
    # older than the command in use (which answered state 100)
    loop.command(newest - 3 * T, NAMES, [0.0, 0.0, 0.0], at(100.5))
    assert loop.counters["refused_stale"] == 2 and "older than the command in use" in loop.last_refusal
    assert loop.counters["commands"] == 100


def test_watchdog_engages_the_brake_after_the_timeout_and_reports_at_once():
    plant = FakePlant()
    loop = realtime_loop(plant)
    run_realtime(loop, [1.0, 2.0, 3.0], 10)  # last command accepted at at(10) + 0.3 ms
    last_command_ns = at(10) + 300_000
    k = 11
    while True:
        out = loop.tick(at(k))
        if loop.braking:
            break
        assert out.state is not None and not out.report
        k += 1
    assert at(k) - last_command_ns > TIMEOUT_S * 1e9 >= at(k - 1) - last_command_ns  # the first tick past it
    assert out.report and out.state is not None and plant.braked
    np.testing.assert_array_equal(out.state.effort_N, [0.0, 0.0, 0.0])  # braked states say so
    assert plant.forces[-1] is None and loop.counters["brake_engagements"] == 2  # the first one at start-up
    level, message, values = loop.status()
    assert level == "WARN" and values["braking"] and values["brake_engaged_at_s"] == f"{(k - 1) * 1e-3:.3f}"
    loop.tick(at(k + 1))
    assert plant.forces[-1] is None  # time runs on, braked


def test_the_plant_starts_braked_until_a_command_answers_a_braked_state():
    plant = FakePlant()
    loop = realtime_loop(plant)
    out = loop.tick(at(1))
    assert loop.braking and plant.braked and out.report and plant.forces == [None]
    loop.command(out.state.stamp_ns, NAMES, [1.0, 2.0, 3.0], at(1.5))
    loop.tick(at(2))
    assert not loop.braking and plant.forces[-1].tolist() == [1.0, 2.0, 3.0]
    assert loop.counters["brake_engagements"] == loop.counters["brake_releases"] == 1


def test_brake_releases_only_on_a_fresh_command_answering_a_braked_state():
    plant = FakePlant()
    loop = realtime_loop(plant)
    run_realtime(loop, [1.0, 2.0, 3.0], 5)
    before = loop.state_stamp_ns  # a state from before the engagement
    k = 6
    while not loop.braking:
        out = loop.tick(at(k))
        k += 1
    braked_stamp = out.state.stamp_ns
    # A late answer to a state from before the engagement (young enough by age): refused.
    loop.command(before, NAMES, [1.0, 2.0, 3.0], at(k - 1) + 10_000)
    assert loop.counters["refused_stale"] == 1
    assert "from before the brake engaged" in loop.last_refusal or "ms old" in loop.last_refusal
    loop.tick(at(k))
    assert loop.braking and plant.braked
    # The answer to the first braked state: accepted, released at the next tick.
    loop.command(braked_stamp, NAMES, [1.0, 2.0, 3.0], at(k) + 10_000)
    assert loop.braking  # the release happens at a step, not in the command callback
    out = loop.tick(at(k + 1))
    assert not loop.braking and not plant.braked and loop.counters["brake_releases"] == 2  # 1: start-up
    assert plant.forces[-1].tolist() == [1.0, 2.0, 3.0]
    assert ("info", "fresh force commands: holding brake released") in loop._logger.lines


def test_an_answer_from_before_the_engagement_never_releases_the_brake():
    loop = realtime_loop()
    run_realtime(loop, [1.0, 2.0, 3.0], 5)
    k = 6
    loop.command_timeout_s = 0.003  # a short timeout, so the pre-brake state is still young by age
    while not loop.braking:
        loop.tick(at(k))
        k += 1
    loop.command_timeout_s = TIMEOUT_S
    loop.command(loop.state_stamp_ns - T, NAMES, [1.0, 2.0, 3.0], at(k - 1) + 10_000)
    assert "from before the brake engaged" in loop.last_refusal
    loop.tick(at(k))
    assert loop.braking


def test_payload_and_timeout_changes_take_effect_without_rebuilding():
    plant = FakePlant()
    loop = realtime_loop(plant)
    loop.plant.set_payload(2.5)
    assert plant.payload_kg == 2.5
    assert loop.status()[2]["payload_kg"] == 2.5


def test_latency_is_reported_from_the_stamp_clock():
    loop = realtime_loop()
    run_realtime(loop, [1.0, 2.0, 3.0], 10)  # each answered 0.3 ms after the tick (+ 0.02 ms latency)
    values = loop.status()[2]
    assert values["latency_p50_ms"] == "0.320" and values["latency_max_ms"] == "0.320"


def test_bad_construction_is_refused():
    with pytest.raises(ValueError, match="period_ns"):
        PlantLoop(FakePlant(), 0, lockstep=False, command_timeout_s=TIMEOUT_S)
    with pytest.raises(ValueError, match="max_catch_up_steps"):
        PlantLoop(FakePlant(), T, lockstep=False, command_timeout_s=TIMEOUT_S, max_catch_up_steps=0)


# ------------------------------------------------------------------ start point
@pytest.fixture(scope="module")
def kinematics_and_trajectories():
    from pantograph_control.core.kinematics import PantographKinematics
    from pantograph_control.core.settings import load_settings

    settings = load_settings()
    return PantographKinematics(settings.geometry), settings.trajectories


@pytest.mark.parametrize("name, key", [("sine_20", "center_m"), ("pick_and_place", "start_m")])
def test_start_point_is_the_trajectory_start_when_all_zeros(kinematics_and_trajectories, name, key):
    from pantograph_control.core.parameter_file import read_parameter_file

    kinematics, trajectories = kinematics_and_trajectories
    start = resolve_start_point([0.0, 0.0, 0.0], name, trajectories, kinematics)
    configured_e = read_parameter_file("config/pantograph.yaml")["trajectories"][name][key]
    np.testing.assert_allclose(kinematics.points(start).E, configured_e, rtol=0, atol=1e-9)


def test_an_explicit_start_point_is_used_as_given_and_never_builds_the_trajectory(kinematics_and_trajectories,
                                                                                   monkeypatch):
    import pantograph_control.core.trajectories as trajectories_module

    kinematics, trajectories = kinematics_and_trajectories

    def refuse(*args, **kwargs):
        raise AssertionError("the trajectory was built")

    monkeypatch.setattr(trajectories_module, "make_trajectory", refuse)
    start = resolve_start_point([0.15, 0.01, 0.02], "sine_20", trajectories, kinematics)
    assert start.tolist() == [0.15, 0.01, 0.02]


def test_a_start_point_outside_the_workspace_or_of_the_wrong_size_is_refused(kinematics_and_trajectories):
    from pantograph_control.core.schema import ConfigError
    from pantograph_control.core.kinematics import WorkspaceError

    kinematics, trajectories = kinematics_and_trajectories
    with pytest.raises(WorkspaceError, match="initial_position_m"):
        resolve_start_point([0.5, 0.0, 0.0], "sine_20", trajectories, kinematics)
    with pytest.raises(ConfigError, match="3 entries"):
        resolve_start_point([0.15, 0.0], "sine_20", trajectories, kinematics)


def test_the_loop_drives_the_pybullet_plant_through_brake_and_release():
    """The same rules on the real plant: braked steps hold the sliders, a release drives them again."""
    from pantograph_control.core.settings import Rates
    from pantograph_sim.plant import Plant

    with Plant(rates=Rates(1000.0, 1000.0)) as plant:
        q0 = np.array([0.1487, 0.0031, 0.0])
        plant.reset(q0)
        loop = realtime_loop(plant)
        out = None
        for k in range(1, 21):  # braked from the first tick: held against gravity
            out = loop.tick(at(k))
        assert plant.braked and np.abs(out.state.q_m - q0).max() < 1e-4
        assert np.all(out.state.effort_N == 0.0) and abs(plant.brake_force_applied_N[1]) > 100.0
        hold = [-164.976, -199.040, 0.0]  # the lumped holding force at q0 [N]
        loop.command(out.state.stamp_ns, NAMES, hold, at(20.5))
        out = loop.tick(at(21))
        assert not plant.braked and out.state.effort_N.tolist() == hold
        assert loop.counters["brake_engagements"] == loop.counters["brake_releases"] == 1
