"""Follower sensitivity: how much a controller's command changes with its follower.

A bilateral controller should react to the vehicle behind it; one that ignores the
follower is unilateral whatever its inputs. At a set of steady operating points (every
vehicle at the target headway, equal speeds) the follower's gap and then its relative speed
are changed alone, and the command's change is recorded:

- ``gap_effect``: command with the follower 50 m behind minus with it 15 m behind (m/s^2);
  BCM's law (eq. 10) gives -k_d x 35 m: it drops back towards a far follower;
- ``closing_effect``: command with the follower closing in at 2 m/s minus with it falling
  back at 2 m/s; BCM gives +k_v x 4 m/s: it moves away from a closing follower.

Each is the median over the operating points, with the median absolute value beside it.
A controller is a function from an ``Observation`` (or, for a centralized policy, a list
of them, one per group member) to commands.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from policies.observation import Observation

NEAR_FOLLOWER_M, FAR_FOLLOWER_M = 15.0, 50.0
CLOSING_SPEED = 2.0  # m/s: the follower's relative speed is -2 (closing) and +2 (falling back)
SPEEDS = (10.0, 15.0, 20.0, 25.0)
VEHICLE_LENGTH = 5.0
TARGET_SPEED = 28.0


def operating_points(target_headway: float, dt: float = 0.1) -> list[Observation]:
    """Steady following at the target headway (front to front) at each of ``SPEEDS``."""
    points = []
    for speed in SPEEDS:
        gap = speed * target_headway - VEHICLE_LENGTH
        points.append(
            Observation(
                speed=speed,
                leader_gap=gap,
                leader_relative_speed=0.0,
                follower_gap=gap,
                follower_relative_speed=0.0,
                target_speed=TARGET_SPEED,
                previous_accel=0.0,
                dt=dt,
                leader_length=VEHICLE_LENGTH,
            )
        )
    return points


def follower_sensitivity(
    command: Callable[[Observation], float], points: Sequence[Observation]
) -> dict[str, float]:
    """The median (and median absolute) ``gap_effect`` and ``closing_effect`` of
    ``command`` over ``points``."""

    def changed(point: Observation, **fields: Any) -> float:
        return command(dataclasses.replace(point, **fields))

    gap = [
        changed(p, follower_gap=FAR_FOLLOWER_M) - changed(p, follower_gap=NEAR_FOLLOWER_M)
        for p in points
    ]
    closing = [
        changed(p, follower_relative_speed=-CLOSING_SPEED)
        - changed(p, follower_relative_speed=CLOSING_SPEED)
        for p in points
    ]
    return {
        "gap_effect": float(np.median(gap)),
        "gap_effect_abs": float(np.median(np.abs(gap))),
        "closing_effect": float(np.median(closing)),
        "closing_effect_abs": float(np.median(np.abs(closing))),
    }


def member_command(
    joint: Callable[[list[Observation]], Sequence[float]], members: int, member: int
) -> Callable[[Observation], float]:
    """A centralized controller seen from one group member: every member at the same
    operating point, only ``member``'s own observation changed, its own command read."""

    def command(obs: Observation) -> float:
        steady = dataclasses.replace(obs, follower_gap=obs.leader_gap, follower_relative_speed=0.0)
        group = [steady] * members
        group[member] = obs
        return float(joint(group)[member])

    return command
