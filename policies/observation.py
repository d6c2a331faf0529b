"""The controller's view of the road (paper eq. 12): itself, its leader and its follower."""

from __future__ import annotations

from dataclasses import dataclass

from cf_core.vehicle_state import VehicleState


@dataclass(frozen=True)
class Observation:
    """Bilateral observation of one vehicle at one step (m, m/s, m/s^2).

    A missing neighbour is flagged by ``has_leader`` / ``has_follower``; its fields are 0
    and models must branch on the flag, never read them.
    """

    speed: float  # v
    leader_gap: float  # S_{n-1,n}: bumper-to-bumper gap to the leader
    leader_relative_speed: float  # dV_{n-1,n} = v_leader - v (positive: leader pulls away)
    follower_gap: float  # S_{n,n+1}: gap from the follower to this vehicle
    follower_relative_speed: float  # dV_{n,n+1} = v - v_follower (positive: follower falls back)
    target_speed: float  # v_t: speed limit of the current lane
    previous_accel: float  # a(t-1): acceleration applied over the previous step
    dt: float  # step length (s)
    has_leader: bool = True
    has_follower: bool = True
    leader_length: float = 0.0

    @property
    def leader_speed(self) -> float:
        return self.speed + self.leader_relative_speed

    @property
    def follower_speed(self) -> float:
        return self.speed - self.follower_relative_speed

    @classmethod
    def from_state(cls, state: VehicleState, dt: float) -> Observation:
        """The observation of ``state`` (what a controller node builds from its message)."""
        return cls(
            speed=state.speed,
            leader_gap=state.leader_gap if state.has_leader else 0.0,
            leader_relative_speed=(state.leader_speed - state.speed) if state.has_leader else 0.0,
            follower_gap=state.follower_gap if state.has_follower else 0.0,
            follower_relative_speed=(state.speed - state.follower_speed)
            if state.has_follower
            else 0.0,
            target_speed=state.speed_limit,
            previous_accel=state.accel,
            dt=dt,
            has_leader=state.has_leader,
            has_follower=state.has_follower,
            leader_length=state.leader_length if state.has_leader else 0.0,
        )
