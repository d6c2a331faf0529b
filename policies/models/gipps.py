"""Gipps (1981) model in the paper's form (eq. 7): v' = min(v + a dt, v0, v_safe)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from cf_core.parameters import parameter
from policies.observation import Observation


@dataclass(frozen=True)
class GippsParameters:
    """Gipps parameters."""

    max_accel: float = parameter(3.0, "maximum acceleration a (m/s^2)", minimum=0.01, maximum=20.0)
    decel: float = parameter(3.0, "the driver's own braking b (m/s^2)", minimum=0.01, maximum=20.0)
    leader_decel: float = parameter(
        3.0, "the braking b^ the driver expects of the leader (m/s^2)", minimum=0.01, maximum=20.0
    )
    reaction_time: float = parameter(
        1.0, "reaction time tau of the safe speed (s)", minimum=0.01, maximum=10.0
    )
    min_gap: float = parameter(2.0, "standstill margin s0 (m)", minimum=0.0, maximum=50.0)


def safe_speed(obs: Observation, p: GippsParameters) -> float:
    """Largest speed from which the vehicle can stop behind a leader braking at b^.

    v_safe = -b tau + sqrt(b^2 tau^2 + b (2 (s - s0) - v tau + v_l^2 / b^)); 0 if no root.
    """
    b, tau = p.decel, p.reaction_time
    radicand = b * b * tau * tau + b * (
        2.0 * (obs.leader_gap - p.min_gap) - obs.speed * tau + obs.leader_speed**2 / p.leader_decel
    )
    if radicand <= 0.0:
        return 0.0
    return max(0.0, -b * tau + math.sqrt(radicand))


def gipps_accel(obs: Observation, p: GippsParameters) -> float:
    """(min(v + a dt, v0, v_safe) - v) / dt; no safe-speed bound without a leader."""
    candidates = [obs.speed + p.max_accel * obs.dt, obs.target_speed]
    if obs.has_leader:
        candidates.append(safe_speed(obs, p))
    return (min(candidates) - obs.speed) / obs.dt
