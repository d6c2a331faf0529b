"""Plain-Python vehicle state: the fields of ``cf_msgs/VehicleState``.

The message's field list is written once, in ``msgs_schema/msg/VehicleState.msg``; this
ROS-free dataclass cannot be generated from it, so ``check_against`` compares the two field
by field (names and types) whenever the ROS side loads its codec (``cf_common.cdr``, i.e.
when a node starts) and in ``tests/test_cdr.py``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

from cf_core.message_definitions import Field


@dataclass(frozen=True)
class VehicleState:
    """One vehicle and its neighbours at one step (m, m/s, m/s^2; gaps bumper to bumper)."""

    vehicle_id: str
    step: int
    time_s: float
    position: float
    speed: float
    accel: float
    length: float
    speed_limit: float
    has_leader: bool = False
    leader_id: str = ""
    leader_gap: float = 0.0
    leader_speed: float = 0.0
    leader_length: float = 0.0
    has_follower: bool = False
    follower_id: str = ""
    follower_gap: float = 0.0
    follower_speed: float = 0.0


# The message's ``stamp`` is ``time_s`` here; its ``episode_id`` is not a field of the state
# (the codec takes it separately); every other field is shared one to one.
STAMP, EPISODE = "stamp", "episode_id"
# The fields shared one to one with cf_msgs/VehicleState (``step`` and ``stamp`` aside).
MESSAGE_FIELDS = tuple(f.name for f in fields(VehicleState) if f.name not in ("step", "time_s"))


class MessageMismatch(ValueError):
    """A hand-written type and its .msg definition disagree (the message names the field)."""


def check_against(definition: Sequence[Field], where: str = "cf_msgs/VehicleState") -> None:
    """Raise MessageMismatch, naming the field, unless VehicleState matches ``definition``."""
    ours = {f.name: f.type for f in fields(VehicleState)}
    theirs = {f.name: f for f in definition}
    stamp = theirs.get(STAMP)
    if stamp is None or stamp.type != "builtin_interfaces/Time" or EPISODE not in theirs:
        raise MessageMismatch(
            f"{where} needs builtin_interfaces/Time {STAMP} "
            f"(VehicleState.time_s) and {EPISODE} (passed to the codec "
            "separately)"
        )
    for name, field in theirs.items():
        if name in (STAMP, EPISODE):
            continue
        if name not in ours:
            raise MessageMismatch(
                f"{where} field {field} has no counterpart in "
                f"cf_core.vehicle_state.VehicleState: add it there"
            )
        if field.array is not None or ours[name] != field.python_type:
            raise MessageMismatch(
                f"cf_core.vehicle_state.VehicleState.{name} is {ours[name]} "
                f"but {where} has {field} ({field.python_type})"
            )
    for name in sorted(set(ours) - set(theirs) - {"time_s"}):
        raise MessageMismatch(
            f"cf_core.vehicle_state.VehicleState.{name} is not a field of "
            f"{where}: add it to the .msg or remove it"
        )


def state_from_message(message: Any) -> VehicleState:
    """A VehicleState from any cf_msgs/VehicleState object (rclpy's or a bag reader's)."""
    stamp = message.stamp
    return VehicleState(
        step=int(message.step),
        time_s=stamp.sec + stamp.nanosec * 1e-9,
        **{name: getattr(message, name) for name in MESSAGE_FIELDS},
    )
