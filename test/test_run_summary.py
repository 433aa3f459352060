"""The end-of-run summary: the controller's tracking-error accumulator and ``pantograph_launch``'s lines."""

import math

import numpy as np
import pytest

from pantograph_control.core.run_summary import (NOT_RECORDED, PHRASES, TrackingErrorStats, launch_summary,
                                                 parse_summaries, phrase)

#: Run-summary lines as the nodes print them at their stop (real time, one goal refused, the brake engaged twice).
NODE_LINES = [
    "[plant] [INFO] [1.0] [pantograph.plant_node]: started",
    "[plant] plant_node: run summary: 12.0 s simulated; brake engaged 2 time(s), released 1; "
    "3 command(s) of a second source refused; fell behind real time 2 time(s); never overloaded",
    "[controller] controller_node: run summary: 11800 commands; 120 of 12000 states unanswered (1.0 %); "
    "tracking error max 0.1520 mm, RMS 0.0410 mm over 1180 samples; 1 window(s) refused; "
    "OVERLOADED 1 time(s), 2.0 s in all; last: tick 900 us",
    "[trajectory] trajectory_node: run summary: 4 command(s) accepted, 1 refused; 0 window(s) refused",
]


def test_tracking_error_stats_give_the_max_and_rms_of_the_error_norm():
    stats = TrackingErrorStats()
    assert (stats.samples, stats.max_m, stats.rms_m) == (0, 0.0, 0.0)
    errors = np.array([[3e-4, 4e-4, 0.0], [0.0, 0.0, 1e-4], [-1e-4, 0.0, 0.0]])  # norms 0.5, 0.1, 0.1 mm
    for e in errors:
        stats.add(e)
    norms = np.linalg.norm(errors, axis=1)
    assert stats.samples == 3
    assert stats.max_m == pytest.approx(norms.max())
    assert stats.rms_m == pytest.approx(math.sqrt(np.mean(norms ** 2)))
    assert stats.phrase() == "tracking error max 0.5000 mm, RMS 0.3000 mm over 3 samples"
    with pytest.raises(ValueError, match="finite"):
        stats.add([float("nan"), 0.0, 0.0])


def test_the_phrases_the_nodes_write_are_the_ones_the_launcher_reads():
    values = {"commands": 7, "unanswered": 1, "states": 8, "max_mm": 0.25, "rms_mm": 0.125, "samples": 7,
              "simulated_s": 1.5, "brake_engaged": 2, "brake_released": 1, "second_source_refused": 3,
              "goals_accepted": 4, "goals_refused": 5, "windows_refused": 6, "overloads": 9, "real_time_losses": 2}
    line = "x_node: run summary: " + "; ".join(phrase(kind, **values) for kind in PHRASES)
    assert parse_summaries([line]) == {"x_node": {k: float(v) for k, v in values.items()}}


def test_launch_summary_from_node_lines_is_a_few_aligned_lines():
    parsed = parse_summaries(NODE_LINES)
    assert set(parsed) == {"plant_node", "controller_node", "trajectory_node"}
    lines = launch_summary(parsed, "three processes, realtime", 13.04, lockstep=False,
                           bag="out/bag (9 messages)", report="out/report/report.md")
    rows = {line.split()[1]: line for line in lines[1:]}
    assert lines[0] == "[pantograph_launch] summary:"
    assert list(rows) == ["ran", "for", "tracking", "unanswered", "brake", "refused", "overloaded", "bag", "report"]
    assert len({line.index(line.split()[2]) for line in lines[1:]}) == 1  # the values start in one column
    assert rows["for"].endswith("13.0 s of wall time, 12.0 s simulated")
    assert rows["tracking"].endswith("max 0.152 mm, RMS 0.041 mm (|E_des - E|, 1180 samples)")
    assert rows["unanswered"].endswith("120 of 12000 states (1.0 %)")
    assert rows["brake"].endswith("engaged 2 time(s), released 1")
    assert rows["refused"].endswith("4 command(s): 1 goal(s) or waypoint(s) of 5, 3 of a second source; "
                                    "1 setpoint window(s)")
    assert rows["overloaded"].endswith("controller_node 1 time(s), plant_node fell behind real time 2 time(s)")
    assert rows["bag"].endswith("out/bag (9 messages)") and rows["report"].endswith("out/report/report.md")


def test_launch_summary_without_recording_or_summaries_says_what_is_missing():
    lines = launch_summary({}, "composed (one process), lockstep", 1.0, lockstep=True)
    rows = {line.split()[1]: line for line in lines[1:]}
    assert rows["bag"].endswith(NOT_RECORDED) and rows["report"].endswith(NOT_RECORDED)
    assert NOT_RECORDED == "not recorded (use --record DIR)"
    assert "not reported" in rows["tracking"] and "not reported" in rows["brake"]
    lockstep = launch_summary(parse_summaries(NODE_LINES[2:3]), "x", 1.0, lockstep=True)
    assert "120 of 12000" in lockstep[4]  # a count the controller gives wins over the lockstep rule
    only_commands = launch_summary({"controller_node": {"commands": 5.0}}, "x", 1.0, lockstep=True)
    assert only_commands[4].endswith("none (lockstep answers every state)")
