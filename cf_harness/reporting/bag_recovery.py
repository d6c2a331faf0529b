"""Recover a rosbag2 MCAP bag whose writer was killed (no footer, no metadata.yaml).

The recorder's bag is written in MCAP chunks of about 1 MiB; the chunk being filled lives in
memory until it is full or the bag is closed. After a SIGKILL the file therefore ends with
whole chunks and perhaps a partly written one, and no summary, footer or ``metadata.yaml``.
This module scans the file record by record, keeps every complete chunk's schemas, channels
and messages, stops at the first incomplete record, and writes them as a new, complete bag:
what ``ros2 bag reindex`` does for rosbag2, for readers (rosbags) that need the footer too.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x03, 0x04, 0x05, 0x06


class BagRecoveryError(ValueError):
    """The file is not an MCAP file this module can recover."""


@dataclass
class RecoveredContent:
    """What a truncated MCAP file still holds."""

    schemas: dict[int, str] = field(default_factory=dict)  # id -> message type
    channels: dict[int, tuple[str, int]] = field(default_factory=dict)  # id -> (topic, schema)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)  # channel, time, data
    complete_chunks: int = 0
    bytes_dropped: int = 0


def _records(data: bytes | memoryview, position: int):
    """Yield (opcode, body) of every complete record from ``position``; then the stop offset."""
    while position + 9 <= len(data):
        opcode = data[position]
        (length,) = struct.unpack_from("<Q", data, position + 1)
        end = position + 9 + length
        if end > len(data):
            break
        yield opcode, memoryview(data)[position + 9 : end]
        position = end
    yield None, position


def _string(body: memoryview, offset: int) -> tuple[str, int]:
    (length,) = struct.unpack_from("<I", body, offset)
    return bytes(body[offset + 4 : offset + 4 + length]).decode(), offset + 4 + length


def _read_inner(body: memoryview, content: RecoveredContent) -> None:
    """Schemas, channels and messages of one chunk's (uncompressed) records."""
    for opcode, record in _records(body, 0):
        if opcode is None:
            return
        if opcode == OP_SCHEMA:
            (schema_id,) = struct.unpack_from("<H", record, 0)
            content.schemas[schema_id] = _string(record, 2)[0]
        elif opcode == OP_CHANNEL:
            channel_id, schema_id = struct.unpack_from("<HH", record, 0)
            content.channels[channel_id] = (_string(record, 4)[0], schema_id)
        elif opcode == OP_MESSAGE:
            channel_id, _sequence, log_time, _publish_time = struct.unpack_from("<HIQQ", record, 0)
            content.messages.append((channel_id, log_time, bytes(record[22:])))


def scan(path: Path) -> RecoveredContent:
    """Everything in the complete chunks of the MCAP file at ``path``."""
    data = path.read_bytes()
    if not data.startswith(MAGIC):
        raise BagRecoveryError(f"{path} is not an MCAP file")
    content = RecoveredContent()
    for opcode, body in _records(data, len(MAGIC)):
        if opcode is None:
            content.bytes_dropped = len(data) - body
            break
        if opcode in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
            wrapped = struct.pack("<BQ", opcode, len(body)) + bytes(body)
            _read_inner(memoryview(wrapped), content)
        elif opcode == OP_CHUNK:
            offset = 28
            compression, offset = _string(body, offset)
            (size,) = struct.unpack_from("<Q", body, offset)
            if compression:
                raise BagRecoveryError(
                    f"{path}: compressed chunks ({compression}) are not "
                    "supported; the recorder writes them uncompressed"
                )
            _read_inner(body[offset + 8 : offset + 8 + size], content)
            content.complete_chunks += 1
    return content


def recover_bag(bag: str | Path, out: str | Path) -> RecoveredContent:
    """Write the recoverable part of the bag folder ``bag`` as a complete bag at ``out``."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from cf_harness.reporting.bags import typestore_with_cf_msgs

    bag, out = Path(bag), Path(out)
    files = sorted(bag.glob("*.mcap")) if bag.is_dir() else [bag]
    if not files or not files[0].is_file():
        raise BagRecoveryError(f"no .mcap file in {bag}")
    if out.exists():
        raise BagRecoveryError(f"output {out} already exists")
    store = typestore_with_cf_msgs()
    content = RecoveredContent()
    for path in files:
        part = scan(path)
        offset = max(content.channels, default=0)
        content.schemas.update(part.schemas)
        content.channels.update({c + offset: v for c, v in part.channels.items()})
        content.messages += [(c + offset, t, d) for c, t, d in part.messages]
        content.complete_chunks += part.complete_chunks
        content.bytes_dropped += part.bytes_dropped
    unknown = {content.schemas[s] for _, s in content.channels.values()} - set(store.fielddefs)
    if unknown:
        raise BagRecoveryError(f"unknown message types: {', '.join(sorted(unknown))}")
    writer = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    try:
        connections = {}
        for _channel_id, (topic, schema_id) in sorted(content.channels.items()):
            if topic not in connections:
                connections[topic] = writer.add_connection(
                    topic, content.schemas[schema_id], typestore=store
                )
        for channel_id, timestamp, data in content.messages:
            writer.write(connections[content.channels[channel_id][0]], timestamp, data)
    finally:
        writer.close()
    return content
