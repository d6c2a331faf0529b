"""A rosbag2 bag with MCAP storage written from serialized (CDR) messages, via rosbags."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from rosbags.rosbag2 import StoragePlugin, Writer

if TYPE_CHECKING:
    from rosbags.interfaces import Connection

from cf_harness.reporting.bags import typestore_with_cf_msgs


class BagWriter:
    """Open a bag folder, add topics, write raw messages, close (idempotent)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"bag folder {self.path} already exists")
        self.typestore = typestore_with_cf_msgs()
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.connections: dict[str, Connection] = {}
        self.closed = False

    def add_topic(self, topic: str, msgtype: str) -> None:
        self.connections[topic] = self.writer.add_connection(
            topic, msgtype, typestore=self.typestore
        )

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        if not self.closed:
            self.writer.write(self.connections[topic], timestamp_ns, data)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.writer.close()
