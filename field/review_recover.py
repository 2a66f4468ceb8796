"""The readable part of a truncated run log (a run that crashed before closing its MCAP).

A finished log ends with a summary section and a footer; a run killed mid-write leaves
neither, and the indexed reader refuses the file. The records before the cut are still
valid MCAP (MCAP spec, "Records": a stream of length-prefixed records), so
``recover`` streams them and writes every schema, channel and complete message into a
new, finished MCAP file that ``field.review`` then reads as usual. Messages of the last,
unfinished chunk are lost; the count of recovered messages is returned.
"""

from __future__ import annotations

import struct
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer


def recover(path: Path, out: Path) -> int:
    """Copy the complete messages of ``path`` into the finished log ``out``; how many."""
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    count = 0
    with path.open("rb") as src, out.open("wb") as dst:
        writer = Writer(dst)
        writer.start(profile="ros2", library="fieldstack review (recovered)")
        try:
            for record in StreamReader(src).records:
                if isinstance(record, Schema):
                    schemas[record.id] = writer.register_schema(
                        record.name, record.encoding, record.data
                    )
                elif isinstance(record, Channel) and record.schema_id in schemas:
                    channels[record.id] = writer.register_channel(
                        record.topic, record.message_encoding, schemas[record.schema_id]
                    )
                elif isinstance(record, Message) and record.channel_id in channels:
                    writer.add_message(
                        channels[record.channel_id],
                        log_time=record.log_time,
                        data=record.data,
                        publish_time=record.publish_time,
                        sequence=record.sequence,
                    )
                    count += 1
        except (McapError, struct.error):
            pass  # the cut: everything before it has been copied
        writer.finish()
    return count
