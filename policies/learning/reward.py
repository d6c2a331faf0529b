"""Rewards of the paper: eq. 16 (front view) and eq. 17 (front and back view), unit weights.

Built from ``policies.metrics`` so training optimises exactly what the recorder measures.
``comfort_weight`` (beyond the paper; 1 is the paper's unit weight) scales the comfort term
only: the measured jerk is unchanged, the policy is just told to care more about it.
"""
from __future__ import annotations

import math

import numpy as np

from policies import metrics
from sumo_bridge.vehicle_state import VehicleState

PAPER_COMFORT_WEIGHT = 1.0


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
           comfort_weight: float = PAPER_COMFORT_WEIGHT) -> float:
    """Eq. 16 (``bilateral`` False) or eq. 17, on the state reached after the action."""
    safety, efficiency = front_terms(state, target_headway)
    if bilateral:
        back_safety, back_efficiency = back_terms(state, target_headway)
        safety += back_safety
        efficiency += back_efficiency
    comfort = metrics.comfort_term(metrics.jerk(applied_accel, previous_accel, dt))
    total = safety + efficiency + comfort_weight * comfort
    return total if math.isfinite(total) else -1e3


def transition_comfort(previous_accels: np.ndarray, applied_accels: np.ndarray,
                       dt: float) -> np.ndarray:
    """The comfort term of stored transitions (eq. 15 per row), from the accelerations before
    and after each step; used to re-weigh a replay buffer filled under another weight."""
    jerks = metrics.jerk(np.asarray(applied_accels, dtype=np.float64),
                         np.asarray(previous_accels, dtype=np.float64), dt)
    return metrics.comfort_term(jerks)
