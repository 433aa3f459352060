"""Record the pantograph's topics to a standard rosbag2 (MCAP or sqlite3), with the run's parameters.

What the bag holds, its QoS, stamps, threads, lost-sample counts and recovery: docs/reproducing.md
("The recorder"). Modules: :mod:`.topics`, :mod:`.writer` (and recovery), :mod:`.lost`, :mod:`.parameters`,
:mod:`.recorder` (``BagRecorder``), :mod:`.launched` (``pantograph_launch --record``), :mod:`.cli`.
"""

from pantograph_control.tools.recording.cli import main
from pantograph_control.tools.recording.recorder import BagRecorder
from pantograph_control.tools.recording.topics import ARCHITECTURE_TOPICS, architecture_subscriptions
from pantograph_control.tools.recording.writer import bag_writer

__all__ = ["ARCHITECTURE_TOPICS", "BagRecorder", "architecture_subscriptions", "bag_writer", "main"]
