"""cf_msgs <-> the pure packages' dataclasses, one field list for both directions."""
from __future__ import annotations

from builtin_interfaces.msg import Time

from cf_msgs.msg import VehicleState as VehicleStateMsg
from sumo_bridge.vehicle_state import VehicleState

STATE_FIELDS = ("vehicle_id", "position", "speed", "accel", "length", "speed_limit",
                "has_leader", "leader_id", "leader_gap", "leader_speed", "leader_length",
                "has_follower", "follower_id", "follower_gap", "follower_speed")


def sim_time(time_s: float) -> Time:
    """builtin_interfaces/Time of a simulation time in seconds (rounded to the nanosecond)."""
    nanoseconds = round(time_s * 1e9)
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def state_to_msg(state: VehicleState) -> VehicleStateMsg:
    message = VehicleStateMsg(stamp=sim_time(state.time_s), step=state.step)
    for name in STATE_FIELDS:
        setattr(message, name, getattr(state, name))
    return message


def msg_to_state(message: VehicleStateMsg) -> VehicleState:
    stamp = message.stamp
    return VehicleState(step=message.step, time_s=stamp.sec + stamp.nanosec * 1e-9,
                        **{name: getattr(message, name) for name in STATE_FIELDS})
