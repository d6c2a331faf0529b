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


# The fields shared one to one with cf_msgs/VehicleState (``step`` and ``stamp`` aside).
MESSAGE_FIELDS = ("vehicle_id", "position", "speed", "accel", "length", "speed_limit",
                  "has_leader", "leader_id", "leader_gap", "leader_speed", "leader_length",
                  "has_follower", "follower_id", "follower_gap", "follower_speed")


def state_from_message(message) -> VehicleState:
    """A VehicleState from any cf_msgs/VehicleState object (rclpy's or a bag reader's)."""
    stamp = message.stamp
    return VehicleState(step=int(message.step), time_s=stamp.sec + stamp.nanosec * 1e-9,
                        **{name: getattr(message, name) for name in MESSAGE_FIELDS})
