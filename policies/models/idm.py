"""Intelligent Driver Model (Treiber et al. 2000; paper eqs. 8-9)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from cf_core.parameters import parameter
from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S, IDM_DEFAULTS
from policies.observation import Observation

GAP_FLOOR_M = 0.001  # keeps s*/s finite at contact (SUMO uses the same floor)


@dataclass(frozen=True)
class IDMParameters:
    """IDM parameters; defaults are the controlled vehicles' SUMO type."""

    max_accel: float = parameter(
        IDM_DEFAULTS.max_accel, "maximum acceleration a (m/s^2)", minimum=0.01, maximum=20.0
    )
    comfortable_decel: float = parameter(
        IDM_DEFAULTS.comfortable_decel,
        "comfortable deceleration b (m/s^2)",
        minimum=0.01,
        maximum=20.0,
    )
    time_headway: float = parameter(
        HUMAN_TIME_HEADWAY_S, "desired time headway T (s)", minimum=0.0, maximum=10.0
    )
    min_gap: float = parameter(
        IDM_DEFAULTS.min_gap, "jam distance s0 (m)", minimum=0.0, maximum=50.0
    )
    delta: float = parameter(
        IDM_DEFAULTS.delta, "free-road exponent delta", minimum=0.1, maximum=20.0
    )


def desired_gap(speed: float, approach_rate: float, p: IDMParameters) -> float:
    """s*(v, dv) = s0 + max(0, v T + v dv / (2 sqrt(a b))) (eq. 9); dv = v - v_leader."""
    dynamic = speed * p.time_headway + speed * approach_rate / (
        2.0 * math.sqrt(p.max_accel * p.comfortable_decel)
    )
    return p.min_gap + max(0.0, dynamic)


def idm_accel(obs: Observation, p: IDMParameters) -> float:
    """IDM acceleration (eq. 8), v0 = the lane's target speed; free road without a leader."""
    free: float = 1.0 - (obs.speed / max(obs.target_speed, GAP_FLOOR_M)) ** p.delta
    if not obs.has_leader:
        return p.max_accel * free
    s_star = desired_gap(obs.speed, -obs.leader_relative_speed, p)
    gap = max(obs.leader_gap, GAP_FLOOR_M)
    return p.max_accel * (free - (s_star / gap) ** 2)
