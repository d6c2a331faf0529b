"""The bridge's markers (``markers:=true``): the road once, the vehicles every few steps.

The poses of step k are read from SUMO right after step k's states went out, while the
controllers work on them (off the step's critical path), and published with step k's
snapshot, whose controllers and flags colour them (``cf_harness.scene``). With markers off
the bridge makes none of this: no publisher, no SUMO read, no message.
"""

from __future__ import annotations

from rclpy.node import Node
from visualization_msgs.msg import MarkerArray

from cf_bridge.markers import VehicleMarkers, road_markers
from cf_common.cdr import Snapshot, time_parts
from cf_common.conversions import sim_time
from cf_common.publishing import publish
from cf_common.qos import MARKERS_QOS, MARKERS_TOPIC, ROAD_QOS, ROAD_TOPIC, in_namespace
from cf_core.scene import VehiclePose
from cf_harness.scene import vehicle_views
from sumo_bridge.world import World


class ScenePublisher:
    """Publishes ``/traffic/road`` and ``/traffic/markers`` for one bridge node."""

    def __init__(self, node: Node, world: World, period_steps: int) -> None:
        namespace = node.get_namespace()
        self.node, self.world, self.period_steps = node, world, period_steps
        self.road_publisher = node.create_publisher(
            MarkerArray, in_namespace(ROAD_TOPIC, namespace), ROAD_QOS
        )
        self.markers_publisher = node.create_publisher(
            MarkerArray, in_namespace(MARKERS_TOPIC, namespace), MARKERS_QOS
        )
        self.vehicle_markers = VehicleMarkers()
        self.poses: dict[int, dict[str, VehiclePose]] = {}  # step -> poses, until its snapshot

    def publish_road(self) -> None:
        """The network's lanes, once per episode (after the world's reset)."""
        publish(
            self.road_publisher,
            road_markers(self.world.lane_shapes(), sim_time(0.0)),
            self.node.get_logger(),
        )

    def read_poses(self) -> None:
        """Keep the current step's poses if that step's markers will be published."""
        step = self.world.step_index
        if step % self.period_steps == 0:
            self.poses[step] = self.world.poses()

    def publish_step(self, snapshot: Snapshot) -> None:
        """Step ``snapshot.step``'s vehicle markers, if it is a published step."""
        poses = self.poses.pop(snapshot.step, None)
        if poses is None:
            return
        views = vehicle_views(
            [state.vehicle_id for state in snapshot.vehicles],
            [state.speed for state in snapshot.vehicles],
            snapshot.controller,
            snapshot.fallback,
            snapshot.shield_active,
            poses,
        )
        stamp = time_parts(snapshot.step * snapshot.dt)  # the snapshot's own stamp
        publish(
            self.markers_publisher,
            self.vehicle_markers.encode(views, stamp),  # serialized: published as bytes
            self.node.get_logger(),
        )
