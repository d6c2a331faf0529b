"""Scene server node: the run live in Foxglove, over its WebSocket protocol, without ROS on
the viewer's machine.

    ros2 run cf_recorder scene_server --ros-args -p port:=8765

Serves, with the ``foxglove-sdk`` server (bound to ``host``, 127.0.0.1 unless given):

- ``/traffic/road`` and ``/traffic/markers`` as ``foxglove.SceneUpdate`` (protobuf), made
  from the bridge's markers (``cf_recorder.foxglove_scene``; the bridge needs
  ``markers:=true``); the road is sent again to each client that subscribes to it, as the
  ROS topic is latched;
- ``/recorder/figures``: the recorder's running figures (JSON), for plot panels;
- ``/traffic/snapshot``: each step's snapshot (JSON), for a raw-message panel.

Open ``ws://HOST:PORT`` in Foxglove with ``docs/viz/foxglove_layout.json``. The node ends
with the episode (``/episode/end``) unless ``stay_after_episode``; a port in use is a
one-line error and exit 2.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import foxglove
from foxglove.channels import SceneUpdateChannel
from rclpy.node import Node
from std_msgs.msg import String, UInt64
from visualization_msgs.msg import MarkerArray

from cf_common.cdr import DecodeError, decode_snapshot, nanoseconds
from cf_common.parameters import declare_plain
from cf_common.process import limit_teardown, run_node, spin_events
from cf_common.qos import (
    EPISODE_END_QOS,
    EPISODE_END_TOPIC,
    FIGURES_TOPIC,
    MARKERS_QOS,
    MARKERS_TOPIC,
    ROAD_QOS,
    ROAD_TOPIC,
    SNAPSHOT_QOS,
    SNAPSHOT_TOPIC,
    in_namespace,
)
from cf_core.parameters import ParameterError
from cf_msgs.msg import TrafficSnapshot
from cf_recorder.foxglove_scene import plain, scene_update

SERVER_NAME = "car-following"


class RoadReplay(foxglove.ServerListener):
    """A foxglove ServerListener: the road again to each client subscribing to it."""

    def __init__(self, node: SceneServerNode) -> None:
        self.node = node

    def on_subscribe(self, client: Any, channel: Any) -> None:
        if channel.topic == self.node.road_topic and self.node.road is not None:
            self.node.road_channel.log(self.node.road)


class SceneServerNode(Node):
    """Subscribes to the markers and figures; serves them over Foxglove's WebSocket."""

    def __init__(self) -> None:
        super().__init__("scene_server")
        namespace = self.get_namespace()
        self.host = declare_plain(
            self, "host", "127.0.0.1", "address to serve on (0.0.0.0: every one)", read_only=True
        )
        self.port = declare_plain(
            self,
            "port",
            8765,
            "TCP port of the Foxglove WebSocket server (0: any free one, logged)",
            read_only=True,
            minimum=0,
            maximum=65535,
        )
        self.stay_after_episode = declare_plain(
            self,
            "stay_after_episode",
            False,
            "keep serving after the episode ends (/episode/end)",
            read_only=True,
        )
        self.episode_id = declare_plain(
            self,
            "episode_id",
            0,
            "the episode whose end ends the node (0: any)",
            read_only=True,
            minimum=0,
            maximum=2**63 - 1,
        )
        self.episode_over = False
        self.road_topic = in_namespace(ROAD_TOPIC, namespace)
        markers_topic = in_namespace(MARKERS_TOPIC, namespace)
        figures_topic = in_namespace(FIGURES_TOPIC, namespace)
        self.road: Any = None  # the last road SceneUpdate, sent again to each new subscriber
        self.road_channel = SceneUpdateChannel(self.road_topic)
        self.markers_channel = SceneUpdateChannel(markers_topic)
        self.figures_channel = foxglove.Channel(figures_topic, message_encoding="json")
        snapshot_topic = in_namespace(SNAPSHOT_TOPIC, namespace)
        self.snapshot_channel = foxglove.Channel(snapshot_topic, message_encoding="json")
        try:
            self.server = foxglove.start_server(
                name=SERVER_NAME, host=self.host, port=self.port, server_listener=RoadReplay(self)
            )
        except Exception as error:  # the SDK's error for a busy or bad address
            raise ParameterError(
                f"cannot serve Foxglove on {self.host}:{self.port}: {str(error).splitlines()[0]}"
            ) from None
        self.get_logger().info(f"Foxglove WebSocket on ws://{self.host}:{self.server.port}")
        self.create_subscription(MarkerArray, self.road_topic, self._on_road, ROAD_QOS)
        self.create_subscription(MarkerArray, markers_topic, self._on_markers, MARKERS_QOS)
        self.create_subscription(String, figures_topic, self._on_figures, 10)
        self.create_subscription(
            TrafficSnapshot, snapshot_topic, self._on_snapshot, SNAPSHOT_QOS, raw=True
        )
        self.create_subscription(
            UInt64, in_namespace(EPISODE_END_TOPIC, namespace), self._on_end, EPISODE_END_QOS
        )

    def _on_road(self, message: MarkerArray) -> None:
        self.road = scene_update(message)
        self.road_channel.log(self.road)

    def _on_markers(self, message: MarkerArray) -> None:
        stamp = message.markers[0].header.stamp if message.markers else None
        log_time = None if stamp is None else nanoseconds(stamp.sec, stamp.nanosec)
        self.markers_channel.log(scene_update(message), log_time=log_time)

    def _on_figures(self, message: String) -> None:
        try:
            figures = json.loads(message.data)
        except ValueError:
            self.get_logger().warning("figures that are not JSON dropped", throttle_duration_sec=5)
            return
        self.figures_channel.log(figures)

    def _on_snapshot(self, data: bytes) -> None:
        try:
            snapshot = decode_snapshot(data)
        except DecodeError:
            self.get_logger().warning(
                "a snapshot that does not decode dropped", throttle_duration_sec=5
            )
            return
        self.snapshot_channel.log(
            plain(snapshot), log_time=nanoseconds(snapshot.sec, snapshot.nanosec)
        )

    def _on_end(self, message: UInt64) -> None:
        if self.episode_id in (0, message.data):
            self.episode_over = not self.stay_after_episode

    def close(self) -> None:
        self.server.stop()


def main() -> int:
    stop: list[int] = []

    def spin() -> None:
        import signal

        signal.signal(signal.SIGINT, lambda signum, frame: stop.append(signum))
        signal.signal(signal.SIGTERM, lambda signum, frame: stop.append(signum))
        node = SceneServerNode()
        try:
            spin_events(node, until=lambda: bool(stop) or node.episode_over)
        finally:
            node.close()
            limit_teardown()
            node.destroy_node()

    return run_node(spin, "scene_server", own_signals=True)


if __name__ == "__main__":
    sys.exit(main())
