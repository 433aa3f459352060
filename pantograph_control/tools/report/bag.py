"""A recorded run as arrays (``RunSeries``): a bag's samples joined on their header stamps, checked against the
control period, and its tracking metrics."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pantograph_control.core.closed_loop import RunMetrics, compute_metrics
from pantograph_control.core.kinematics import PantographKinematics
from pantograph_control.core.settings import ActuatorLimits, Geometry, Rates, load_settings
from pantograph_control.tools.recording.lost import own_period_ns, plant_parameters, run_clock_mode, spacing_gaps
from pantograph_control.tools.recording.topics import resolve_topics


#: Topics a bag must hold, relative to the namespace.
REQUIRED_TOPICS = ("joint_states", "force_command", "desired_end_effector", "actual_end_effector", "tracking_error")
#: Optional: the plant's true end-effector; the error is measured against it when recorded (as in-process
#: runs do), else against the controller's ``actual_end_effector`` (from the measured sliders).
TRUE_END_EFFECTOR_TOPIC = "end_effector"
AXES = "xyz"
DEFAULT_TRANSIENT_S = 0.1


class ReportError(ValueError):
    """A bag cannot be reported on (missing topics, no samples, gaps in lockstep); the message says why."""


@dataclass
class TopicCheck:
    """A control-rate topic's ``messages`` (re-sent states included), ``samples`` (distinct stamps on the
    own-period grid, lockstep, or in the span, real time), ``expected`` (grid points; real time: samples plus
    those missing), ``gaps_s`` (``(start, end)`` [s] of each gap) and ``off_grid`` stamps (lockstep)."""

    topic: str
    messages: int
    samples: int
    expected: int
    gaps_s: list = field(default_factory=list)
    off_grid: int = 0

    @property
    def missing(self) -> int:
        """Samples of the grid that are not in the bag."""
        return self.expected - self.samples


@dataclass
class RunSeries:
    """Time series of one run, in SI units, times [s] from the run's first sample.

    ``t_s`` (= ``force_t_s``), desired and actual E and ``ee_error_m = E_des - E`` [m], the commanded
    ``force_N`` [N] are sampled at the stamps present on every topic they join: a sample missing on one is
    left out of all (never interpolated) and shows in ``gaps_s`` (``(start, end)`` [s]). ``joint_t_s``,
    ``joint_q_m``: the measured sliders (may be empty); ``period_s``: of the joined samples (a multiple of the
    control period if decimated); ``checks``: per topic; ``info``: free-form facts (bag, counts, parameters).
    """

    label: str
    t_s: np.ndarray
    ee_desired_m: np.ndarray
    ee_actual_m: np.ndarray
    ee_error_m: np.ndarray
    force_t_s: np.ndarray
    force_N: np.ndarray
    geometry: Geometry = field(default_factory=Geometry)
    force_limit_N: tuple = field(default_factory=lambda: tuple(ActuatorLimits().force_limit_N))
    joint_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    joint_q_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    period_s: float = field(default_factory=lambda: Rates().control_period_s)
    gaps_s: list = field(default_factory=list)
    checks: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def magnification(self) -> np.ndarray:
        """``dE/dp`` per axis: the diagonal of the kinematics' constant Jacobian (eqs. 9-10)."""
        return np.diag(PantographKinematics(self.geometry).jacobian).copy()

    @property
    def joint_error_m(self) -> np.ndarray:
        """Slider-space error ``q_des - q`` [m] (exact: the kinematics are linear)."""
        return self.ee_error_m / self.magnification


def series_metrics(run: RunSeries, transient_s: float = DEFAULT_TRANSIENT_S) -> RunMetrics:
    """The core's :func:`~pantograph_control.core.closed_loop.compute_metrics` of a run (as in-process runs);
    the start window is ``transient_s`` [s] from the first sample."""
    if len(run.t_s) == 0:
        raise ReportError(f"{run.label}: no samples to measure")
    if len(run.force_N) != len(run.t_s):
        raise ReportError(f"{run.label}: {len(run.force_N)} force samples for {len(run.t_s)} end-effector "
                          "samples; the metrics need both at the same instants")
    return compute_metrics(run.t_s - run.t_s[0], run.ee_actual_m, run.ee_desired_m, run.force_N,
                           run.period_s, run.force_limit_N, start_window_s=transient_s)


def _side_file(bag: Path, name: str, read):
    """``read(bag / name)`` of a file the recorder saved in the bag, or None (another tool's bag lacks it)."""
    try:
        return read(bag / name) if (bag / name).is_file() else None
    except Exception:  # a report without it is still a report
        return None


def _yaml(path: Path):
    import yaml

    return yaml.safe_load(path.read_text(encoding="utf-8"))


def check_stamps(stamps_by_topic: dict, messages: dict, period_ns: int,
                 clock_mode: str = "lockstep") -> tuple[list, int, int]:
    """The :class:`TopicCheck` of each control-rate topic over the run's span (the first stamp of any topic to
    the earliest last one) and the span's ends [ns]: lockstep against the topic's grid, real time by spacing."""
    start = min(int(s.min()) for s in stamps_by_topic.values())
    end = min(int(s.max()) for s in stamps_by_topic.values())
    checks = []
    for topic, stamps in stamps_by_topic.items():
        inside = stamps[(stamps >= start) & (stamps <= end)]
        samples, expected, gaps, off_grid, _ = _stream_check(inside, start, end, period_ns, clock_mode)
        checks.append(TopicCheck(topic, int(messages.get(topic, len(stamps))), samples, expected, gaps, off_grid))
    return checks, start, end


def _stream_check(stamps: np.ndarray, start: int, end: int, period_ns: int, clock_mode: str) -> tuple:
    """``(samples, expected, gaps [(first_ns, last_ns)], off-grid stamps, own period [ns])`` of a stream's sorted
    distinct ``stamps`` over ``[start, end]``: lockstep against its own period's grid (the period from the
    smallest step; the control period for one stamp), real time by spacing (:func:`.lost.spacing_gaps`)."""
    steps = np.diff(stamps)
    own = own_period_ns(int(steps.min()), period_ns) if len(steps) else period_ns
    if clock_mode != "lockstep":
        gaps, missing = spacing_gaps(stamps, own)
        return len(stamps), len(stamps) + missing, gaps, 0, own
    first = start if own == period_ns or len(stamps) == 0 else int(stamps[0])
    grid = np.arange(first, end + 1, own, dtype=np.int64)
    present = np.isin(grid, stamps)
    edges = np.diff(np.concatenate([[0], (~present).astype(np.int8), [0]]))  # +1, -1 where a run of misses starts, ends
    gaps = [(int(grid[a]), int(grid[b - 1])) for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1))]
    return int(present.sum()), len(grid), gaps, int(np.count_nonzero((stamps - first) % own)), own


def _read_messages(bag: Path, namespace: str) -> tuple[dict, dict, dict]:
    """``(wanted {key: topic}, message counts by topic, {key: [(stamp, receive time, xyz)]})`` of a bag."""
    from rosbags.highlevel import AnyReader

    wanted = dict(zip(REQUIRED_TOPICS, resolve_topics(REQUIRED_TOPICS, namespace)))
    try:
        reader = AnyReader([bag])
        reader.open()
    except Exception as exc:
        raise ReportError(f"{bag}: not a readable rosbag2/rosbag1 bag: {exc}") from exc
    try:
        found = {c.topic: c.msgtype for c in reader.connections}
        counts: dict[str, int] = {}
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        _check_required(bag, namespace, wanted, found, counts)
        (true_topic,) = resolve_topics([TRUE_END_EFFECTOR_TOPIC], namespace)
        if counts.get(true_topic, 0):
            wanted[TRUE_END_EFFECTOR_TOPIC] = true_topic
        topic_of = {v: k for k, v in wanted.items()}
        data: dict[str, list] = {k: [] for k in wanted}
        connections = [c for c in reader.connections if c.topic in topic_of]
        for connection, log_ns, raw in reader.messages(connections=connections):
            key = topic_of[connection.topic]
            msg = reader.deserialize(raw, connection.msgtype)
            if key in ("desired_end_effector", "actual_end_effector", TRUE_END_EFFECTOR_TOPIC):
                value = (msg.point.x, msg.point.y, msg.point.z)
            elif key == "tracking_error":
                value = (msg.vector.x, msg.vector.y, msg.vector.z)
            elif key == "force_command":
                value = _by_name(msg.name, msg.effort, "force_command effort")
            else:
                value = _by_name(msg.name, msg.position, "joint_states position")
            stamp = msg.header.stamp
            data[key].append((int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec), log_ns, value))
    finally:
        reader.close()
    return wanted, counts, data


def _check_required(bag: Path, namespace: str, wanted: dict, found: dict, counts: dict) -> None:
    """A ReportError naming the required topics absent or empty, what the bag holds and a namespace hint."""
    missing = [topic for topic in wanted.values() if counts.get(topic, 0) == 0]
    if not missing:
        return
    listing = ", ".join(f"{t} ({found[t]}, {counts[t]} msgs)" for t in sorted(found)) or "nothing"
    # The namespace(s) under which the bag does hold the state topic: what --namespace should say.
    suffix = "/" + REQUIRED_TOPICS[0]
    others = sorted({t[: -len(suffix)] or "/" for t in found if t.endswith(suffix)} - {namespace})
    hint = f" (recorded under another namespace? try --namespace {others[0]})" if others else ""
    raise ReportError(
        f"{bag}: missing topic(s) {', '.join(missing)} (absent or empty){hint}; "
        f"the report needs {', '.join(wanted.values())}; the bag holds: {listing}"
    )


def _join(bag: Path, series: dict, wanted: dict, joined: tuple, counts: dict, rates: Rates, clock_mode: str,
          allow_gaps: bool | None) -> tuple[list, np.ndarray, list, float]:
    """``(checks, the stamps present on every joined topic, gaps [ns], own period [s])`` of header-stamped series."""
    period_ns = int(round(rates.control_period_s * 1e9))
    checks, first_ns, last_ns = check_stamps({wanted[k]: series[k][0] for k in series}, counts, period_ns,
                                             clock_mode)
    faulty = [c for c in checks if c.missing or c.off_grid]
    if faulty and not (clock_mode != "lockstep" if allow_gaps is None else allow_gaps):
        raise ReportError(
            f"{bag}: a lockstep bag must hold every control period, but "
            + "; ".join(f"{c.topic} misses {c.missing} of {c.expected} samples"
                        + (f" and has {c.off_grid} stamps off the {period_ns} ns grid" if c.off_grid else "")
                        + (f" (first gap at t = {(c.gaps_s[0][0] - first_ns) * 1e-9:.4f} s)" if c.gaps_s else "")
                        for c in faulty)
            + ". The recording lost messages: record again (pantograph_record --clock-mode lockstep subscribes "
              "before the nodes start); --allow-gaps reports it anyway with the gaps flagged.")
    common = series[joined[0]][0]
    for key in joined[1:]:
        common = np.intersect1d(common, series[key][0])
    common = common[(common >= first_ns) & (common <= last_ns)]
    gaps_ns, own_period_s = [], rates.control_period_s
    if len(common):  # the joined series' own period (every n-th control period if decimated)
        _, expected, gaps_ns, _, own_ns = _stream_check(common, first_ns, last_ns, period_ns, clock_mode)
        own_period_s = own_ns * 1e-9 if expected > 1 or clock_mode != "lockstep" else own_period_s
    return checks, common, gaps_ns, own_period_s


def read_bag(bag, *, namespace: str = "/pantograph", label: str | None = None,
             t0_ns: int | None = None, allow_gaps: bool | None = None) -> RunSeries:
    """Read one bag into a :class:`RunSeries`, its stamps checked against the control period.

    ``t0_ns``: the time origin [ns] (default the run's first sample); ``allow_gaps``: accept missing
    samples (flagged, never interpolated; default: in real time only).

    Raises
    ------
    ReportError
        A required topic missing or empty (naming it and what the bag holds), or a lockstep bag with gaps.
    """
    bag = Path(bag)
    if not bag.exists():
        raise ReportError(f"{bag}: no such bag")
    wanted, counts, data = _read_messages(bag, namespace)
    use_header = any(stamp != 0 for stamp, _, _ in data["tracking_error"])
    series = {key: _by_stamp(rows, 0 if use_header else 1) for key, rows in data.items()}
    settings = _side_file(bag, "params.yaml", load_settings)
    custom = _side_file(bag, "metadata.yaml", lambda p: _yaml(p)["rosbag2_bagfile_information"].get("custom_data"))
    custom = custom or {}
    geometry, limits, rates = (Geometry(), ActuatorLimits(), Rates()) if settings is None else (
        settings.geometry, settings.actuators, settings.rates)
    plant = _side_file(bag, "effective_parameters.yaml", lambda p: plant_parameters(_yaml(p) or {})) or {}
    clock_mode = run_clock_mode(custom.get("pantograph.clock_mode"), plant.get("clock_mode"), counts)
    measured = TRUE_END_EFFECTOR_TOPIC not in series
    actual_key = "actual_end_effector" if measured else TRUE_END_EFFECTOR_TOPIC
    error_against = ("controller actual_end_effector (measured sliders)" if measured
                     else f"plant {TRUE_END_EFFECTOR_TOPIC} (simulated, noise-free)")
    joined = ("desired_end_effector", actual_key, "force_command")
    if use_header:
        checks, common, gaps_ns, own_period_s = _join(bag, series, wanted, joined, counts, rates, clock_mode,
                                                      allow_gaps)
    else:  # no header stamps: receive times cannot be joined exactly; the error topic's own samples
        checks, common, gaps_ns, own_period_s = [], series["tracking_error"][0], [], rates.control_period_s
    if len(common) == 0:
        raise ReportError(f"{bag}: no instant has a sample on every one of {', '.join(wanted[k] for k in joined)}")
    desired = _at(series["desired_end_effector"], common)
    actual = _at(series[actual_key], common)
    t0 = int(common[0]) if t0_ns is None else int(t0_ns)
    rel = lambda ns: (np.asarray(ns, dtype=np.int64) - t0) * 1e-9  # noqa: E731
    spans = lambda gaps: [(float(rel(a)), float(rel(b))) for a, b in gaps]  # noqa: E731
    t_q, q = series["joint_states"]
    lost_by_recorder = custom.get("pantograph.lost_total")
    return RunSeries(
        label=label or bag.name, t_s=rel(common), ee_desired_m=desired, ee_actual_m=actual,
        ee_error_m=desired - actual, force_t_s=rel(common), force_N=_at(series["force_command"], common),
        geometry=geometry, force_limit_N=tuple(limits.force_limit_N), joint_t_s=rel(t_q), joint_q_m=q,
        period_s=own_period_s, gaps_s=spans(gaps_ns),
        checks=[TopicCheck(c.topic, c.messages, c.samples, c.expected, spans(c.gaps_s), c.off_grid) for c in checks],
        info={"bag": str(bag), "message_counts": {k: len(v) for k, v in data.items()},
              "time_base": "header.stamp" if use_header else "bag receive time",
              "error_against": error_against, "clock_mode": clock_mode,
              "lost_by_recorder": None if lost_by_recorder is None else int(lost_by_recorder),
              "payload_kg": None if settings is None else settings.payload_kg},
    )


def _by_stamp(rows: list, index: int) -> tuple[np.ndarray, np.ndarray]:
    """(sorted distinct stamps, values): a re-sent message (same stamp) counts once, its first copy."""
    t = np.array([r[index] for r in rows], dtype=np.int64)
    v = np.array([r[2] for r in rows], dtype=float).reshape(-1, 3)
    t, first = np.unique(t, return_index=True)
    return t, v[first]


def _at(series: tuple[np.ndarray, np.ndarray], stamps: np.ndarray) -> np.ndarray:
    """Values of a (stamps, values) series at ``stamps``, each of which it holds (no interpolation)."""
    t, v = series
    return v[np.searchsorted(t, stamps)]


def trim(run: RunSeries, end_s: float) -> RunSeries:
    """The run up to ``end_s`` [s] (a recording usually goes on after the trajectory's end)."""
    keep, q_keep = run.t_s <= end_s + 1e-9, run.joint_t_s <= end_s + 1e-9
    sampled = ("t_s", "ee_desired_m", "ee_actual_m", "ee_error_m", "force_t_s", "force_N")
    return dataclasses.replace(run, **{name: getattr(run, name)[keep] for name in sampled},
                               joint_t_s=run.joint_t_s[q_keep], joint_q_m=run.joint_q_m[q_keep],
                               gaps_s=[g for g in run.gaps_s if g[0] <= end_s + 1e-9])


def _by_name(names, values, what: str):
    """(x, y, z) ordered by joint name, so a publisher's ordering does not matter."""
    values = list(values)
    names = list(names)
    if not names:
        if len(values) != 3:
            raise ReportError(f"{what}: expected 3 values, got {len(values)}")
        return tuple(values)
    try:
        return tuple(values[names.index(n)] for n in ("slider_x", "slider_y", "slider_z"))
    except (ValueError, IndexError) as exc:
        raise ReportError(f"{what}: names {names} lack slider_x/y/z or values: {exc}") from None
