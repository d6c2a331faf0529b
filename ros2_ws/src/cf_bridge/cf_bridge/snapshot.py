"""The bridge's ``/traffic/snapshot`` of one step, assembled from the World's outcome (no ROS).

A snapshot reports one driven step: every vehicle's state at the start of the step, what its
controller commanded and what SUMO then applied, who drove it (its controller, or ``sumo``
for a fallback or an uncontrolled vehicle), the safety flags and the step's command counters
and new collisions. The node encodes it with ``cf_common.cdr.encode_snapshot`` and publishes
the bytes; ``tests/test_lockstep.py`` checks the fields by hand.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping

from cf_bridge.lockstep import StepCounts
from cf_common.cdr import Snapshot, time_parts
from cf_core.vehicle_state import VehicleState
from policies.registry import SUMO_MODEL
from sumo_bridge.world import StepOutcome


def assemble_snapshot(
    states: Mapping[str, VehicleState],
    outcome: StepOutcome,
    *,
    controllable: Collection[str],
    names: Mapping[str, str],
    shielded: Collection[str],
    counts: StepCounts,
    episode_id: int,
    dt: float,
) -> Snapshot:
    """The snapshot of step ``outcome.step``, its vehicles in the order of ``states``.

    ``states``: every vehicle's state the commands answered (step ``outcome.step``);
    ``names``: the controller name of each command applied; ``shielded``: the vehicles whose
    command the safety shield made. Stamped with the step's sim time, ``outcome.step * dt``
    (s). A vehicle without a command or measurement gets NaN; a fallback vehicle is reported
    as driven by ``sumo`` and never as shielded.
    """
    sec, nanosec = time_parts(outcome.step * dt)
    snapshot = Snapshot(
        sec,
        nanosec,
        outcome.step,
        episode_id,
        dt,
        rejected_commands=counts.rejected,
        late_commands=counts.late,
        foreign_commands=counts.foreign,
        malformed_commands=counts.malformed,
        model_errors=counts.model_errors,
        controller_dropped_inputs=counts.controller_dropped,
    )
    for vehicle_id, state in states.items():
        is_controlled = vehicle_id in controllable
        snapshot.vehicles.append(state)
        snapshot.controllable.append(is_controlled)
        snapshot.commanded_accel.append(outcome.commanded.get(vehicle_id, math.nan))
        snapshot.applied_accel.append(outcome.applied.get(vehicle_id, math.nan))
        fallback = vehicle_id in outcome.fallback
        snapshot.controller.append(
            SUMO_MODEL if fallback or not is_controlled else names.get(vehicle_id, SUMO_MODEL)
        )
        snapshot.fallback.append(fallback)
        snapshot.clipped.append(vehicle_id in outcome.clipped)
        snapshot.shield_active.append(vehicle_id in shielded and not fallback)
    snapshot.collision_colliders = [collider for collider, _ in outcome.collisions]
    snapshot.collision_victims = [victim for _, victim in outcome.collisions]
    return snapshot
