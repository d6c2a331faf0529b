"""The scene as ``visualization_msgs/MarkerArray`` for RViz, Foxglove and the bag.

Two topics, in the fixed frame ``map`` (SUMO's network coordinates, m):

- ``/traffic/road``: every lane as a line strip as wide as the lane (namespace ``road``),
  published once, transient local, so a viewer that starts later still gets it;
- ``/traffic/markers``: each published step, a DELETEALL and then per vehicle a box of its
  size at its centre and heading (``vehicles``), a text with its id and speed (``labels``)
  and, on a fallback step or a shield intervention, a ball above it (``flags``). Colours
  come from ``cf_harness.scene``; a vehicle keeps its marker id for the whole episode, so a
  controller swap shows as the same box changing colour.

Stamped with the step's simulation time: a bag of them replays in step with the snapshot.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from cf_core.ros_names import MARKER_FRAME
from cf_core.scene import LaneShape, yaw_quaternion
from cf_harness.scene import FLAG_COLOURS, VehicleView

FRAME_ID = MARKER_FRAME
ROAD_NAMESPACE, VEHICLE_NAMESPACE = "road", "vehicles"
LABEL_NAMESPACE, FLAG_NAMESPACE = "labels", "flags"
ROAD_COLOUR = (0.25, 0.25, 0.28, 1.0)
VEHICLE_HEIGHT_M = 1.5
LABEL_HEIGHT_M = 1.2  # text size
FLAG_SIZE_M = 1.5
LABEL_COLOUR = (1.0, 1.0, 1.0, 1.0)


def _colour(rgba: tuple[float, float, float, float]) -> ColorRGBA:
    return ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def road_markers(lanes: Iterable[LaneShape], stamp: Time) -> MarkerArray:
    """Each lane a line strip of its centre line, as wide as the lane."""
    markers = []
    for index, lane in enumerate(lanes):
        marker = Marker(ns=ROAD_NAMESPACE, id=index, type=Marker.LINE_STRIP, action=Marker.ADD)
        marker.header.frame_id, marker.header.stamp = FRAME_ID, stamp
        marker.pose.orientation.w = 1.0
        marker.scale.x = lane.width_m
        marker.color = _colour(ROAD_COLOUR)
        marker.points = [Point(x=x, y=y, z=0.0) for x, y in lane.points]
        marker.text = lane.lane_id
        markers.append(marker)
    return MarkerArray(markers=markers)


_U32, _I32 = struct.Struct("<I"), struct.Struct("<i")
_HEAD = struct.Struct("<iI")  # builtin_interfaces/Time, Duration: int32 sec, uint32 nanosec
_POSE = struct.Struct("<10d")  # Pose (position, orientation) and scale: all float64
_RGBA = struct.Struct("<4f")


class _Cdr:
    """Little-endian plain CDR, as rmw_fastrtps writes it: aligned from after the header."""

    def __init__(self) -> None:
        self.out = bytearray(b"\x00\x01\x00\x00")

    def align(self, size: int) -> None:
        pad = -(len(self.out) - 4) % size
        if pad:
            self.out += bytes(pad)

    def u32(self, value: int) -> None:
        self.align(4)
        self.out += _U32.pack(value)

    def string(self, text: str) -> None:
        data = text.encode()
        self.u32(len(data) + 1)
        self.out += data
        self.out.append(0)


def _marker(
    cdr: _Cdr,
    stamp: tuple[int, int],
    kind: int,
    action: int,
    namespace: str = "",
    number: int = 0,
    pose: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
    scale: tuple[float, float, float] = (0.0, 0.0, 0.0),
    rgba: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
    text: str = "",
) -> None:
    """One visualization_msgs/Marker without points, colours, texture or mesh."""
    cdr.align(4)
    cdr.out += _HEAD.pack(*stamp)  # header.stamp
    cdr.string(FRAME_ID)
    cdr.string(namespace)
    cdr.align(4)
    cdr.out += _I32.pack(number) + _I32.pack(kind) + _I32.pack(action)
    cdr.align(8)
    cdr.out += _POSE.pack(*pose, *scale)
    cdr.out += _RGBA.pack(*rgba)  # 80 bytes of float64 before: still 4-aligned
    cdr.out += _HEAD.pack(0, 0)  # lifetime 0: forever
    cdr.out.append(0)  # frame_locked
    cdr.u32(0)  # points
    cdr.u32(0)  # colors
    cdr.string("")  # texture_resource
    cdr.align(4)
    cdr.out += _HEAD.pack(0, 0)  # texture.header.stamp
    cdr.string("")  # texture.header.frame_id
    cdr.string("")  # texture.format
    cdr.u32(0)  # texture.data
    cdr.u32(0)  # uv_coordinates
    cdr.string(text)
    cdr.string("")  # mesh_resource
    cdr.string("")  # mesh_file.filename
    cdr.u32(0)  # mesh_file.data
    cdr.out.append(0)  # mesh_use_embedded_materials


class VehicleMarkers:
    """Each step's vehicle markers, serialized; every vehicle keeps its marker id.

    Written straight to CDR bytes (``_Cdr``, the layout rclpy's own serialization gives;
    the tests read them back with rclpy and with rosbags): building and serializing rclpy
    Marker objects took ~20 ms a step for 200 vehicles (docs/PERFORMANCE.md, markers)."""

    def __init__(self) -> None:
        self.ids: dict[str, int] = {}

    def marker_id(self, vehicle_id: str) -> int:
        return self.ids.setdefault(vehicle_id, len(self.ids))

    def encode(self, views: Iterable[VehicleView], stamp: tuple[int, int]) -> bytes:
        """A MarkerArray: DELETEALL (vehicles gone, flags lifted), then box, label and, when
        flagged, a ball per vehicle; ``stamp`` (sec, nanosec)."""
        views = list(views)
        cdr = _Cdr()
        cdr.u32(1 + 2 * len(views) + sum(1 for view in views if view.flag))
        _marker(cdr, stamp, Marker.ARROW, Marker.DELETEALL)
        for view in views:
            number = self.marker_id(view.vehicle_id)
            box = view.box
            x, y = box.x_m, box.y_m
            _marker(
                cdr,
                stamp,
                Marker.CUBE,
                Marker.ADD,
                VEHICLE_NAMESPACE,
                number,
                (x, y, VEHICLE_HEIGHT_M / 2.0, *yaw_quaternion(box.yaw_rad)),
                (box.length_m, box.width_m, VEHICLE_HEIGHT_M),
                view.colour,
                view.driver,  # who drove it this step (RViz shows it on selection)
            )
            _marker(
                cdr,
                stamp,
                Marker.TEXT_VIEW_FACING,
                Marker.ADD,
                LABEL_NAMESPACE,
                number,
                (x, y, VEHICLE_HEIGHT_M + LABEL_HEIGHT_M, 0.0, 0.0, 0.0, 1.0),
                (0.0, 0.0, LABEL_HEIGHT_M),
                LABEL_COLOUR,
                view.label,
            )
            if view.flag:
                _marker(
                    cdr,
                    stamp,
                    Marker.SPHERE,
                    Marker.ADD,
                    FLAG_NAMESPACE,
                    number,
                    (x, y, VEHICLE_HEIGHT_M + 2.5 * LABEL_HEIGHT_M, 0.0, 0.0, 0.0, 1.0),
                    (FLAG_SIZE_M, FLAG_SIZE_M, FLAG_SIZE_M),
                    FLAG_COLOURS[view.flag],
                    view.flag,
                )
        return bytes(cdr.out)
