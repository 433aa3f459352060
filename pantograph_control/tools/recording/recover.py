"""Recovery of an unclosed MCAP bag (a recorder killed with SIGKILL) into a complete one."""

from __future__ import annotations

import struct
from pathlib import Path

from pantograph_control.tools.recording.writer import bag_writer


def recover_bag(broken, output) -> int:
    """Rewrite the complete chunks of an unclosed MCAP bag (no summary, no ``metadata.yaml``: a recorder
    killed with SIGKILL) into a new bag, read in streaming mode; the number of messages recovered."""
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader
    from rosbags.typesys import Stores, get_typestore

    broken = Path(broken)
    files = sorted(broken.glob("*.mcap")) if broken.is_dir() else [broken]
    if not files:
        raise FileNotFoundError(f"no .mcap file in {broken}")
    typestore = get_typestore(Stores.ROS2_JAZZY)
    count = 0
    with bag_writer(output, "mcap") as writer:
        connections = {}
        for path in files:
            with open(path, "rb") as stream:
                # Streaming, not seeking: there is no footer/summary to seek to.
                reader = NonSeekingReader(stream, validate_crcs=False)
                try:
                    for schema, channel, message in reader.iter_messages(log_time_order=False):
                        if channel.topic not in connections:
                            kwargs = {"typestore": typestore}
                            if schema is not None and schema.name not in typestore.fielddefs:
                                kwargs = {"msgdef": schema.data.decode(), "rihs01": "unknown"}
                            connections[channel.topic] = writer.add_connection(channel.topic, schema.name, **kwargs)
                        writer.write(connections[channel.topic], message.log_time, message.data)
                        count += 1
                except (McapError, EOFError, struct.error, ValueError):
                    pass  # the truncated tail: everything before it is kept
    return count
