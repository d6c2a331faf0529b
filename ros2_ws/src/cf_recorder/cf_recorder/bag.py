"""A rosbag2 bag with MCAP storage written from serialized (CDR) messages, via rosbags."""
from __future__ import annotations

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore, get_types_from_msg


def typestore_with_cf_msgs():
    """The Jazzy typestore plus cf_msgs, read from the installed .msg files."""
    store = get_typestore(Stores.ROS2_JAZZY)
    share = Path(get_package_share_directory("cf_msgs")) / "msg"
    types = {}
    for path in sorted(share.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"cf_msgs/msg/{path.stem}"))
    store.register(types)
    return store


class BagWriter:
    """Open a bag folder, add topics, write raw messages, close (idempotent)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"bag folder {self.path} already exists")
        self.typestore = typestore_with_cf_msgs()
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.connections: dict[str, object] = {}
        self.closed = False

    def add_topic(self, topic: str, msgtype: str) -> None:
        self.connections[topic] = self.writer.add_connection(topic, msgtype,
                                                             typestore=self.typestore)

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        if not self.closed:
            self.writer.write(self.connections[topic], timestamp_ns, data)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.writer.close()
