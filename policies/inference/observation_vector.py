"""The policy's input vector: the paper's 5-dim (unilateral) or 7-dim (bilateral, eq. 12) state.

A missing neighbour is seen as the sensor sees it: at the edge of the sensing range with no
relative speed. Each entry is divided by a fixed scale (recorded in every checkpoint).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from policies.observation import Observation

UNILATERAL = "unilateral"
BILATERAL = "bilateral"


@dataclass(frozen=True)
class ObservationSpec:
    """Which state and how it is scaled."""

    kind: str = BILATERAL
    sensing_range: float = 250.0
    speed_scale: float = 30.0
    gap_scale: float = 100.0
    relative_speed_scale: float = 10.0
    accel_scale: float = 3.0

    @property
    def size(self) -> int:
        return 7 if self.kind == BILATERAL else 5

    @property
    def names(self) -> tuple[str, ...]:
        if self.kind == BILATERAL:
            return ("speed", "leader_gap", "leader_relative_speed", "follower_gap",
                    "follower_relative_speed", "target_speed", "previous_accel")
        return ("speed", "leader_gap", "leader_relative_speed", "target_speed",
                "previous_accel")

    def to_dict(self) -> dict:
        return {**asdict(self), "size": self.size, "names": list(self.names)}


def vectorize(obs: Observation, spec: ObservationSpec) -> np.ndarray:
    """The scaled state vector of ``obs`` (float64)."""
    leader_gap = min(obs.leader_gap, spec.sensing_range) if obs.has_leader else spec.sensing_range
    leader_dv = obs.leader_relative_speed if obs.has_leader else 0.0
    head = [obs.speed / spec.speed_scale, leader_gap / spec.gap_scale,
            leader_dv / spec.relative_speed_scale]
    if spec.kind == BILATERAL:
        follower_gap = (min(obs.follower_gap, spec.sensing_range) if obs.has_follower
                        else spec.sensing_range)
        follower_dv = obs.follower_relative_speed if obs.has_follower else 0.0
        head += [follower_gap / spec.gap_scale, follower_dv / spec.relative_speed_scale]
    head += [obs.target_speed / spec.speed_scale, obs.previous_accel / spec.accel_scale]
    return np.asarray(head, dtype=np.float64)
