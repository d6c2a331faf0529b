"""How the actor's output becomes an acceleration: directly (the paper's) or as a jerk.

``acceleration`` (the paper's): a = max_action * tanh(z). ``jerk``: the actor outputs a
rate, a = clip(a_prev + dt * max_jerk * tanh(z), -max_action, max_action), with a_prev the
previous_accel entry of the vehicle's own observation. The jerk head bounds |jerk| by
``max_jerk`` by construction and starts (z near 0) from holding the acceleration, so a
fresh policy absorbs a leader's swings rather than tracking them; it stays a function of
the observation alone, so controllers and the direct path need no extra state.

Free road (``free_road_gain`` k > 0, beyond the paper): a vehicle that senses no leader
(its leader-gap entry at the sensing edge, or its ``has_leader`` entry 0 when the
observation flags its neighbours) is commanded the free-road law k (v_t - v) of
the classical models (``policies/models/linear.py``) instead of the actor's output. The
actor is a car-following policy; with no leader the paper's reward pays it only through
the follower's terms (eq. 17), which reward braking towards the follower, and policies
trained without this rule learned to stop on an empty road and be rear-ended
(docs/LEARNING_LOG.md).
One definition, used by the Torch actor (training) and the NumPy policy (deployment).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

ACCELERATION = "acceleration"
JERK = "jerk"


@dataclass(frozen=True)
class ActionHead:
    """The parametrisation of the action and what it needs from the observation layout."""

    kind: str = ACCELERATION
    max_action: float = 3.0  # |acceleration| bound (m/s^2)
    max_jerk: float = 0.0  # jerk head: |jerk| bound (m/s^3)
    dt: float = 0.1  # jerk head: the step the rate is integrated over (s)
    block_size: int = 7  # entries per vehicle in the observation vector
    previous_accel_column: int = 6  # where a vehicle's previous_accel sits in its block
    accel_scale: float = 3.0  # previous_accel entry = acceleration / accel_scale
    free_road_gain: float = 0.0  # > 0: no leader sensed -> free_road_gain (v_t - v)
    speed_scale: float = 30.0  # speed entries = speed / speed_scale
    no_leader_gap: float = 2.5  # the leader-gap entry of "no leader sensed"
    leader_gap_column: int = 1
    target_speed_column: int = 5
    leader_flag_column: int = -1  # >= 0: the has_leader entry says "no leader" (0)

    def __post_init__(self) -> None:
        if self.kind not in (ACCELERATION, JERK):
            raise ValueError(f"action head must be {ACCELERATION!r} or {JERK!r}, not {self.kind!r}")
        if self.kind == JERK and not (self.max_jerk > 0.0 and self.dt > 0.0):
            raise ValueError("a jerk action head needs max_jerk > 0 and dt > 0")
        if self.free_road_gain < 0.0:
            raise ValueError("free_road_gain must be >= 0")

    @property
    def step_change(self) -> float:
        """The largest acceleration change per step of the jerk head (m/s^2)."""
        return self.max_jerk * self.dt

    def accelerations(self, squashed: Any, observation: Any, clip: Any, where: Any = None) -> Any:
        """Accelerations from tanh outputs ``squashed`` (rows x vehicles) and the rows'
        observation vectors; ``clip(x, low, high)`` and ``where(condition, x, y)`` are the
        array library's (numpy or torch; ``where`` only for the free-road rule)."""
        if self.kind == ACCELERATION:
            out = self.max_action * squashed
        else:
            out = clip(
                self.previous_accels(observation) + self.step_change * squashed,
                -self.max_action,
                self.max_action,
            )
        if self.free_road_gain <= 0.0:
            return out
        rows = observation.reshape(observation.shape[0], -1, self.block_size)
        speed_error = (rows[:, :, self.target_speed_column] - rows[:, :, 0]) * self.speed_scale
        free = clip(self.free_road_gain * speed_error, -self.max_action, self.max_action)
        if self.leader_flag_column >= 0:
            no_leader = rows[:, :, self.leader_flag_column] < 0.5
        else:
            no_leader = rows[:, :, self.leader_gap_column] >= self.no_leader_gap - 1e-9
        return where(no_leader, free, out)

    def previous_accels(self, observation: Any) -> Any:
        """Each vehicle's previous acceleration (rows x vehicles) from observation rows."""
        rows = observation.reshape(observation.shape[0], -1, self.block_size)
        return rows[:, :, self.previous_accel_column] * self.accel_scale

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, record: dict[str, Any] | None, max_action: float) -> ActionHead:
        """The head a checkpoint's ``action`` record describes; a record without one (older
        checkpoints) is the paper's acceleration head."""
        record = record or {}
        if "kind" not in record:
            return cls(ACCELERATION, max_action)
        fields = cls.__dataclass_fields__
        return cls(**{k: v for k, v in record.items() if k in fields})
