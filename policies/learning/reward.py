"""Rewards of the paper: eq. 16 (front view) and eq. 17 (front and back view), unit weights.

Built from ``policies.metrics`` so training optimises exactly what the recorder measures.
A ``ComfortShaping`` (beyond the paper; the default is the paper's unit weight) reweighs the
comfort term and can add a penalty linear in |jerk|: the measured jerk is unchanged, the
policy is only told to care more about it.

A ``RewardForm`` (beyond the paper; the default ``PAPER_FORM`` is eq. 16/17 as written)
changes the efficiency terms. Eq. 17's follower term is the same log-normal as the front
term, so it peaks when the *follower* is at the target headway behind: with a follower
far back, "the target behind the leader" and "the target ahead of the follower" pay the
same, a bistable task. ``follower="one_sided"`` pays the follower term's peak whenever
the follower is at or beyond the target (it only penalises a follower closer than that),
``follower_weight`` scales it. The log-normal front term is ~0 beyond ~5 s, so a vehicle
far behind its leader is not paid for closing in; ``front="tail"`` keeps the log-normal
up to where it falls below peak x mode / headway and that hyperbola beyond, a term that
decreases with the headway everywhere past the mode. Eq. 5's headway is front to front, so
at a slow speed the peak is a bumper-to-bumper gap (0.04 m behind a 5 m leader at 4 m/s and
1.26 s); ``jam_gap`` s0 > 0 moves it to s0 wherever the target would leave less (both
terms read the gap less that shortfall; from the speed where the target's gap reaches s0
they are the paper's). With no follower sensed eq. 17's follower terms pay nothing, which
under ``follower="one_sided"`` is a cliff at the sensing range: a follower 240 m back pays
the term's peak, none pays 0, so slowing down until one comes into range pays;
``missing_follower="beyond"`` pays a missing follower as one far beyond the target (the
one-sided term's peak; under the paper's log-normal ~0, as before).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, overload

import numpy as np
import numpy.typing as npt

from cf_core.vehicle_state import VehicleState
from policies import metrics


@dataclass(frozen=True)
class ComfortShaping:
    """The reward's comfort part: ``comfort_weight`` x eq. 15 - ``jerk_penalty`` x |jerk|.

    Eq. 15 is quadratic: it barely notices the small, steady jerk of tracking a leader
    (0.3 m/s^3 costs 2.5e-5 a step), and weighting it up until it does makes one hard
    brake (30 m/s^3) cost as much as a collision. The linear term prices each m/s^3 alike.
    """

    comfort_weight: float = 1.0
    jerk_penalty: float = 0.0  # reward per step per m/s^3 of |jerk|

    @overload
    def term(self, jerk: float) -> float: ...
    @overload
    def term(self, jerk: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]: ...
    def term(self, jerk: Any) -> Any:  # typed by the overloads (abs() of a union is untyped)
        """The comfort part of the reward of a jerk (a float or an array of them)."""
        return self.comfort_weight * metrics.comfort_term(jerk) - self.jerk_penalty * abs(jerk)


PAPER_COMFORT = ComfortShaping()

PAPER = "paper"
ONE_SIDED = "one_sided"
TAIL = "tail"
FOLLOWER_FORMS = (PAPER, ONE_SIDED)
FRONT_FORMS = (PAPER, TAIL)
ZERO = "zero"
BEYOND = "beyond"
MISSING_FOLLOWER_FORMS = (ZERO, BEYOND)


@dataclass(frozen=True)
class RewardForm:
    """Which efficiency terms: the paper's (eq. 14 front and back), or the variants above."""

    follower: str = PAPER
    follower_weight: float = 1.0
    front: str = PAPER
    jam_gap: float = 0.0  # s0 (m): the least gap the efficiency terms pay most for
    missing_follower: str = ZERO  # what the follower terms pay with no follower sensed

    def __post_init__(self) -> None:
        if self.follower not in FOLLOWER_FORMS:
            raise ValueError(
                f"follower reward must be one of {FOLLOWER_FORMS}, not {self.follower!r}"
            )
        if self.front not in FRONT_FORMS:
            raise ValueError(f"front reward must be one of {FRONT_FORMS}, not {self.front!r}")
        if not (math.isfinite(self.follower_weight) and self.follower_weight >= 0.0):
            raise ValueError(f"follower weight must be >= 0, not {self.follower_weight}")
        if not (math.isfinite(self.jam_gap) and self.jam_gap >= 0.0):
            raise ValueError(f"jam gap must be >= 0 m, not {self.jam_gap}")
        if self.missing_follower not in MISSING_FOLLOWER_FORMS:
            raise ValueError(
                f"missing follower must be one of {MISSING_FOLLOWER_FORMS}, "
                f"not {self.missing_follower!r}"
            )

    def efficiency_headway(
        self, gap: float, leader_length: float, speed: float, target_headway: float
    ) -> float | None:
        """The headway the efficiency terms read: eq. 5, of the gap less its shortfall
        below ``jam_gap`` at the term's mode, so the term peaks at the gap
        max(mode x speed - leader length, jam_gap)."""
        if self.jam_gap > 0.0 and speed >= metrics.HEADWAY_MIN_SPEED:
            mode_gap = metrics.efficiency_mode(target_headway) * speed - leader_length
            gap -= max(0.0, self.jam_gap - mode_gap)
        return metrics.time_headway(gap, leader_length, speed)

    def front_efficiency(self, headway: float | None, target_headway: float) -> float:
        """The front efficiency term of a headway (eq. 14, or with its hyperbolic tail)."""
        value = metrics.efficiency_term(headway, target_headway)
        if self.front == PAPER or headway is None:
            return value
        mode = metrics.efficiency_mode(target_headway)
        if headway <= mode:
            return value
        peak = metrics.efficiency_term(mode, target_headway)
        return max(value, peak * mode / headway)

    def follower_efficiency(self, headway: float | None, target_headway: float) -> float:
        """The follower's efficiency term (eq. 17's, or one-sided), times its weight."""
        if self.follower == ONE_SIDED and headway is not None:
            mode = metrics.efficiency_mode(target_headway)
            headway = min(headway, mode)
        return self.follower_weight * metrics.efficiency_term(headway, target_headway)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


PAPER_FORM = RewardForm()


def front_terms(
    state: VehicleState, target_headway: float, form: RewardForm = PAPER_FORM
) -> tuple[float, float]:
    """(f_safety, f_eff) of the vehicle with respect to its leader."""
    if not state.has_leader:
        return 0.0, 0.0
    ttc = metrics.time_to_collision(state.leader_gap, state.speed, state.leader_speed)
    headway = form.efficiency_headway(
        state.leader_gap, state.leader_length, state.speed, target_headway
    )
    return metrics.safety_term(ttc), form.front_efficiency(headway, target_headway)


def back_terms(
    state: VehicleState, target_headway: float, form: RewardForm = PAPER_FORM
) -> tuple[float, float]:
    """(f_safety-f, f_eff-f): the follower's TTC to and headway behind this vehicle; with
    no follower sensed (0, 0), or under ``missing_follower="beyond"`` what a follower far
    behind pays (no TTC to it, its headway beyond any target)."""
    if not state.has_follower:
        if form.missing_follower == BEYOND:
            return 0.0, form.follower_efficiency(math.inf, target_headway)
        return 0.0, 0.0
    ttc = metrics.time_to_collision(state.follower_gap, state.follower_speed, state.speed)
    headway = form.efficiency_headway(
        state.follower_gap, state.length, state.follower_speed, target_headway
    )
    return metrics.safety_term(ttc), form.follower_efficiency(headway, target_headway)


def reward(
    state: VehicleState,
    applied_accel: float,
    previous_accel: float,
    dt: float,
    target_headway: float,
    bilateral: bool,
    comfort: ComfortShaping = PAPER_COMFORT,
    form: RewardForm = PAPER_FORM,
) -> float:
    """Eq. 16 (``bilateral`` False) or eq. 17, on the state reached after the action
    (``form``: the paper's efficiency terms or a variant)."""
    safety, efficiency = front_terms(state, target_headway, form)
    if bilateral:
        back_safety, back_efficiency = back_terms(state, target_headway, form)
        safety += back_safety
        efficiency += back_efficiency
    total = safety + efficiency + comfort.term(metrics.jerk(applied_accel, previous_accel, dt))
    return total if math.isfinite(total) else -1e3


def comfort_change(
    previous_accels: np.ndarray,
    applied_accels: np.ndarray,
    dt: float,
    old: ComfortShaping,
    new: ComfortShaping,
) -> np.ndarray:
    """How much each stored transition's reward changes from ``old`` to ``new`` comfort
    shaping, from the accelerations before and after its step (to re-weigh a replay)."""
    jerks = metrics.jerk(
        np.asarray(applied_accels, dtype=np.float64),
        np.asarray(previous_accels, dtype=np.float64),
        dt,
    )
    return new.term(jerks) - old.term(jerks)
