"""cf_msgs <-> the pure packages' dataclasses: the fields shared with VehicleState.msg are
``MESSAGE_FIELDS``, checked against the .msg when cf_common.cdr is imported (here, too)."""

from __future__ import annotations

from builtin_interfaces.msg import Time

from cf_common.cdr import time_parts
from cf_core.vehicle_state import MESSAGE_FIELDS, VehicleState
from cf_msgs.msg import VehicleState as VehicleStateMsg


def sim_time(time_s: float) -> Time:
    """builtin_interfaces/Time of a simulation time in seconds (rounded to the nanosecond)."""
    sec, nanosec = time_parts(time_s)
    return Time(sec=sec, nanosec=nanosec)


def state_to_msg(state: VehicleState, episode_id: int = 0) -> VehicleStateMsg:
    message = VehicleStateMsg(stamp=sim_time(state.time_s), step=state.step, episode_id=episode_id)
    for name in MESSAGE_FIELDS:
        setattr(message, name, getattr(state, name))
    return message
