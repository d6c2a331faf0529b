"""Plain-Python vehicle state: the fields of ``cf_msgs/VehicleState``."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class VehicleState:
    """One vehicle and its neighbours at one step (m, m/s, m/s^2; gaps bumper to bumper)."""

    vehicle_id: str
    step: int
    time_s: float
    position: float
    speed: float
    accel: float
    length: float
    speed_limit: float
    has_leader: bool = False
    leader_id: str = ""
    leader_gap: float = 0.0
    leader_speed: float = 0.0
    leader_length: float = 0.0
    has_follower: bool = False
    follower_id: str = ""
    follower_gap: float = 0.0
    follower_speed: float = 0.0
