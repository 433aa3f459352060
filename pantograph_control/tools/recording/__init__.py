"""Record the pantograph's topics to a standard rosbag2 (MCAP storage), with the run's parameters.

The bag is what ``ros2 bag record -s mcap`` writes in Jazzy (rosbag2 version 9, message definitions
embedded), written by ``rosbags`` from rclpy subscriptions with ``raw=True``: the CDR bytes are written
as received. Beside ``metadata.yaml`` the bag directory holds ``params.yaml`` (the run's parameter
file) and ``effective_parameters.yaml`` (each node's parameters when it appeared and at the stop,
what changed, who never answered). ``custom_data`` holds ``pantograph.lost_messages`` and
``pantograph.lost_total``: the control-rate samples that never reached the recorder, from gaps in their
header stamps (lockstep: on each topic's grid; real time: on the spacing of its stamps, as the report
checks them).

Timestamps: ``stamp="receive"`` (default, as ``ros2 bag record``) is the wall-clock receive time,
``stamp="header"`` the message's own ``header.stamp`` read from the CDR bytes (deterministic in
lockstep; topics stamped by different clocks then make the bag span both).

QoS: as rosbag2's adaptation, a topic is subscribed once it has a publisher: reliable and keep all if
every publisher offers reliable, else best effort; transient local if every publisher offers it (the
latched ``trajectory`` window). The offered profiles are stored per topic in the metadata.

Threads: the subscriptions' callbacks only queue; one writer thread owns the bag from open to close.
SIGINT, SIGTERM and ``--duration`` end in :meth:`BagRecorder.stop`, which closes the bag (``atexit``
too); an unclosed bag (SIGKILL) is recovered up to its last complete chunk by
``pantograph_record --recover BAG``.

Modules: :mod:`.topics` (the topics and the QoS), :mod:`.writer` (the rosbags writer and its thread),
:mod:`.lost` (stamps and lost-sample counting), :mod:`.parameters` (the parameter snapshots),
:mod:`.recorder` (``BagRecorder``), :mod:`.recover` (``--recover``), :mod:`.launched`
(``pantograph_launch --record``), :mod:`.cli` (``pantograph_record``).
"""

from pantograph_control.tools.recording.cli import main
from pantograph_control.tools.recording.recorder import BagRecorder
from pantograph_control.tools.recording.topics import ARCHITECTURE_TOPICS, architecture_subscriptions
from pantograph_control.tools.recording.writer import bag_writer

__all__ = ["ARCHITECTURE_TOPICS", "BagRecorder", "architecture_subscriptions", "bag_writer", "main"]
