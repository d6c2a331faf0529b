"""Where things are on the plane, as a viewer draws them (plain Python: no ROS, no SUMO).

SUMO reports a vehicle's position as its front bumper's centre and its heading as degrees
clockwise from north (``vehicle.getPosition``, ``vehicle.getAngle``); a 3D view (RViz,
Foxglove) draws a box at its centre, turned by a yaw counter-clockwise from +x (ROS REP 103).
``box_of`` is the one conversion; the bridge's markers and the offline scene plot use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class VehiclePose:
    """A vehicle as SUMO places it: front bumper centre (m), heading, size (m)."""

    x_m: float
    y_m: float
    angle_deg: float  # SUMO's: clockwise from north (0 north, 90 east)
    length_m: float
    width_m: float


@dataclass(frozen=True, slots=True)
class LaneShape:
    """A lane's centre line (SUMO's shape, m) and its width (m)."""

    lane_id: str
    points: tuple[tuple[float, float], ...]
    width_m: float


@dataclass(frozen=True, slots=True)
class Box:
    """A vehicle's box on the plane: centre (m), yaw (rad, counter-clockwise from +x), size."""

    x_m: float
    y_m: float
    yaw_rad: float
    length_m: float
    width_m: float


def yaw_of(angle_deg: float) -> float:
    """SUMO's heading (deg clockwise from north) as a yaw in (-pi, pi] (rad, from +x)."""
    yaw = math.radians(90.0 - angle_deg)
    return math.atan2(math.sin(yaw), math.cos(yaw))


def box_of(pose: VehiclePose) -> Box:
    """The box of a vehicle: its centre is half a length behind the front bumper."""
    yaw = yaw_of(pose.angle_deg)
    half = pose.length_m / 2.0
    return Box(
        pose.x_m - half * math.cos(yaw),
        pose.y_m - half * math.sin(yaw),
        yaw,
        pose.length_m,
        pose.width_m,
    )


def yaw_quaternion(yaw_rad: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw_rad`` about +z."""
    return (0.0, 0.0, math.sin(yaw_rad / 2.0), math.cos(yaw_rad / 2.0))
