"""Record the pantograph's topics to a standard rosbag2 (MCAP storage), with the run's parameters.

The bag is what ``ros2 bag record -s mcap`` writes in Jazzy: a directory with
``metadata.yaml`` (rosbag2 version 9) and ``<name>.mcap`` whose schemas embed
the full message definitions, so ``ros2 bag info/play``, Foxglove, the ``mcap``
tools and ``rosbags`` all read it. Writing is done by ``rosbags`` (no rosbag2
needed); the messages are taken from rclpy subscriptions created with
``raw=True``, so the serialized CDR bytes are written exactly as received,
never deserialized and serialized again.

Beside ``metadata.yaml`` the bag directory also holds

* ``params.yaml``: a copy of the parameter file of the run (``--params-file``);
* ``effective_parameters.yaml``: the parameters each node reported through its
  parameter services when it appeared (``at_start``) and when the recording
  stopped (``at_end``), what changed between the two (``changed``), and the nodes
  that never answered (``unanswered``, with the reason). Each node is asked with
  a timeout and retries, from a thread and node of its own, so a slow or dead
  node delays only its own entry.

Metadata: ``ros_distro`` is the distro of the message definitions (``jazzy``),
as rosbag2 writes it. ``custom_data`` holds ``pantograph.lost_messages`` (JSON
``{topic: count}``) and ``pantograph.lost_total``: the samples of the
control-rate topics that never reached the recorder, counted from gaps in their
header stamps against the control period (``period_s``: the parameter file's
``rates.control_hz``): in lockstep on each topic's exact grid, in real time on
the spacing of its stamps, as the report checks them (:func:`.lost.run_clock_mode`
tells the two apart). A lockstep run records none; a real-time run (best effort,
depth 1) may, and says so.

Timestamps
    ``stamp="receive"`` (default, as ``ros2 bag record``): the recorder's
    wall-clock receive time [ns since epoch]. ``stamp="header"``: the message's
    own ``header.stamp`` (or ``clock`` of ``rosgraph_msgs/Clock``), read from
    the first 8 bytes of the CDR payload without deserializing (both are the
    first field of their message, so they sit right after the 4-byte
    encapsulation header); messages without such a stamp fall back to the
    receive time. Header time is deterministic in lockstep (simulated time),
    receive time is what a replay in real time needs. Caveat: with ``header``, topics
    stamped by different clocks (``/diagnostics`` is stamped with wall time even
    in lockstep) make the bag's start and duration span both clocks; the
    experiment therefore records with receive time and reads the header stamps.

QoS
    Like rosbag2's QoS adaptation: a topic is subscribed only once it has a
    publisher (its type is needed), with *reliable, keep all* if every publisher then
    offers reliable and *best effort* (depth ``depth``) otherwise (a best-effort reader matches
    both kinds of writer, a reliable one would not match a best-effort writer),
    and *transient local* if every publisher offers transient local (so the
    latched ``trajectory`` window is received even if it was published before
    the recorder joined; a transient-local reader would not match a volatile
    writer). A reliable reader keeps all: a keep-last reader history drops what
    the callback has not taken yet. The publishers' offered profiles
    are stored per topic in the bag's metadata (``offered_qos_profiles``), as
    rosbag2 does, so a replay can offer the same QoS.

Threads
    The subscriptions' callbacks (rclpy's C++ EventsExecutor when available, for
    its low overhead per message) only queue the serialized message; one writer
    thread owns the rosbags writer from open to close (sqlite3 objects must stay in
    the thread that made them) and does all the disk work.

Shutdown
    SIGINT, SIGTERM and ``--duration`` all end in :meth:`BagRecorder.stop`,
    which stops the subscriptions and closes the bag (writes the MCAP summary
    and ``metadata.yaml``). ``atexit`` closes it too if the process leaves in
    another way. Only SIGKILL or a power loss can leave an unclosed bag: its
    messages up to the last complete MCAP chunk (1 MiB) can then be recovered
    with ``pantograph_record --recover BAG`` (rewritten into a new, complete bag).

Modules: :mod:`.topics` (the topics and the QoS subscribed with), :mod:`.writer` (the rosbags
writer), :mod:`.lost` (header stamps and lost-sample counting), :mod:`.parameters` (the parameter
snapshots), :mod:`.recorder` (``BagRecorder`` and its threads), :mod:`.recover` (``--recover``),
:mod:`.cli` (``pantograph_record``).
"""

from pantograph_control.tools.recording.topics import (
    ARCHITECTURE_TOPICS,
    CONTROL_RATE_TOPICS,
    instance_topics,
    resolve_topics,
    architecture_subscriptions,
)
from pantograph_control.tools.recording.writer import ROS_DISTRO, bag_writer
from pantograph_control.tools.recording.lost import (
    GAP_SPACING, header_stamp_ns, RecorderStats, missing_in_steps, own_period_ns, run_clock_mode, spacing_gaps,
    _GapCounter,
)
from pantograph_control.tools.recording.recorder import BagRecorder
from pantograph_control.tools.recording.recover import recover_bag
from pantograph_control.tools.recording.cli import main

__all__ = [
    "ARCHITECTURE_TOPICS",
    "CONTROL_RATE_TOPICS",
    "ROS_DISTRO",
    "BagRecorder",
    "bag_writer",
    "RecorderStats",
    "recover_bag",
    "architecture_subscriptions",
    "main",
]
