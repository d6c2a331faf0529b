"""Rewards of the paper: eq. 16 (front view) and eq. 17 (front and back view), unit weights.

Built from ``policies.metrics`` so training optimises exactly what the recorder measures.
A ``ComfortShaping`` (beyond the paper; the default is the paper's unit weight) reweighs the
comfort term and can add a penalty linear in |jerk|: the measured jerk is unchanged, the
policy is only told to care more about it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from policies import metrics
from cf_core.vehicle_state import VehicleState


@dataclass(frozen=True)
class ComfortShaping:
    """The reward's comfort part: ``comfort_weight`` x eq. 15 - ``jerk_penalty`` x |jerk|.

    Eq. 15 is quadratic: it barely notices the small, steady jerk of tracking a leader
    (0.3 m/s^3 costs 2.5e-5 a step), and weighting it up until it does makes one hard
    brake (30 m/s^3) cost as much as a collision. The linear term prices each m/s^3 alike.
    """

    comfort_weight: float = 1.0
    jerk_penalty: float = 0.0   # reward per step per m/s^3 of |jerk|

    def term(self, jerk: float | np.ndarray) -> float | np.ndarray:
        """The comfort part of the reward of a jerk (a float or an array of them)."""
        return self.comfort_weight * metrics.comfort_term(jerk) - self.jerk_penalty * abs(jerk)


PAPER_COMFORT = ComfortShaping()


def front_terms(state: VehicleState, target_headway: float) -> tuple[float, float]:
    """(f_safety, f_eff) of the vehicle with respect to its leader."""
    if not state.has_leader:
        return 0.0, 0.0
    ttc = metrics.time_to_collision(state.leader_gap, state.speed, state.leader_speed)
    headway = metrics.time_headway(state.leader_gap, state.leader_length, state.speed)
    return metrics.safety_term(ttc), metrics.efficiency_term(headway, target_headway)


def back_terms(state: VehicleState, target_headway: float) -> tuple[float, float]:
    """(f_safety-f, f_eff-f): the follower's TTC to and headway behind this vehicle."""
    if not state.has_follower:
        return 0.0, 0.0
    ttc = metrics.time_to_collision(state.follower_gap, state.follower_speed, state.speed)
    headway = metrics.time_headway(state.follower_gap, state.length, state.follower_speed)
    return metrics.safety_term(ttc), metrics.efficiency_term(headway, target_headway)


def reward(state: VehicleState, applied_accel: float, previous_accel: float, dt: float,
           target_headway: float, bilateral: bool,
           comfort: ComfortShaping = PAPER_COMFORT) -> float:
    """Eq. 16 (``bilateral`` False) or eq. 17, on the state reached after the action."""
    safety, efficiency = front_terms(state, target_headway)
    if bilateral:
        back_safety, back_efficiency = back_terms(state, target_headway)
        safety += back_safety
        efficiency += back_efficiency
    total = safety + efficiency + comfort.term(metrics.jerk(applied_accel, previous_accel, dt))
    return total if math.isfinite(total) else -1e3


def comfort_change(previous_accels: np.ndarray, applied_accels: np.ndarray, dt: float,
                   old: ComfortShaping, new: ComfortShaping) -> np.ndarray:
    """How much each stored transition's reward changes from ``old`` to ``new`` comfort
    shaping, from the accelerations before and after its step (to re-weigh a replay)."""
    jerks = metrics.jerk(np.asarray(applied_accels, dtype=np.float64),
                         np.asarray(previous_accels, dtype=np.float64), dt)
    return new.term(jerks) - old.term(jerks)
