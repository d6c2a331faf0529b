"""Runtime safety shield: a longitudinal safe-distance filter between a model and the actuator.

RSS-style rule: after this step the vehicle must still be able to stop behind its leader
if the leader brakes from now on at ``leader_decel`` while the vehicle brakes at
``emergency_decel`` from the next step, keeping ``margin`` metres:

    gap + v_l^2 / (2 b_l) - [ (v + v') dt / 2 + v'^2 / (2 b_e) ] >= margin,  v' = max(0, v + a dt)

A command that satisfies it passes unchanged; otherwise the shield takes the largest
acceleration in [-emergency_decel, command] that does (braking at the emergency limit if
none does). Guarantee (tested): no rear-end collision with a leader that brakes no harder
than ``leader_decel``, starting from a state that satisfied the rule, when the follower can
really brake at ``emergency_decel`` and gets a command every step.

The two braking assumptions are separate parameters, as in RSS: ``emergency_decel`` is what
this vehicle is guaranteed to brake, ``leader_decel`` the hardest braking assumed of its
leader, chosen conservatively: by default (``ControlSettings.leader_max_decel``) the
simulated vehicles' physical emergency deceleration, so the guarantee covers every leader
SUMO produces; a run whose leader can brake harder says so with a warning
(``cf_harness.settings.shield_assumption_warning``).
"""

from __future__ import annotations

from dataclasses import dataclass

from cf_core.control_settings import ControlSettings
from cf_core.vehicle_types import PHYSICAL_EMERGENCY_DECEL
from policies.observation import Observation

BISECTION_STEPS = 40


@dataclass(frozen=True)
class ShieldParameters:
    """The shield's physical assumptions."""

    emergency_decel: float = 6.0  # what this vehicle can brake (m/s^2)
    leader_decel: float = PHYSICAL_EMERGENCY_DECEL  # the hardest braking assumed of the leader
    # (m/s^2)
    margin: float = 2.0  # standstill gap kept (m)
    accel_min: float = -3.0  # the actuator's normal braking limit: what an unshielded
    # command is clipped to


def shield_parameters(control: ControlSettings, accel_min: float) -> ShieldParameters:
    """The shield's assumptions for the controlled vehicles of a run (``accel_min``: the
    scenario's actuator limit)."""
    return ShieldParameters(
        emergency_decel=control.emergency_decel,
        leader_decel=control.leader_max_decel,
        accel_min=accel_min,
    )


def stopping_slack(obs: Observation, accel: float, p: ShieldParameters) -> float:
    """Gap left at standstill if ``accel`` is applied now and both then brake hard (m)."""
    v, dt = obs.speed, obs.dt
    v_next = max(0.0, v + accel * dt)
    if v + accel * dt < 0.0:  # stops within the step
        travel = v * v / (2.0 * -accel) if accel < 0.0 else 0.0
    else:
        travel = 0.5 * (v + v_next) * dt
    leader_stop = obs.leader_speed**2 / (2.0 * p.leader_decel)
    own_stop = v_next**2 / (2.0 * p.emergency_decel)
    return obs.leader_gap + leader_stop - travel - own_stop - p.margin


def shield(obs: Observation, accel: float, p: ShieldParameters) -> tuple[float, bool]:
    """(command to apply, True if the shield overrode ``accel``).

    A command passes if what the actuator will make of it (braking clipped at
    ``accel_min``) is safe; an overriding command may brake down to ``emergency_decel``.
    """
    if not obs.has_leader or stopping_slack(obs, max(accel, p.accel_min), p) >= 0.0:
        return accel, False
    low = -p.emergency_decel
    if stopping_slack(obs, low, p) < 0.0:
        return low, True
    high = max(accel, p.accel_min)
    for _ in range(BISECTION_STEPS):
        middle = 0.5 * (low + high)
        if stopping_slack(obs, middle, p) >= 0.0:
            low = middle
        else:
            high = middle
    return low, True
