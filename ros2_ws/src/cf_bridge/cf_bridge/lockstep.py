"""The bridge's lockstep bookkeeping, as plain data and functions (no ROS, no clock).

What the bridge node decides every step, apart from moving messages: which commands count for
the step being driven (``judge``, ``CommandInbox``), which of them the World gets
(``StepCommands``), how long it waits for them and for whom (``LockstepWait``), which
controllers are attached or gone (``AttachTracker``, ``one_node_controls``), whether the
recorder listens (``recorder_listening``) and which vehicles have left the network
(``newly_departed``). Times are passed in (wall-clock seconds from whatever monotonic
clock the caller reads), so every decision here is deterministic and tested by hand in
``tests/test_lockstep.py``; the node (``bridge_node``) only reads the clock, spins, logs and
publishes.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Collection, Container, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

from cf_common.cdr import Command
from cf_common.matching import every_discovered_matched
from policies.registry import SUMO_MODEL

ATTACHED_REFRESH_S = 0.25  # how often the bridge asks DDS which controllers are alive (s)
REALTIME_FRESHNESS_STEPS = 2  # realtime mode: a command older than this many steps is stale


class Verdict(enum.Enum):
    """What becomes of one arriving command."""

    ACCEPTED = "accepted"  # for the current step (realtime: or an older one): kept
    FOREIGN = "foreign"  # another episode's (another graph, a bag, by hand): counted
    # for another vehicle, or a step not yet published: counted as rejected
    MISADDRESSED = "misaddressed"
    LATE = "late"  # lockstep: answers a step already driven: discarded, counted


def judge(message: Command, vehicle_id: str, episode_id: int, step: int, lockstep: bool) -> Verdict:
    """The verdict on ``message``, arrived on ``vehicle_id``'s command topic at ``step``.

    Checked in this order: the episode first (a foreign command says nothing about this
    run's steps), then the addressee and a step from the future (a command can only answer
    a state already published), then, in lockstep only, a step already driven (in realtime
    the freshest command drives, whatever step it answered).
    """
    if message.episode_id != episode_id:
        return Verdict.FOREIGN
    if message.vehicle_id != vehicle_id or message.step > step:
        return Verdict.MISADDRESSED
    if message.step < step and lockstep:
        return Verdict.LATE
    return Verdict.ACCEPTED


class StepCommands(NamedTuple):
    """What the World is told for one step, from the commands that count for it."""

    commands: dict[str, float]  # m/s^2 per vehicle whose controller drives it
    sumo_driven: list[str]  # vehicles whose controller is ``sumo``: SUMO drives on purpose
    names: dict[str, str]  # the controller (model) name each command came from
    shielded: list[str]  # commands the safety shield made (may brake harder)


def step_commands(source: Mapping[str, Command]) -> StepCommands:
    """Split the step's commands into the World's arguments (``World.step``).

    A command from the ``sumo`` controller carries no acceleration to apply: its vehicle is
    handed to SUMO on purpose, which the World does not count as a fallback. A command
    whose model failed (``model_failed``) is no command: the World's fallback drives that
    vehicle and counts the step as a fallback step.
    """
    commands, sumo_driven, names, shielded = {}, [], {}, []
    for vehicle_id, message in source.items():
        if message.model_failed:
            continue
        names[vehicle_id] = message.controller
        if message.controller == SUMO_MODEL:
            sumo_driven.append(vehicle_id)
        else:
            commands[vehicle_id] = message.accel
            if message.shield_active:
                shielded.append(vehicle_id)
    return StepCommands(commands, sumo_driven, names, shielded)


class StepCounts(NamedTuple):
    """The command counters of one driven step, as its snapshot reports them."""

    rejected: int  # the World's rejected commands plus misaddressed ones
    late: int  # lockstep answers to a step already driven
    foreign: int  # commands of another episode
    first_foreign: bool  # the episode's first foreign commands came this step (warn once)
    malformed: int = 0  # messages on command topics that did not decode
    model_errors: int = 0  # accepted commands whose model failed (``model_failed``)
    controller_dropped: int = 0  # inputs the controllers reported dropped (``dropped_inputs``)


@dataclass
class CommandInbox:
    """The commands a bridge has accepted, and the counts of those it has not.

    ``received`` holds the current step's accepted commands (lockstep applies these and
    nothing else; emptied by ``new_step``), ``latest`` each vehicle's newest accepted command
    (realtime applies these while fresh). Late, misaddressed and foreign commands are counted
    per step until ``close_step`` reports and resets them, and summed over the episode.
    So are messages that did not decode (``note_malformed``), accepted commands whose model
    failed, and the dropped inputs the controllers report in their own commands (accepted or
    late: a late command is still ours).
    """

    episode_id: int
    lockstep: bool = True
    received: dict[str, Command] = field(default_factory=dict)
    latest: dict[str, Command] = field(default_factory=dict)
    step_late: int = 0
    step_misaddressed: int = 0
    step_foreign: int = 0
    late_total: int = 0
    foreign_total: int = 0
    step_malformed: int = 0
    step_model_errors: int = 0
    step_controller_dropped: int = 0
    malformed_total: int = 0
    model_errors_total: int = 0
    controller_dropped_total: int = 0

    def note_malformed(self) -> None:
        """A message on a command topic that is not an AccelCommand (dropped)."""
        self.step_malformed += 1

    def offer(self, vehicle_id: str, message: Command, step: int) -> Verdict:
        """Take in ``message`` from ``vehicle_id``'s command topic while ``step`` is current."""
        verdict = judge(message, vehicle_id, self.episode_id, step, self.lockstep)
        if verdict in (Verdict.ACCEPTED, Verdict.LATE):
            self.step_controller_dropped += message.dropped_inputs
        if verdict is Verdict.ACCEPTED:
            self.received[vehicle_id] = message
            self.latest[vehicle_id] = message
            self.step_model_errors += message.model_failed
        elif verdict is Verdict.FOREIGN:
            self.step_foreign += 1
        elif verdict is Verdict.MISADDRESSED:
            self.step_misaddressed += 1
        else:
            self.step_late += 1
        return verdict

    def new_step(self) -> None:
        """Forget the last step's commands before the next step's states go out."""
        self.received = {}

    def source(self, step: int) -> dict[str, Command]:
        """The commands that drive ``step``: lockstep this step's; realtime the fresh newest."""
        if self.lockstep:
            return self.received
        return {v: m for v, m in self.latest.items() if step - m.step <= REALTIME_FRESHNESS_STEPS}

    def close_step(self, world_rejected: int) -> StepCounts:
        """The driven step's counts (``world_rejected``: the World's); reset them, add them up."""
        counts = StepCounts(
            world_rejected + self.step_misaddressed,
            self.step_late,
            self.step_foreign,
            self.step_foreign > 0 and self.foreign_total == 0,
            self.step_malformed,
            self.step_model_errors,
            self.step_controller_dropped,
        )
        self.late_total += self.step_late
        self.foreign_total += self.step_foreign
        self.malformed_total += self.step_malformed
        self.model_errors_total += self.step_model_errors
        self.controller_dropped_total += self.step_controller_dropped
        self.step_late = self.step_misaddressed = self.step_foreign = 0
        self.step_malformed = self.step_model_errors = self.step_controller_dropped = 0
        return counts


def step_timeout(step: int, command_timeout_s: float, attach_timeout_s: float) -> float:
    """How long (wall s) lockstep waits for ``step``'s commands.

    The first answer may take longer (a controller still warming up, or on a shared domain
    another graph's controller counted as attached before ours): step 0 waits up to
    ``attach_timeout_s``; every later step ``command_timeout_s``.
    """
    return max(command_timeout_s, attach_timeout_s) if step == 0 else command_timeout_s


@dataclass(frozen=True)
class LockstepWait:
    """One step's wait: the vehicles whose commands it waits for, until ``deadline``.

    Only attached controllers (``one_node_controls``) whose vehicle is in
    the network this step are waited for. A vehicle still ``missing`` at the deadline gets
    no command, so the World hands it to SUMO's own model for the step (a fallback step,
    counted in ``World.counters.fallback_steps`` and flagged in the snapshot).
    """

    step: int
    waiting_for: tuple[str, ...]
    timeout_s: float
    deadline: float  # on the caller's clock

    @classmethod
    def begin(
        cls,
        step: int,
        attached: Iterable[str],
        present: Container[str],
        now: float,
        command_timeout_s: float,
        attach_timeout_s: float,
    ) -> LockstepWait:
        """Start waiting at wall time ``now`` for the attached vehicles in ``present``."""
        timeout = step_timeout(step, command_timeout_s, attach_timeout_s)
        return cls(step, tuple(v for v in attached if v in present), timeout, now + timeout)

    def complete(self, received: Container[str]) -> bool:
        """Every awaited vehicle has answered."""
        return all(v in received for v in self.waiting_for)

    def remaining(self, now: float) -> float:
        """Wall seconds left at ``now`` (0 or less: the deadline has passed)."""
        return self.deadline - now

    def missing(self, received: Container[str]) -> list[str]:
        """The awaited vehicles without an answer: at the deadline, SUMO drives them."""
        return [v for v in self.waiting_for if v not in received]


class AttachChange(NamedTuple):
    """Controllers that went away or came (back) at one refresh, sorted by vehicle."""

    gone: list[str]  # attached before, not now, and their vehicle still in the network
    joined: list[str]  # not attached before, now (never reported at the first refresh)


@dataclass
class AttachTracker:
    """Which vehicles have a live controller, refreshed at most every ``refresh_s``.

    Asking DDS for the publisher count of every command topic every step costs more than
    the step with 100 controlled vehicles, so the answer is kept for ``refresh_s`` of wall
    time.
    """

    refresh_s: float = ATTACHED_REFRESH_S
    attached: set[str] = field(default_factory=set)
    refreshed_at: float = -math.inf

    def due(self, now: float) -> bool:
        """The kept answer is older than ``refresh_s`` at wall time ``now``."""
        return now >= self.refreshed_at + self.refresh_s

    def update(self, attached: set[str], now: float, departed: Collection[str]) -> AttachChange:
        """Keep ``attached`` (asked of DDS at ``now``); what changed since the last refresh."""
        gone = sorted(self.attached - attached - set(departed))
        joined = sorted(attached - self.attached) if self.refreshed_at > -math.inf else []
        self.attached = attached
        self.refreshed_at = now
        return AttachChange(gone, joined)


Endpoint = tuple[str, str]  # a node seen in the ROS graph: (namespace, node name)
# what the graph reports for an endpoint whose node it does not know yet (rmw_dds_common:
# DDS discovered the endpoint before the node's entry on ros_discovery_info arrived)
UNKNOWN_NODE: Endpoint = ("_NODE_NAMESPACE_UNKNOWN_", "_NODE_NAME_UNKNOWN_")


def one_node_controls(
    command_publishers: Iterable[Endpoint], state_subscribers: Iterable[Endpoint]
) -> bool:
    """Whether one node both publishes a vehicle's commands and takes its states.

    That is what a controller does (a node of its own, one in a container, a centralized
    group's node). A ``ros2 topic pub``, a probe or a replayed bag only publishes commands and
    the recorder only takes states, so neither alone makes the vehicle's controller
    "attached": the bridge neither starts nor waits for it. Endpoints whose node the graph
    does not know yet (``UNKNOWN_NODE``) prove nothing: every such endpoint reads as the
    same node, so a probe publishing commands and another taking states, both discovered
    before their nodes' names, once passed for a controller (under load, in CI: the bridge
    started on them and all 40 steps fell back to SUMO).
    """
    return bool((set(command_publishers) - {UNKNOWN_NODE}) & set(state_subscribers))


def recorder_listening(
    matched: int, snapshot_subscribers: Sequence[Endpoint], recorder_node: str
) -> bool:
    """Whether the recorder's own snapshot subscription is matched, so the bridge may start.

    ``snapshot_subscribers`` are the compatible subscriptions the graph shows on the
    snapshot topic. Any other subscriber (``ros2 topic echo``, a probe) does not count: the
    recorder subscribes only once it is matched with every recorded topic, and starting
    before that loses the first steps. An empty ``recorder_node`` accepts any subscriber.
    """
    named = not recorder_node or any(name == recorder_node for _, name in snapshot_subscribers)
    return named and every_discovered_matched(matched, len(snapshot_subscribers))


def newly_departed(
    ids: Sequence[str], present: Container[str], announced: Container[str]
) -> list[str]:
    """Controllable vehicles not in the network this step and not yet announced as gone.

    All of them are inserted at reset and teleporting is off, so a vehicle that is missing
    has left for good.
    """
    return [v for v in ids if v not in present and v not in announced]
