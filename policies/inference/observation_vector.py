"""The policy's input vector: the paper's 5-dim (unilateral) or 7-dim (bilateral, eq. 12) state.

The paper's form (``neighbour_flags`` False) sees a missing neighbour as the sensor sees
it: at the edge of the sensing range with no relative speed, so a missing follower reads
exactly like a follower 250 m back. With ``neighbour_flags`` (beyond the paper) the vector
ends with a 1/0 entry per neighbour (``has_leader``, and ``has_follower`` when bilateral)
and a missing neighbour's entries are 0: the policy is told it is missing, and what it
does then cannot depend on a placeholder distance. Each entry is divided by a fixed scale
(recorded in every checkpoint).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from policies.observation import Observation

UNILATERAL = "unilateral"
BILATERAL = "bilateral"


@dataclass(frozen=True)
class ObservationSpec:
    """Which state, how it is scaled, and whether it flags the sensed neighbours."""

    kind: str = BILATERAL
    sensing_range: float = 250.0
    speed_scale: float = 30.0
    gap_scale: float = 100.0
    relative_speed_scale: float = 10.0
    accel_scale: float = 3.0
    neighbour_flags: bool = False

    @property
    def size(self) -> int:
        return len(self.names)

    @property
    def names(self) -> tuple[str, ...]:
        names: tuple[str, ...] = ("speed", "leader_gap", "leader_relative_speed")
        flags: tuple[str, ...] = ("has_leader",)
        if self.kind == BILATERAL:
            names += ("follower_gap", "follower_relative_speed")
            flags += ("has_follower",)
        names += ("target_speed", "previous_accel")
        return names + flags if self.neighbour_flags else names

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "size": self.size, "names": list(self.names)}

    @classmethod
    def from_dict(cls, record: dict[str, Any]) -> ObservationSpec:
        """The spec a checkpoint's ``observation`` record describes (older records have no
        ``neighbour_flags``: the paper's form)."""
        return cls(**{k: record[k] for k in cls.__dataclass_fields__ if k in record})


def _neighbour(
    sensed: bool, gap: float, relative_speed: float, spec: ObservationSpec
) -> list[float]:
    """A neighbour's two scaled entries: measured, or the placeholder of a missing one."""
    if sensed:
        return [
            min(gap, spec.sensing_range) / spec.gap_scale,
            relative_speed / spec.relative_speed_scale,
        ]
    if spec.neighbour_flags:
        return [0.0, 0.0]
    return [spec.sensing_range / spec.gap_scale, 0.0]


def vectorize(obs: Observation, spec: ObservationSpec) -> np.ndarray:
    """The scaled state vector of ``obs`` (float64)."""
    head = [
        obs.speed / spec.speed_scale,
        *_neighbour(obs.has_leader, obs.leader_gap, obs.leader_relative_speed, spec),
    ]
    flags = [float(obs.has_leader)]
    if spec.kind == BILATERAL:
        head += _neighbour(obs.has_follower, obs.follower_gap, obs.follower_relative_speed, spec)
        flags.append(float(obs.has_follower))
    head += [obs.target_speed / spec.speed_scale, obs.previous_accel / spec.accel_scale]
    if spec.neighbour_flags:
        head += flags
    return np.asarray(head, dtype=np.float64)
