"""Linear controllers: the Bilateral Control Model (eq. 10) and the unilateral CFM (eq. 11).

Both share the unilateral law a = k_d (s_lead - v T) + k_v (v_lead - v) (eq. 11, desired gap
v T). BCM uses it when there is no follower; with a follower it balances front and back:
a = k_d (s_lead - s_follow) + k_v (r_lead - r_follow) (eq. 10). Without a leader both drive
to the target speed, a = k_v (v_t - v); with ``respect_speed_limit`` the car-following law is
also capped by that speed term, so no vehicle is pushed above the limit.

Optional mix (beyond the paper): ``bilateral_weight`` w < 1 makes BCM with a follower
w * eq. 10 + (1 - w) * eq. 11, so it also holds the desired gap v T (w = 1: the paper's BCM).

Optional TTC guard (beyond the paper, off by default): with ``ttc_guard`` tau > 0 and
``guard_gain`` k_g > 0, a vehicle whose TTC to its leader is below tau gets an extra
-k_g closing (1 - TTC / tau)^2 (closing = v - v_lead). It starts at zero with zero slope at
TTC = tau, so the command stays smooth; low gains then give gentle following while a
cut-in or a fast approach still brakes firmly.
"""

from __future__ import annotations

from dataclasses import dataclass

from cf_core.parameters import parameter
from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S
from policies.metrics import time_to_collision
from policies.observation import Observation


@dataclass(frozen=True)
class LinearParameters:
    """Gains of the linear models."""

    gap_gain: float = parameter(
        0.2, "k_d, gain on the gap error (1/s^2)", minimum=0.0, maximum=10.0
    )
    speed_gain: float = parameter(
        0.8, "k_v, gain on the speed difference (1/s)", minimum=0.0, maximum=10.0
    )
    time_headway: float = parameter(
        HUMAN_TIME_HEADWAY_S,
        "T of the unilateral desired gap s0 = v T (s)",
        minimum=0.0,
        maximum=10.0,
    )
    respect_speed_limit: bool = parameter(True, "cap the command by k_v (v_t - v)")
    ttc_guard: float = parameter(
        0.0,
        "tau of the TTC guard: brake harder while TTC < tau (s; 0 = off)",
        minimum=0.0,
        maximum=20.0,
    )
    guard_gain: float = parameter(
        0.0,
        "k_g of the TTC guard: extra -k_g closing (1 - TTC/tau)^2 (1/s)",
        minimum=0.0,
        maximum=10.0,
    )
    bilateral_weight: float = parameter(
        1.0,
        "BCM with a follower: weight of eq. 10 against "
        "eq. 11 (1 = the paper's BCM; CFM ignores it)",
        minimum=0.0,
        maximum=1.0,
    )


def free_road_accel(obs: Observation, p: LinearParameters) -> float:
    """Drive to the target speed: k_v (v_t - v)."""
    return p.speed_gain * (obs.target_speed - obs.speed)


def unilateral_accel(obs: Observation, p: LinearParameters) -> float:
    """Eq. 11: k_d (s_lead - v T) + k_v (v_lead - v)."""
    return (
        p.gap_gain * (obs.leader_gap - obs.speed * p.time_headway)
        + p.speed_gain * obs.leader_relative_speed
    )


def bilateral_accel(obs: Observation, p: LinearParameters) -> float:
    """Eq. 10: k_d (s_lead - s_follow) + k_v (r_lead - r_follow)."""
    return p.gap_gain * (obs.leader_gap - obs.follower_gap) + p.speed_gain * (
        obs.leader_relative_speed - obs.follower_relative_speed
    )


def ttc_guard_accel(obs: Observation, p: LinearParameters) -> float:
    """-k_g closing (1 - TTC / tau)^2 while TTC < tau, else 0 (closing = v - v_lead)."""
    if p.ttc_guard <= 0.0 or p.guard_gain <= 0.0:
        return 0.0
    ttc = time_to_collision(obs.leader_gap, obs.speed, obs.leader_speed)
    if ttc >= p.ttc_guard:
        return 0.0
    return p.guard_gain * obs.leader_relative_speed * (1.0 - ttc / p.ttc_guard) ** 2


def _guarded_and_capped(value: float, obs: Observation, p: LinearParameters) -> float:
    value += ttc_guard_accel(obs, p)
    return min(value, free_road_accel(obs, p)) if p.respect_speed_limit else value


def cfm_accel(obs: Observation, p: LinearParameters) -> float:
    """Linear unilateral CFM (eq. 11)."""
    if not obs.has_leader:
        return free_road_accel(obs, p)
    return _guarded_and_capped(unilateral_accel(obs, p), obs, p)


def bcm_accel(obs: Observation, p: LinearParameters) -> float:
    """Bilateral Control Model (eq. 10), eq. 11 without a follower."""
    if not obs.has_leader:
        return free_road_accel(obs, p)
    if not obs.has_follower:
        return _guarded_and_capped(unilateral_accel(obs, p), obs, p)
    weight = p.bilateral_weight
    value = weight * bilateral_accel(obs, p)
    if weight < 1.0:
        value += (1.0 - weight) * unilateral_accel(obs, p)
    return _guarded_and_capped(value, obs, p)
