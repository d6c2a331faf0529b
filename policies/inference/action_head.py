"""How the actor's output becomes an acceleration: directly (the paper's), as a jerk, or as a
bounded correction to a linear car-following law.

``acceleration`` (the paper's): a = max_action * tanh(z). ``jerk``: the actor outputs a
rate, a = clip(a_prev + dt * max_jerk * tanh(z), -max_action, max_action), with a_prev the
previous_accel entry of the vehicle's own observation. The jerk head bounds |jerk| by
``max_jerk`` by construction and starts (z near 0) from holding the acceleration, so a
fresh policy absorbs a leader's swings rather than tracking them; it stays a function of
the observation alone, so controllers and the direct path need no extra state.

``residual`` (beyond the paper, issue #24's residual agent): the actor outputs a correction
of at most ``residual_bound`` added to the linear unilateral law of ``policies/models/linear``
(eq. 11 with gains k_d, k_v and headway T, capped by its free-road term k_v (v_t - v), and
that term alone with no leader), a = clip(base + residual_bound * tanh(z), -max_action,
max_action). A fresh policy (z near 0) drives as the linear law does; what it learns is only
how to improve on it, within a bound that keeps it near a law known to be safe.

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
RESIDUAL = "residual"
KINDS = (ACCELERATION, JERK, RESIDUAL)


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
    residual_bound: float = 0.0  # residual head: |correction| bound (m/s^2)
    residual_gap_gain: float = 0.0  # residual head: the linear law's k_d (1/s^2)
    residual_speed_gain: float = 0.0  # residual head: its k_v (1/s)
    residual_time_headway: float = 0.0  # residual head: its T (s)
    gap_scale: float = 100.0  # gap entries = gap / gap_scale
    relative_speed_scale: float = 10.0  # relative speed entries = (v_lead - v) / scale
    leader_speed_column: int = 2  # where v_lead - v sits in a vehicle's block

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"action head must be one of {', '.join(KINDS)}, not {self.kind!r}")
        if self.kind == JERK and not (self.max_jerk > 0.0 and self.dt > 0.0):
            raise ValueError("a jerk action head needs max_jerk > 0 and dt > 0")
        if self.kind == RESIDUAL and not 0.0 < self.residual_bound <= self.max_action:
            raise ValueError("a residual action head needs 0 < residual_bound <= max_action")
        if self.free_road_gain < 0.0:
            raise ValueError("free_road_gain must be >= 0")

    @property
    def step_change(self) -> float:
        """The largest acceleration change per step of the jerk head (m/s^2)."""
        return self.max_jerk * self.dt

    def accelerations(self, squashed: Any, observation: Any, clip: Any, where: Any = None) -> Any:
        """Accelerations from tanh outputs ``squashed`` (rows x vehicles) and the rows'
        observation vectors; ``clip(x, low, high)`` and ``where(condition, x, y)`` are the
        array library's (numpy or torch; ``where`` only for the free-road rule and the
        residual head)."""
        if self.kind == ACCELERATION:
            out = self.max_action * squashed
        elif self.kind == JERK:
            out = clip(
                self.previous_accels(observation) + self.step_change * squashed,
                -self.max_action,
                self.max_action,
            )
        else:
            out = clip(
                self.base_accels(observation, clip, where) + self.residual_bound * squashed,
                -self.max_action,
                self.max_action,
            )
        if self.free_road_gain <= 0.0:
            return out
        rows = self._rows(observation)
        free = clip(
            self.free_road_gain * self._speed_error(rows), -self.max_action, self.max_action
        )
        return where(self._no_leader(rows), free, out)

    def base_accels(self, observation: Any, clip: Any, where: Any) -> Any:
        """The residual head's linear law (rows x vehicles), ``cfm_accel`` of
        ``policies/models/linear`` with the head's gains, clipped to the action bound:
        k_d (s_lead - v T) + k_v (v_lead - v), at most k_v (v_t - v); k_v (v_t - v) alone
        with no leader sensed."""
        rows = self._rows(observation)
        speed = rows[:, :, 0] * self.speed_scale
        gap = rows[:, :, self.leader_gap_column] * self.gap_scale
        closing = rows[:, :, self.leader_speed_column] * self.relative_speed_scale
        following = (
            self.residual_gap_gain * (gap - speed * self.residual_time_headway)
            + self.residual_speed_gain * closing
        )
        free = self.residual_speed_gain * self._speed_error(rows)
        law = where(self._no_leader(rows), free, where(following < free, following, free))
        return clip(law, -self.max_action, self.max_action)

    def _rows(self, observation: Any) -> Any:
        return observation.reshape(observation.shape[0], -1, self.block_size)

    def _speed_error(self, rows: Any) -> Any:
        """v_t - v (m/s) of observation rows."""
        return (rows[:, :, self.target_speed_column] - rows[:, :, 0]) * self.speed_scale

    def _no_leader(self, rows: Any) -> Any:
        """Whether each vehicle of observation rows senses no leader."""
        if self.leader_flag_column >= 0:
            return rows[:, :, self.leader_flag_column] < 0.5
        return rows[:, :, self.leader_gap_column] >= self.no_leader_gap - 1e-9

    def previous_accels(self, observation: Any) -> Any:
        """Each vehicle's previous acceleration (rows x vehicles) from observation rows."""
        return self._rows(observation)[:, :, self.previous_accel_column] * self.accel_scale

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
