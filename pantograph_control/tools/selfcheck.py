"""``pantograph_launch --check``: does real time hold on this machine, in which layout, at which rate?

Times this machine's real-time hot path in this process, in about ``--check-seconds`` (10 s), for
both layouts at 1000, 500 and 250 Hz, with each rate's overlay (config/realtime_composed*.yaml,
config/realtime*.yaml) layered over config/pantograph.yaml:

* the nominal inverse-dynamics call (``NominalPlant.inverse_dynamics(list, list, list, out=buf)``),
  the unit that makes a cost machine-independent (a figure in ID calls scales to any machine);
* one control period of the PyBullet plant (``Plant.step`` + ``measure`` + ``end_effector``);
* one ``ControlLoop.step``, built as the controller node builds it (``build_controller_config``),
  fed with the trajectory node's windows (``window_at``);
* the state, end-effector and command message builds and publishes on real rclpy publishers (no
  subscriber), the monitoring messages every ``monitor_decimation`` ticks;
* for three processes: the parse of the state and of the command, the EventsExecutor's CPU per
  tick of an empty 1 kHz timer (its wake-up path, charged to each node process), and a DDS ping-pong
  with an echo process (the loop's round trip: two hops and the controller's tick).

Costs are thread CPU time (``time.thread_time_ns``), so another process's load does not count as
the loop's cost; whether the loop would get a core is measured apart (:attr:`Measurement.core_share`).

The rule (:func:`decide`), per layout and rate:

* **cost**: the median of each loop thread's CPU per tick is below :data:`HOLD_FRACTION` (50 %) of
  the period, and its p99 below :data:`TAIL_FRACTION` (100 %). The other half of a typical period absorbs
  the thread's wake-up (0.1-0.2 ms here) and the executor's side jobs that share the GIL (windows,
  diagnostics, parameter callbacks); a tail tick within one period is caught up at the next deadline
  (the plant replays at most three periods per tick). Calibrated on the bench: a composed tick at a
  median of 32 % and a p99 of 73 % of the 1 ms period left 0.2 % of the states unanswered;
* **a core free**: at least 2 CPUs, and the check's own thread got at least :data:`MIN_CORE_SHARE`
  (80 %) of the wall time while it timed the ticks (beside four busy loops on 2 cores it gets about a
  third). Three processes run two loop threads: they need a third CPU, or both medians together within
  :data:`HOLD_FRACTION`;
* **round trip** (three processes): state -> controller -> command, two DDS hops (twice the measured
  one-way median) and the controller's p50 tick, within the loop delay that rate's gains are designed
  for (``realtime.design_delay_periods``).

The first layout and rate that holds, in the order composed 1 kHz, three processes 1 kHz, composed
500 Hz, ... 250 Hz, is the verdict, with the command to run. The budget of issue 17 is stricter: the
composed tick should use at most :data:`BUDGET_FRACTION` (20 %) of the period on a good machine and at
most :data:`BUDGET_ID_CALLS` (35) ID calls; the table says how far each row is from it.

Exit code (:func:`main`): 0 when some layout holds 1 kHz, 1 when none does (a lower rate, or
lockstep, is then the advice), 2 when the check itself failed.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

__all__ = ["HOLD_FRACTION", "TAIL_FRACTION", "MIN_CORE_SHARE", "BUDGET_FRACTION", "BUDGET_ID_CALLS", "RATES_HZ", "LAYOUTS",
           "Candidate", "Decision", "Measurement", "decide", "nominal_id_call_us", "measure",
           "format_report", "launch_command", "fifo_permitted", "ping", "main"]

#: A rate holds when the median of each loop thread's CPU per tick is below this fraction of the period,
HOLD_FRACTION = 0.5
#: and its p99 below this one.
TAIL_FRACTION = 1.0
#: "A core free": the share of the wall time the check's thread got while it timed the ticks.
MIN_CORE_SHARE = 0.8
#: Issue 17's budget of the composed tick on a good machine: a fraction of the period, and in ID calls.
BUDGET_FRACTION = 0.2
BUDGET_ID_CALLS = 35.0
#: Control rates tried, fastest first; each has an overlay per layout (tools/tuning.py --control-hz).
RATES_HZ = (1000.0, 500.0, 250.0)
#: Layouts, in the order of preference at one rate: on 2 cores the composed one is the real-time deployment.
LAYOUTS = ("composed", "processes")
#: The loop threads of a layout (what one tick costs on each).
LOOP_THREADS = {"composed": ("composed",), "processes": ("plant", "controller")}


# ------------------------------------------------------------ the decision
@dataclass(frozen=True)
class Candidate:
    """One layout at one rate, as measured: what :func:`decide` needs.

    Attributes
    ----------
    layout : str
        ``"composed"`` or ``"processes"``.
    rate_hz : float
    p50_ms, p99_ms : mapping
        Median and p99 of the CPU per tick of each loop thread [ms] (:data:`LOOP_THREADS`).
    round_trip_ms : float, optional
        Three processes: state -> command back at the plant [ms] (None: not measured).
    design_delay_periods : int
        The loop delay the rate's gains are designed for [periods].
    """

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
    """``(holds, why)`` of one candidate under the rule of the module docstring."""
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
            return False, f"round trip {c.round_trip_ms:.3g} ms > design delay {c.design_delay_periods} x {c.period_ms:g} ms"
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
    """The ``pantograph_launch`` command line of ``layout`` at ``rate_hz`` (its overlay layered explicitly below 1 kHz)."""
    from pantograph_control.tools.tuning import overlay_path

    composed = " --composed" if layout == "composed" else ""
    if rate_hz == 1000.0:  # pantograph_launch adds the layout's 1 kHz overlay itself
        return f"pantograph_launch{composed}"
    share = share or _share
    return (f"pantograph_launch{composed} --no-realtime-gains --params-file {share('config/pantograph.yaml')} "
            f"--params-file {share(overlay_path(layout, rate_hz))}")


def _share(relative: str) -> str:
    from pantograph_control.core.settings import find_share_file

    return str(find_share_file(relative))


# ------------------------------------------------------------ measurements
def nominal_id_call_us(seconds: float = 0.3) -> float:
    """Median thread-CPU time of one nominal inverse-dynamics call [us], over about ``seconds`` at 5 us a call."""
    from pantograph_control.core.loop_health import measure_nominal_id_call_ns

    return measure_nominal_id_call_ns(max(200, int(seconds / 5e-6))) * 1e-3


@dataclass
class TickCosts:
    """Thread-CPU per tick [ns] of each part of the loop at one rate (arrays of equal length)."""

    rate_hz: float
    parts: dict = field(default_factory=dict)  # name -> ndarray [ns]
    wall_ns: int = 0
    cpu_ns: int = 0
    design_delay_periods: dict = field(default_factory=dict)  # layout -> d

    def thread_costs(self, layout: str, executor_ns: float) -> dict:
        """Per-tick cost [ns] of each loop thread of ``layout`` (:data:`LOOP_THREADS`)."""
        p = self.parts
        if layout == "composed":
            return {"composed": p["physics"] + p["state messages"] + p["control"] + p["command messages"]}
        return {"plant": p["physics"] + p["state messages"] + p["command parse"] + executor_ns,
                "controller": p["state parse"] + p["control"] + p["command messages"] + executor_ns}


def _document(layout: str, rate_hz: float) -> dict:
    """config/pantograph.yaml with the layout's real-time overlay at ``rate_hz`` over it, in real time, sine_2."""
    from pantograph_control.core.settings import find_share_file, read_parameter_files
    from pantograph_control.tools.tuning import overlay_path

    document = read_parameter_files([find_share_file("config/pantograph.yaml"),
                                     find_share_file(overlay_path(layout, rate_hz))])
    document["clock_mode"] = "realtime"
    document.setdefault("trajectory", {})["name"] = "sine_2"
    return document


def time_ticks(rate_hz: float, seconds: float, publishers) -> TickCosts:
    """Run the composed loop's tick at ``rate_hz`` for ``seconds`` of CPU (at most twice that of wall time), timing
    each part on the thread clock.

    ``publishers``: :class:`_Publishers` (real rclpy publishers, no subscriber).
    """
    import pantograph_control.nodes.conversions as cv
    from pantograph_control.core.control_loop import ControlLoop, build_controller_config
    from pantograph_control.core.setpoint_stream import build_trajectory_config, window_at
    from pantograph_control.core.settings import Settings
    from pantograph_sim.plant import Plant
    from pantograph_sim.plant_loop import check_force_command

    document = _document("composed", rate_hz)
    settings = Settings.from_document(document, source=f"composed overlay at {rate_hz:g} Hz")
    loop = ControlLoop(build_controller_config(document), hold_when_uncovered=True)
    stream = build_trajectory_config(document)
    period_ns = stream.period_ns
    decimation = settings.monitor_decimation
    state_writer, command_writer = cv.JointStateWriter(), cv.JointStateWriter()
    names = list(state_writer.msg.name)
    span = stream.point_spacing * (stream.window_points - 1)  # ticks per window
    parts = {name: [] for name in ("physics", "state messages", "state parse", "control", "command messages",
                                   "command parse")}
    clock = time.thread_time_ns
    with Plant(settings) as plant:
        plant.reset(stream.trajectory.sample(0.0).q_m)
        force = np.zeros(3)
        k = 0
        next_window = 0
        wall0, cpu0 = time.perf_counter_ns(), clock()
        budget_ns = seconds * 1e9  # of CPU; on a loaded machine at most twice that of wall time
        while (clock() - cpu0 < budget_ns and time.perf_counter_ns() - wall0 < 2 * budget_ns) or k < 20:
            if k >= next_window:  # the trajectory node's job, on another thread: not timed
                loop.add_window(window_at(stream, k, 0))
                next_window = k + span // 2
            t_ns = (k + 1) * period_ns
            a = clock()
            plant.step(force)
            q, qd = plant.measure()
            ee = plant.end_effector()
            b = clock()
            state = state_writer.state(t_ns, q, qd, force)
            publishers.state.publish(state)
            publishers.ee.publish(cv.point_msg(t_ns, ee))
            c = clock()
            cv.parse_joint_state(state)
            d = clock()
            out = loop.step(t_ns, q, qd)
            e = clock()
            force = np.zeros(3) if out is None else out.force_N
            command = command_writer.command(t_ns, force)
            publishers.command.publish(command)
            if out is not None and k % decimation == 0:
                publishers.desired.publish(cv.point_msg(t_ns, out.E_desired_m))
                publishers.actual.publish(cv.point_msg(t_ns, out.E_m))
                publishers.error.publish(cv.vector_msg(t_ns, out.error_m))
            f = clock()
            stamp, effort = cv.parse_force_command(command)
            check_force_command(names, effort)
            g = clock()
            for name, ns in zip(parts, (b - a, c - b, d - c, e - d, f - e, g - f)):
                parts[name].append(ns)
            k += 1
        wall_ns, cpu_ns = time.perf_counter_ns() - wall0, clock() - cpu0
    warm = len(parts["physics"]) // 10  # the first tenth: caches and the controller's start
    delays = {layout: int(_document(layout, rate_hz)["realtime"]["design_delay_periods"]) for layout in LAYOUTS}
    return TickCosts(rate_hz, {name: np.asarray(v[warm:], dtype=float) for name, v in parts.items()},
                     wall_ns, cpu_ns, delays)


class _Publishers:
    """The loop's publishers on a private namespace (no subscriber), in their own context."""

    def __init__(self):
        import rclpy
        from geometry_msgs.msg import PointStamped, Vector3Stamped
        from rclpy.context import Context
        from sensor_msgs.msg import JointState

        from pantograph_control.nodes.qos import topic_qos

        qos = topic_qos("realtime")
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("selfcheck", namespace=f"pantograph_selfcheck_{os.getpid()}",
                                      context=self.context, start_parameter_services=False)
        self.state = self.node.create_publisher(JointState, "joint_states", qos.joint_states)
        self.ee = self.node.create_publisher(PointStamped, "end_effector", qos.end_effector)
        self.command = self.node.create_publisher(JointState, "force_command", qos.force_command)
        self.desired = self.node.create_publisher(PointStamped, "desired_end_effector", qos.monitor)
        self.actual = self.node.create_publisher(PointStamped, "actual_end_effector", qos.monitor)
        self.error = self.node.create_publisher(Vector3Stamped, "tracking_error", qos.monitor)

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def executor_overhead_us(seconds: float = 1.0) -> float:
    """Process CPU per tick [us] of an EventsExecutor serving an empty 1 kHz timer and 3 subscriptions.

    The wake-up path each node process pays per tick besides its own work (all threads: the executor's
    and the middleware's).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState

    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("selfcheck_overhead", namespace=f"pantograph_selfcheck_{os.getpid()}", context=context)
    ticks = [0]
    try:
        node.create_timer(0.001, lambda: ticks.__setitem__(0, ticks[0] + 1))
        for i in range(3):
            node.create_subscription(JointState, f"overhead_{i}", lambda msg: None, 1)
        executor = EventsExecutor(context=context)
        executor.add_node(node)
        cpu0, end = time.process_time_ns(), time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        cpu = time.process_time_ns() - cpu0
        executor.shutdown(timeout_sec=1.0)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return cpu * 1e-3 / max(ticks[0], 1)


def _echo(suffix: str) -> int:
    """The echo process of :func:`ping_pong_one_way_ms`: answers each ping on its pong topic."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("selfcheck_echo", namespace=f"pantograph_selfcheck_{suffix}")
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    pong = node.create_publisher(JointState, "pong", qos)
    node.create_subscription(JointState, "ping", pong.publish, qos)
    print("ready", flush=True)
    try:  # until the check stops us (SIGTERM)
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


class _Echo:
    """The echo process, started early (its start-up overlaps the in-process timing) and stopped by :meth:`stop`."""

    def __init__(self):
        self.suffix = str(os.getpid())
        self.process = subprocess.Popen([sys.executable, "-m", "pantograph_control.tools.selfcheck", "--echo",
                                         self.suffix], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL, start_new_session=True)

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(5.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


def ping(pub, msg, k: int, sent: dict, executor, timeout_s: float = 0.05) -> None:
    """Publish ``msg`` stamped ``k`` (``sent[k]``: its send time) and spin ``executor`` until the pong's callback
    took ``k`` out of ``sent``, or ``timeout_s`` passed."""
    msg.header.stamp.nanosec = k
    sent.clear()
    sent[k] = time.perf_counter_ns()
    pub.publish(msg)
    wait = time.monotonic() + timeout_s
    while k in sent and time.monotonic() < wait:
        executor.spin_once(timeout_sec=0.01)


def ping_pong_one_way_ms(echo: _Echo, seconds: float = 1.0, rate_hz: float = 1000.0) -> float | None:
    """Median one-way DDS latency [ms]: half the round trip of a JointState to the echo process and back.

    Wall time (a latency, not a cost). None when the echo is not matched within ``max(5, 4 seconds)`` s.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("selfcheck_ping", namespace=f"pantograph_selfcheck_{echo.suffix}", context=context)
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(JointState, "ping", qos)
    sent: dict[int, int] = {}
    rtt: list[int] = []

    def on_pong(msg):
        start = sent.pop(msg.header.stamp.nanosec, None)
        if start is not None:
            rtt.append(time.perf_counter_ns() - start)

    node.create_subscription(JointState, "pong", on_pong, qos)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + max(5.0, 4.0 * seconds)
        while (pub.get_subscription_count() == 0 or node.count_publishers("pong") == 0) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        msg = JointState(name=["slider_x", "slider_y", "slider_z"], effort=[0.0, 0.0, 0.0])
        k, warm, end = 0, 5, None
        while time.monotonic() < deadline and (end is None or time.monotonic() < end):
            k += 1
            ping(pub, msg, k, sent, executor)
            if end is None and len(rtt) >= warm:  # matched both ways: measure from here
                rtt.clear()
                end = time.monotonic() + seconds
            time.sleep(max(0.0, 1.0 / rate_hz - 2e-4))
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return float(np.median(rtt)) * 0.5e-6 if end is not None and rtt else None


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
                out.append(Candidate(layout, costs.rate_hz, p50, p99, round_trip, costs.design_delay_periods[layout]))
        return out


def fifo_permitted() -> str | None:
    """None if this user may give a thread SCHED_FIFO (tried on a short-lived thread), else the reason."""
    import threading

    result: list = []

    def attempt():
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            result.append(None)
        except (OSError, AttributeError) as exc:  # AttributeError: no SCHED_FIFO on this platform
            result.append(str(exc))

    thread = threading.Thread(target=attempt, name="selfcheck fifo probe")  # ends at once: nothing keeps the policy
    thread.start()
    thread.join()
    return result[0]


def measure(seconds: float = 10.0) -> Measurement:
    """Time the hot path for about ``seconds`` of CPU in all (module docstring)."""
    echo = _Echo()
    publishers = None
    try:
        publishers = _Publishers()
        id_us, ticks = [], []
        for rate in RATES_HZ:  # the unit timed beside each rate's ticks: the CPU's clock may change meanwhile
            id_us.append(nominal_id_call_us(0.015 * seconds))
            ticks.append(time_ticks(rate, 0.18 * seconds, publishers))
        id_us.append(nominal_id_call_us(0.015 * seconds))
        publishers.close()
        publishers = None
        executor_us = executor_overhead_us(0.1 * seconds)
        one_way = ping_pong_one_way_ms(echo, 0.1 * seconds)
    finally:
        if publishers is not None:
            publishers.close()
        echo.stop()
    wall = sum(t.wall_ns for t in ticks)
    share = sum(t.cpu_ns for t in ticks) / wall if wall else 0.0
    return Measurement(float(np.median(id_us)), ticks, executor_us, one_way, min(share, 1.0), os.cpu_count() or 1,
                       os.getloadavg())


# ------------------------------------------------------------ the report
def format_report(m: Measurement, decision: Decision) -> str:
    """The table, the verdict and the command to run."""
    fifo = fifo_permitted()
    one_way = "not measured" if m.one_way_ms is None else f"{m.one_way_ms:.3f} ms"
    lines = [
        f"pantograph_launch --check: {m.cpu_count} CPUs, load {' '.join(f'{x:.2f}' for x in m.load_average)}; "
        f"nominal ID call {m.id_call_us:.2f} us (the unit of the 'ID calls' column)",
        f"core share of the check's thread {m.core_share:.0%}; EventsExecutor per tick {m.executor_us:.0f} us; "
        f"DDS one way {one_way}",
        f"rule: holds when each loop thread's CPU per tick has a median < {HOLD_FRACTION:.0%} and a p99 < {TAIL_FRACTION:.0%} of the period and a core is free "
        f"(>= 2 CPUs, core share >= {MIN_CORE_SHARE:.0%}); budget on a good machine: composed <= "
        f"{BUDGET_FRACTION:.0%} of the period and <= {BUDGET_ID_CALLS:g} ID calls",
        "",
        f"{'layout':22s} {'rate':>7s} {'cost p50 / p99 [us]':>21s} {'ID calls p99':>13s} {'p99 % of period':>16s}",
    ]
    candidates = {(c.layout, c.rate_hz): c for c in m.candidates()}
    for costs in m.ticks:
        for layout in LAYOUTS:
            c = candidates[(layout, costs.rate_hz)]
            threads = costs.thread_costs(layout, m.executor_us * 1e3)
            for name, v in threads.items():
                p50, p99 = float(np.median(v)) * 1e-3, float(np.percentile(v, 99)) * 1e-3
                label = layout if name == layout else f"{layout}: {name}"
                lines.append(f"{label:22s} {costs.rate_hz:5.0f} Hz {p50:9.0f} / {p99:9.0f} {p99 / m.id_call_us:13.0f} "
                             f"{p99 * 1e-3 / c.period_ms:15.0%}")
            holds, why = decision.verdicts[(layout, costs.rate_hz)]
            extra = "" if c.round_trip_ms is None else f"; round trip {c.round_trip_ms:.2f} ms"
            lines.append(f"{'':22s} {'':7s} -> {'yes' if holds else 'no'}: {why}{extra}")
    lines.append("")
    parts = m.ticks[0].parts
    lines.append("composed 1 kHz tick, p50 per part [us / ID calls]: " + ", ".join(
        f"{name} {np.median(v) * 1e-3:.0f} / {np.median(v) * 1e-3 / m.id_call_us:.1f}" for name, v in parts.items()))
    chosen = decision.chosen
    if chosen is None:
        lines += ["verdict: real time does not hold on this machine now, not even at 250 Hz: the loop would degrade "
                  "(brake, unanswered states). Run in lockstep, or free the machine and check again.",
                  "run: pantograph_launch --clock-mode lockstep"]
    else:
        from pantograph_control.tools.tuning import overlay_path

        what = "1 kHz holds" if chosen.rate_hz == 1000.0 else "1 kHz does not hold"
        layout = "composed (one process)" if chosen.layout == "composed" else "three processes"
        lines += [f"verdict: {what}; use {layout} at {chosen.rate_hz:g} Hz, overlay "
                  f"{overlay_path(chosen.layout, chosen.rate_hz)}",
                  f"run: {launch_command(chosen.layout, chosen.rate_hz)}"]
    lines.append("real-time scheduling: " + (
        "permitted here: add --params-file " + _share("config/realtime_scheduling.yaml")
        + " (SCHED_FIFO 50 for the loop thread, locked memory; docs/ros_interface.md)" if fifo is None
        else f"not permitted ({fifo}); normal scheduling (docs/ros_interface.md, 'Real-time scheduling')"))
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``pantograph_launch --check [--check-seconds S]``; exit 0 if some layout holds 1 kHz, 1 if none, 2 on failure."""
    parser = argparse.ArgumentParser(prog="pantograph_launch --check", description=__doc__.split("\n")[0])
    parser.add_argument("--check-seconds", type=float, default=10.0,
                        help="about how long to time the hot path [s] (default 10)")
    parser.add_argument("--echo", default=None, help=argparse.SUPPRESS)  # the ping-pong's echo process
    args = parser.parse_args(argv)
    if args.echo is not None:
        return _echo(args.echo)
    if not args.check_seconds > 0.0:
        parser.error(f"--check-seconds must be > 0, got {args.check_seconds}")
    try:
        m = measure(args.check_seconds)
    except Exception as exc:  # noqa: BLE001 - a check that cannot run says why and fails
        print(f"pantograph_launch --check: could not time the hot path: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    decision = decide(m.candidates(), m.core_share, m.cpu_count)
    print(format_report(m, decision), flush=True)
    return 0 if decision.holds_1khz else 1


if __name__ == "__main__":
    sys.exit(main())
