"""A bag's markers drawn as a 3D view with matplotlib: what RViz or Foxglove would show.

Reads ``/traffic/road`` and one step's ``/traffic/markers`` (``cf_bridge.markers``) with
rosbags, no ROS needed, and renders the lanes as flat strips and every vehicle as a box of
its colour, with its label; ``scripts/plot_scene.py`` is the command.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from cf_core.ros_names import MARKERS_TOPIC, ROAD_TOPIC, SNAPSHOT_TOPIC
from cf_harness.reporting.bags import typestore_with_cf_msgs

CUBE, LINE_STRIP, TEXT, SPHERE = 1, 4, 9, 2  # visualization_msgs/Marker types


def scene_at(bag: Path, step: int) -> tuple[list[Any], list[Any]]:
    """(road markers, vehicle markers of ``step``) of a bag recorded with markers; the
    step length is the bag's first snapshot's."""
    from rosbags.rosbag2 import Reader

    store = typestore_with_cf_msgs()
    road: list[Any] = []
    vehicles: list[Any] | None = None
    stamps = []
    with Reader(bag) as reader:
        # a namespaced run's topics end with the same names (cf_common.qos.in_namespace)
        connections = [
            c for c in reader.connections if c.topic.endswith((ROAD_TOPIC, MARKERS_TOPIC))
        ]
        if not any(c.topic.endswith(MARKERS_TOPIC) for c in connections):
            raise ValueError(f"{bag} has no {MARKERS_TOPIC}: record it with --bag (markers on)")
        snapshots = [c for c in reader.connections if c.topic.endswith(SNAPSHOT_TOPIC)]
        first = next(iter(reader.messages(connections=snapshots)), None)
        if first is None:
            raise ValueError(f"{bag} has no {SNAPSHOT_TOPIC}, so no step length")
        dt = store.deserialize_cdr(first[2], first[0].msgtype).dt
        for connection, timestamp, raw in reader.messages(connections=connections):
            if connection.topic.endswith(ROAD_TOPIC):
                road = store.deserialize_cdr(raw, connection.msgtype).markers
            else:
                stamps.append(round(timestamp * 1e-9 / dt))
                if stamps[-1] == step:
                    vehicles = store.deserialize_cdr(raw, connection.msgtype).markers
    if vehicles is None:
        raise ValueError(f"{bag} has no markers of step {step} (it has {stamps[0]}…{stamps[-1]})")
    return road, vehicles


def _box_faces(marker: Any) -> list[list[tuple[float, float, float]]]:
    """The six faces of a CUBE marker (yaw only, as the bridge publishes them)."""
    q = marker.pose.orientation
    yaw = 2.0 * math.atan2(q.z, q.w)
    c, s = math.cos(yaw), math.sin(yaw)
    p, half = marker.pose.position, (marker.scale.x / 2, marker.scale.y / 2, marker.scale.z / 2)

    def corner(i: int, j: int, k: int) -> tuple[float, float, float]:
        x, y = i * half[0], j * half[1]
        return (p.x + c * x - s * y, p.y + s * x + c * y, p.z + k * half[2])

    bottom = [corner(i, j, -1) for i, j in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    top = [corner(i, j, 1) for i, j in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    sides = [[bottom[n], bottom[(n + 1) % 4], top[(n + 1) % 4], top[n]] for n in range(4)]
    return [bottom, top, *sides]


def _strips(points: list[tuple[float, float]], width: float, step_m: float = 2.0):
    """The lane's centre line cut into quads about ``step_m`` long, ``width`` wide."""
    dense: list[tuple[float, float]] = []
    for (x0, y0), (x1, y1) in zip(points, points[1:], strict=False):
        pieces = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / step_m))
        dense += [(x0 + (x1 - x0) * t / pieces, y0 + (y1 - y0) * t / pieces) for t in range(pieces)]
    dense.append(points[-1])
    quads = []
    for (x0, y0), (x1, y1) in zip(dense, dense[1:], strict=False):
        length = math.hypot(x1 - x0, y1 - y0) or 1.0
        nx, ny = -(y1 - y0) / length * width / 2, (x1 - x0) / length * width / 2
        quads.append(
            [
                (x0 + nx, y0 + ny, 0.0),
                (x1 + nx, y1 + ny, 0.0),
                (x1 - nx, y1 - ny, 0.0),
                (x0 - nx, y0 - ny, 0.0),
            ]
        )
    return quads


def draw_scene(
    road: list[Any],
    vehicles: list[Any],
    out: Path,
    title: str = "",
    window: tuple[float, float, float] | None = None,
) -> None:
    """Render the road and vehicles to ``out`` (PNG) in perspective; ``window`` (x, y,
    radius in m) shows only that square around (x, y), with the vehicles' labels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    def inside(x: float, y: float) -> bool:
        return window is None or (
            abs(x - window[0]) <= window[2] and abs(y - window[1]) <= window[2]
        )

    figure = plt.figure(figsize=(10, 7))
    axes = figure.add_subplot(projection="3d")
    xs, ys = [], []
    drivers: dict[str, tuple[float, float, float]] = {}  # of the boxes drawn, for the legend
    for lane in road:
        if lane.type != LINE_STRIP or len(lane.points) < 2:
            continue
        quads = [
            q
            for q in _strips([(p.x, p.y) for p in lane.points], lane.scale.x)
            if all(inside(x, y) for x, y, _ in q)
        ]
        xs += [x for q in quads for x, _, _ in q]
        ys += [y for q in quads for _, y, _ in q]
        colour = (lane.color.r, lane.color.g, lane.color.b)
        axes.add_collection3d(Poly3DCollection(quads, facecolor=colour, edgecolor=colour, lw=0.5))
    for marker in vehicles:
        colour = (marker.color.r, marker.color.g, marker.color.b)
        p = marker.pose.position
        if not inside(p.x, p.y):
            continue
        if marker.type == CUBE:
            drivers[marker.text] = colour
            axes.add_collection3d(
                Poly3DCollection(_box_faces(marker), facecolor=colour, edgecolor="black", lw=0.3)
            )
        elif marker.type == SPHERE:
            axes.scatter([p.x], [p.y], [p.z], color=colour, s=40)
        elif marker.type == TEXT and window is not None:
            axes.text(p.x, p.y, p.z + 1.0, marker.text, fontsize=7, ha="center")
    if drivers:
        from matplotlib.patches import Patch

        legend = [Patch(facecolor=colour, label=name) for name, colour in sorted(drivers.items())]
        axes.legend(handles=legend, title="driven by", loc="upper left", fontsize=8)
    if window is not None:
        mid_x, mid_y, span = window
    elif xs:
        span = max(max(xs) - min(xs), max(ys) - min(ys)) / 2 or 1.0
        mid_x, mid_y = (max(xs) + min(xs)) / 2, (max(ys) + min(ys)) / 2
    else:
        mid_x, mid_y, span = 0.0, 0.0, 1.0
    axes.set_xlim(mid_x - span, mid_x + span)
    axes.set_ylim(mid_y - span, mid_y + span)
    axes.set_zlim(0, span / 4)
    axes.set_box_aspect((1, 1, 0.25))
    axes.view_init(elev=35, azim=-60)
    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    axes.set_zticks([])
    axes.set_title(title)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=130, bbox_inches="tight")
    plt.close(figure)
