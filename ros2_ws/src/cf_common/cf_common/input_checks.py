"""What a node does with an input it cannot use: name its kind, count it, log it, drop it.

Every subscribed topic of the graph may carry hostile input (a ``ros2 topic pub``, a buggy
or malicious peer, a replayed bag, a corrupted sample): bytes that do not decode
(``cf_common.cdr.DecodeError``), a message whose numbers are NaN, infinite or physically
absurd, a vehicle's topic carrying another vehicle's message. No node may die of it or act
on it. The node catches exactly ``DecodeError`` and checks what decoded with the functions
here (no ROS, tested by hand in ``tests/test_hostile_input.py``), then counts the message in
a ``DroppedInputs`` and drops it. The counts reach the recorder's summary
(``malformed_messages``, see docs/RELIABILITY.md); the log says what was dropped, at most once
per ``LOG_EVERY_S`` per topic and kind.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import fields
from typing import Any, NamedTuple

from cf_core.vehicle_state import VehicleState

MALFORMED = "malformed"  # not a message of the topic's type (DecodeError)
NON_FINITE = "non_finite"  # a NaN or infinite number
OUT_OF_RANGE = "out_of_range"  # a number no vehicle can have, or a step outside the episode
WRONG_VEHICLE = "wrong_vehicle"  # another vehicle's message on a vehicle's topic
KINDS = (MALFORMED, NON_FINITE, OUT_OF_RANGE, WRONG_VEHICLE)
LOG_EVERY_S = 5.0

# Bounds no simulated vehicle reaches: what lies outside is garbage, not driving. They are
# wide on purpose (a collision can give a negative gap and a large deceleration); a value
# that is merely wrong but physically possible cannot be told from a real one here.
MAX_SPEED = 1000.0  # m/s, speeds and speed limits (>= 0)
MAX_ACCEL = 1000.0  # m/s^2, |applied acceleration|
MAX_LENGTH = 1000.0  # m, vehicle lengths
GAP_RANGE = (-1e4, 1e7)  # m, bumper-to-bumper gaps
MAX_POSITION = 1e10  # m, |odometer|
_FLOATS = tuple(f.name for f in fields(VehicleState) if f.type == "float")
_SPEEDS = ("speed", "speed_limit", "leader_speed", "follower_speed")


class Problem(NamedTuple):
    kind: str  # one of KINDS
    reason: str  # for the log


def state_problem(state: VehicleState, vehicle_id: str | None = None) -> Problem | None:
    """Why ``state`` (from ``vehicle_id``'s topic, if given) must not be used; None if it may."""
    if vehicle_id is not None and state.vehicle_id != vehicle_id:
        return Problem(WRONG_VEHICLE, f"a state of {state.vehicle_id!r}")
    for name in _FLOATS:
        if not math.isfinite(getattr(state, name)):
            return Problem(NON_FINITE, f"{name} = {getattr(state, name)}")
    for name in _SPEEDS:
        if not 0.0 <= getattr(state, name) <= MAX_SPEED:
            return Problem(OUT_OF_RANGE, f"{name} = {getattr(state, name)} m/s")
    if abs(state.accel) > MAX_ACCEL:
        return Problem(OUT_OF_RANGE, f"accel = {state.accel} m/s^2")
    if not 0.0 < state.length <= MAX_LENGTH or not 0.0 <= state.leader_length <= MAX_LENGTH:
        return Problem(OUT_OF_RANGE, f"length {state.length} m, leader {state.leader_length} m")
    for name in ("leader_gap", "follower_gap"):
        if not GAP_RANGE[0] <= getattr(state, name) <= GAP_RANGE[1]:
            return Problem(OUT_OF_RANGE, f"{name} = {getattr(state, name)} m")
    if abs(state.position) > MAX_POSITION:
        return Problem(OUT_OF_RANGE, f"position = {state.position} m")
    return None


def snapshot_problem(snapshot: Any, dt: float, steps: int, last_step: int) -> Problem | None:
    """Why a decoded ``cdr.Snapshot`` must not be recorded; None if it may.

    ``dt`` and ``steps``: the scenario's; ``last_step``: the last snapshot recorded (-1 for
    none). The arrays must be parallel; a step already recorded or past the episode, another
    step length, or a vehicle state that ``state_problem`` refuses, is refused.
    """
    count = len(snapshot.vehicles)
    for name in (
        "controllable",
        "commanded_accel",
        "applied_accel",
        "controller",
        "fallback",
        "clipped",
        "shield_active",
    ):
        if len(getattr(snapshot, name)) != count:
            return Problem(MALFORMED, f"{len(getattr(snapshot, name))} {name} for {count} vehicles")
    if len(snapshot.collision_colliders) != len(snapshot.collision_victims):
        return Problem(MALFORMED, "collision_colliders and collision_victims differ in length")
    if not math.isfinite(snapshot.dt) or any(
        not math.isfinite(a) for a in snapshot.applied_accel if not math.isnan(a)
    ):
        return Problem(NON_FINITE, f"dt = {snapshot.dt} or an infinite applied_accel")
    if abs(snapshot.dt - dt) > 1e-9:
        return Problem(OUT_OF_RANGE, f"dt = {snapshot.dt} s, not {dt} s")
    if not last_step < snapshot.step < steps:
        return Problem(
            OUT_OF_RANGE, f"step {snapshot.step} (recorded up to {last_step} of {steps})"
        )
    for state in snapshot.vehicles:
        problem = state_problem(state)
        if problem is not None:
            return Problem(problem.kind, f"{state.vehicle_id}: {problem.reason}")
    return None


class DroppedInputs:
    """The inputs one node dropped, by kind; a warning per topic and kind at most every
    ``every_s`` (the first one at once), naming the topic, the kind, the count so far and
    the last reason.

    ``since_taken`` is what ``take`` hands on (a controller reports it in its next command).
    """

    def __init__(
        self, logger: Any, every_s: float = LOG_EVERY_S, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.logger, self.every_s, self.clock = logger, every_s, clock
        self.counts = dict.fromkeys(KINDS, 0)
        self.by_topic: dict[tuple[str, str], int] = {}
        self.since_taken = 0
        self._logged_at: dict[tuple[str, str], float] = {}

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def drop(self, topic: str, kind: str, reason: str) -> None:
        """Count one dropped message of ``kind`` from ``topic``; log it if due."""
        key = (topic, kind)
        self.counts[kind] += 1
        self.by_topic[key] = self.by_topic.get(key, 0) + 1
        self.since_taken += 1
        now = self.clock()
        if now - self._logged_at.get(key, -math.inf) >= self.every_s:
            self._logged_at[key] = now
            self.logger.warning(
                f"dropped {self.by_topic[key]} {kind} message(s) on {topic} so "
                f"far (last: {reason[:200]})"
            )

    def take(self) -> int:
        """The drops since the last ``take``, and start counting anew."""
        taken, self.since_taken = self.since_taken, 0
        return taken

    def describe(self) -> str:
        """``3 malformed (/a 2, /b 1), 1 non_finite (/a 1)``, or ``none``."""
        return (
            ", ".join(
                f"{n} {kind} ("
                + ", ".join(
                    f"{topic} {count}"
                    for (topic, k), count in sorted(self.by_topic.items())
                    if k == kind
                )
                + ")"
                for kind, n in self.counts.items()
                if n
            )
            or "none"
        )
