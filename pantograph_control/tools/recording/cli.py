"""``pantograph_record``: the command line of the recorder."""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
import time
from typing import Sequence

from pantograph_control.core.settings import load_settings
from pantograph_control.tools.recording.lost import GAP_SPACING
from pantograph_control.tools.recording.recorder import BagRecorder
from pantograph_control.tools.recording.topics import architecture_subscriptions, instance_topics
from pantograph_control.tools.recording.writer import recover_bag


def _print_stats(recorder: BagRecorder, stats, output: str) -> None:
    """What the bag holds, what never came, what was lost (stderr)."""
    for topic, count in sorted(stats.message_counts.items()):
        print(f"  {topic}: {count} messages", file=sys.stderr)
    if stats.missing_topics:
        print(f"  never received: {', '.join(stats.missing_topics)}", file=sys.stderr)
    for topic, why in stats.skipped_topics.items():
        print(f"  skipped {topic}: {why}", file=sys.stderr)
    if recorder.period_s is None:
        print("  lost samples: not counted (no control rate: pass --control-hz or --params-file)", file=sys.stderr)
    else:
        lost = ", ".join(f"{t}: {n}" for t, n in sorted(stats.lost_counts.items()) if n) or "none"
        rule = "on each topic's grid" if stats.clock_mode == "lockstep" else f"steps > {GAP_SPACING:g} own periods"
        print(f"  lost samples (gaps in the header stamps, {stats.clock_mode}: {rule}): {lost}", file=sys.stderr)
    print(f"closed {output} ({stats.total} messages)", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """``pantograph_record``: record the pantograph's topics to a rosbag2 until stopped."""
    parser = argparse.ArgumentParser(prog="pantograph_record", description=main.__doc__)
    parser.add_argument("-o", "--output", help="bag directory to create (default: pantograph_<time>)")
    parser.add_argument("topics", nargs="*", help="topics (default: every topic of docs/architecture.md)")
    parser.add_argument("-a", "--all", action="store_true", help="also record every discovered topic")
    parser.add_argument("--namespace", default="/pantograph",
                        help="namespace of relative topics; another namespace than /pantograph also holds the "
                             "instance's clock and diagnostics (as pantograph_launch --namespace remaps them)")
    parser.add_argument("--params-file", help="parameter file of the run, copied into the bag")
    parser.add_argument("-s", "--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--stamp", choices=("receive", "header"), default="receive",
                        help="bag timestamp: receive time (as ros2 bag record) or header.stamp")
    parser.add_argument("-d", "--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--clock-mode", choices=("realtime", "lockstep"),
                        help="subscribe the architecture topics at once with the nodes' QoS of this mode, "
                             "before their publishers exist (so a lockstep run is recorded from t = 0), and "
                             "count lost samples by its rule; default: subscribe each topic when discovered, "
                             "adapting to its publishers, and take the mode from the plant's parameters or /clock")
    parser.add_argument("--control-hz", type=float,
                        help="control rate [Hz] of the 1 kHz topics, to count lost samples "
                             "(default: rates.control_hz of --params-file; without either, losses are not counted)")
    parser.add_argument("--recover", metavar="BAG", help="rewrite an unclosed MCAP bag into --output")
    args = parser.parse_args(argv)
    if args.control_hz is not None and not args.control_hz > 0:
        parser.error(f"--control-hz must be a positive rate [Hz], got {args.control_hz}")

    if args.recover:
        output = args.output or f"{args.recover.rstrip('/')}_recovered"
        count = recover_bag(args.recover, output)
        print(f"recovered {count} messages into {output}")
        return 0

    output = args.output or time.strftime("pantograph_%Y_%m_%d-%H_%M_%S")
    known = architecture_subscriptions(args.clock_mode) if args.clock_mode else None
    topics = args.topics or None
    if topics is None:
        topics, known = instance_topics(args.namespace, known)
    period_s = 1.0 / args.control_hz if args.control_hz else None
    if period_s is None and args.params_file:
        with contextlib.suppress(Exception):  # an unreadable file is reported when it is copied, not here
            period_s = load_settings(args.params_file).rates.control_period_s
    recorder = BagRecorder(output, topics, all_topics=args.all, namespace=args.namespace, params_file=args.params_file,
                           storage=args.storage, stamp=args.stamp, known_topics=known,
                           custom_data={"pantograph.clock_mode": args.clock_mode} if args.clock_mode else None,
                           period_s=period_s)
    done = threading.Event()
    # Signals only set a flag: closing the bag happens in the main thread, never inside a handler.
    signal.signal(signal.SIGINT, lambda *_: done.set())
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    recorder.start()
    print(f"recording {', '.join(recorder.topics)}{' and all others' if args.all else ''} "
          f"into {output} (Ctrl-C to stop)", file=sys.stderr)
    done.wait(timeout=args.duration)
    _print_stats(recorder, recorder.stop(), output)
    return 0

