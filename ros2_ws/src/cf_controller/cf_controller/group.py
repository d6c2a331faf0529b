"""A centralized controller's group of one step: which states it has, when it may answer.

A centralized policy commands its own vehicle from the joint observation of its group (its
vehicle and the ones around it, ``policies.registry.group_members``). Each member's state of
a step arrives on its own topic, in any order; a member may have left the network (the
bridge announces the first step it is gone) or be silent. ``GroupCollection`` keeps the
states per step and says, step by step, whether the group is complete (answer now), still
incomplete (wait, with a wall-clock deadline the node keeps) or already answered. The node
(``controller_node``) only wires it to rclpy: subscriptions, the member timer, publishing.
No rclpy import here; tested by hand like ``cf_bridge.lockstep``.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import Enum

from cf_core.vehicle_state import VehicleState


class Readiness(Enum):
    """What a step's group allows: answer, wait for members, or nothing (answered, or
    without our own state yet)."""

    ANSWER = "answer"
    WAIT = "wait"
    NONE = "none"


class GroupCollection:
    """The states of ``vehicle_id``'s group, per step, until each step is answered."""

    def __init__(self, vehicle_id: str) -> None:
        self.vehicle_id = vehicle_id
        self.states: dict[int, dict[str, VehicleState]] = {}
        self.answered_step = -1
        self.absent: set[str] = set()  # members given up on after the member timeout
        self.departed: dict[str, int] = {}  # member -> first step it is out of the network

    def clear(self) -> None:
        """Forget the collected states (the group changed: a swap to another policy)."""
        self.states.clear()

    def add(self, state: VehicleState) -> bool:
        """Keep a member's state; False when its step is already answered."""
        if state.step <= self.answered_step:
            return False
        self.states.setdefault(state.step, {})[state.vehicle_id] = state
        self.absent.discard(state.vehicle_id)
        return True

    def depart(self, vehicle_id: str, step: int) -> list[int]:
        """A member is out of the network from ``step`` on; the pending steps to look at
        again, in order."""
        self.departed[vehicle_id] = step
        return sorted(s for s in self.states if s > self.answered_step)

    def gone(self, vehicle_id: str, step: int) -> bool:
        """Whether the member is out of the network at ``step`` or given up on."""
        departed = self.departed.get(vehicle_id)
        return (departed is not None and departed <= step) or vehicle_id in self.absent

    def readiness(self, step: int, group: Sequence[str]) -> Readiness:
        """Whether ``step`` can be answered: our state and every member still in the
        network are there."""
        states = self.states.get(step)
        if step <= self.answered_step or states is None or self.vehicle_id not in states:
            return Readiness.NONE
        if all(v in states or self.gone(v, step) for v in group):
            return Readiness.ANSWER
        return Readiness.WAIT

    def give_up(self, step: int, group: Sequence[str]) -> list[str] | None:
        """The member timeout of ``step`` ran out: the members neither heard of nor
        announced departed are left out from now on (returned); None when the step no
        longer waits."""
        if step <= self.answered_step or step not in self.states:
            return None
        states = self.states[step]
        missing = [v for v in group if v not in states and not self.gone(v, step)]
        self.absent.update(missing)
        return missing

    def take(self, step: int) -> dict[str, VehicleState]:
        """The states of ``step`` to answer it with; that step and every earlier one are
        done."""
        states = self.states[step]
        for old in [s for s in self.states if s <= step]:
            del self.states[old]
        self.answered_step = step
        return states
