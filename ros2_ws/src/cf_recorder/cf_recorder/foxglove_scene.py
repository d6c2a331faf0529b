"""``visualization_msgs/MarkerArray`` as Foxglove's ``SceneUpdate`` (foxglove-sdk messages).

One scene entity per marker (namespace and id: ``vehicles/3``, ``labels/3``, ``road/0``): a
CUBE becomes a cube, a SPHERE a sphere, a LINE_STRIP a line strip as thick as the marker's
width, a TEXT_VIEW_FACING a billboard text; a DELETEALL becomes a deletion of every entity,
so a scene holds exactly the vehicles of its step, as RViz shows them. The markers are the
bridge's (``cf_bridge.markers``): what Foxglove shows is what the bag holds. ``plain``
turns a decoded snapshot into JSON for the raw-message panel.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from foxglove.messages import (
    Color,
    CubePrimitive,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)
from visualization_msgs.msg import Marker


def _pose(marker: Any) -> Pose:
    p, q = marker.pose.position, marker.pose.orientation
    return Pose(
        position=Vector3(x=p.x, y=p.y, z=p.z),
        orientation=Quaternion(x=q.x, y=q.y, z=q.z, w=q.w),
    )


def _colour(marker: Any) -> Color:
    c = marker.color
    return Color(r=c.r, g=c.g, b=c.b, a=c.a)


def _entity(marker: Any) -> SceneEntity | None:
    stamp = Timestamp(marker.header.stamp.sec, marker.header.stamp.nanosec)
    common = {
        "timestamp": stamp,
        "frame_id": marker.header.frame_id,
        "id": f"{marker.ns}/{marker.id}",
    }
    scale = marker.scale
    if marker.type == Marker.CUBE:
        size = Vector3(x=scale.x, y=scale.y, z=scale.z)
        return SceneEntity(
            **common,
            cubes=[CubePrimitive(pose=_pose(marker), size=size, color=_colour(marker))],
        )
    if marker.type == Marker.SPHERE:
        size = Vector3(x=scale.x, y=scale.y, z=scale.z)
        return SceneEntity(
            **common,
            spheres=[SpherePrimitive(pose=_pose(marker), size=size, color=_colour(marker))],
        )
    if marker.type == Marker.LINE_STRIP:
        line = LinePrimitive(
            type=LinePrimitiveLineType.LineStrip,
            pose=_pose(marker),
            thickness=scale.x,
            points=[Point3(x=p.x, y=p.y, z=p.z) for p in marker.points],
            color=_colour(marker),
        )
        return SceneEntity(**common, lines=[line])
    if marker.type == Marker.TEXT_VIEW_FACING:
        text = TextPrimitive(
            pose=_pose(marker),
            billboard=True,
            font_size=scale.z,
            color=_colour(marker),
            text=marker.text,
        )
        return SceneEntity(**common, texts=[text])
    return None  # a type the bridge does not publish


def scene_update(markers: Any) -> SceneUpdate:
    """The SceneUpdate of one MarkerArray (markers of other types are left out)."""
    deletions, entities = [], []
    for marker in markers.markers:
        if marker.action == Marker.DELETEALL:
            stamp = Timestamp(marker.header.stamp.sec, marker.header.stamp.nanosec)
            deletions.append(SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.All))
            continue
        entity = _entity(marker)
        if entity is not None:
            entities.append(entity)
    return SceneUpdate(deletions=deletions, entities=entities)


def plain(value: Any) -> Any:
    """A decoded message as JSON values: dataclasses as objects, NaN and infinities as null
    (JSON has no NaN: a snapshot's commanded_accel is NaN where no command was given)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, list | tuple):
        return [plain(item) for item in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
