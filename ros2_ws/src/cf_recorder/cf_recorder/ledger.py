"""What the bag still lacks, from what the snapshots say was sent (plain Python, no ROS).

Every step the bridge publishes one state per controllable vehicle in the network, and a
vehicle that was not a fallback step was driven by its controller's answer, which is a
command for that step (lockstep; in realtime the controller still answers every state).
States and commands come from other writers than the snapshot, so after a stall the
reliable repair of what the recorder missed can arrive seconds later (on the writer's
next heartbeat). The recorder closes its bag only once nothing is owed, or after its
longest wait. Per vehicle and kind only two small sets are kept: steps bagged before their
snapshot came, and snapshot steps whose message has not been bagged yet.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Owed:
    """One kind of message of one vehicle: which steps the bag owes, which came early."""

    missing: set[int] = field(default_factory=set)  # a snapshot says sent, not bagged yet
    ahead: set[int] = field(default_factory=set)  # bagged, its snapshot not seen yet

    def sent(self, step: int) -> None:
        if step in self.ahead:
            self.ahead.discard(step)
        else:
            self.missing.add(step)

    def bagged(self, step: int) -> None:
        if step in self.missing:
            self.missing.discard(step)
        elif step not in self.ahead:
            self.ahead.add(step)


@dataclass
class BagLedger:
    """States and commands owed to the bag, per vehicle of ``vehicle_ids``."""

    vehicle_ids: tuple[str, ...]
    marker_period_steps: int = 0  # the bridge's markers every this many steps (0: none)
    states: dict[str, Owed] = field(init=False)
    commands: dict[str, Owed] = field(init=False)
    markers: Owed = field(init=False)  # the vehicle markers of the published steps

    def __post_init__(self) -> None:
        self.states = {v: Owed() for v in self.vehicle_ids}
        self.commands = {v: Owed() for v in self.vehicle_ids}
        self.markers = Owed()

    def snapshot(self, step: int, vehicles: dict[str, bool]) -> None:
        """Step ``step``'s snapshot: each vehicle in the network, whether it fell back."""
        if self.marker_period_steps and step % self.marker_period_steps == 0:
            self.markers.sent(step)
        for vehicle_id, fallback in vehicles.items():
            if vehicle_id in self.states:
                self.states[vehicle_id].sent(step)
                if not fallback:
                    self.commands[vehicle_id].sent(step)

    def owed(self) -> tuple[int, int, int]:
        """(states, commands, marker arrays) the snapshots say were sent and the bag does not
        hold yet."""
        return (
            sum(len(o.missing) for o in self.states.values()),
            sum(len(o.missing) for o in self.commands.values()),
            len(self.markers.missing),
        )
