"""The hand-written CDR codec and rclpy read each other's bytes for every cf_msgs type.

(Bytes are not compared one for one: rclpy leaves alignment padding uninitialised and
may add trailing bytes that readers ignore.)"""
import math
import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from hypothesis import given, settings, strategies as st  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from cf_common.cdr import (Command, Snapshot, decode_command, decode_snapshot,  # noqa: E402
                           decode_vehicle_state, encode_command, encode_snapshot,
                           encode_vehicle_state, episode_of, stamp_ns_of)
from cf_common.conversions import sim_time, state_to_msg  # noqa: E402
from cf_msgs.msg import AccelCommand, TrafficSnapshot  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from cf_core.vehicle_state import VehicleState, state_from_message  # noqa: E402

names = st.text(st.characters(min_codepoint=32, max_codepoint=0x2fff), max_size=12)
reals = st.floats(allow_nan=True, allow_infinity=True, width=64)
episodes = st.integers(0, 2**64 - 1)
states = st.builds(VehicleState, vehicle_id=names, step=st.integers(0, 2**63),
                   time_s=st.floats(0, 1e6), position=reals, speed=reals, accel=reals,
                   length=reals, speed_limit=reals, has_leader=st.booleans(), leader_id=names,
                   leader_gap=reals, leader_speed=reals, leader_length=reals,
                   has_follower=st.booleans(), follower_id=names, follower_gap=reals,
                   follower_speed=reals)


def same(a, b):
    return a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


def same_state(a: VehicleState, b: VehicleState) -> bool:
    """Equal fields; the time to the nanosecond the message holds."""
    return abs(a.time_s - b.time_s) < 1e-9 * max(1.0, b.time_s) and all(
        same(x, y) for k, x, y in zip(a.__dict__, a.__dict__.values(), b.__dict__.values())
        if k != "time_s")


@settings(max_examples=200, deadline=None)
@given(states, episodes)
def test_vehicle_state_bytes_equal_rclpy(state, episode_id):
    message = state_to_msg(state, episode_id)
    data = encode_vehicle_state(state, episode_id)
    assert len(data) == len(serialize_message(message))
    back = deserialize_message(data, type(message))
    assert same_state(state_from_message(back), state) and back.episode_id == episode_id
    assert same_state(decode_vehicle_state(serialize_message(message)), state)
    assert episode_of(serialize_message(message)) == episode_id
    assert stamp_ns_of(data) == back.stamp.sec * 1_000_000_000 + back.stamp.nanosec


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999), st.integers(0, 2**63), episodes,
       names, reals, names, st.booleans())
def test_command_bytes_equal_rclpy(sec, nanosec, step, episode_id, vehicle_id, accel,
                                   controller, shield):
    command = Command(sec, nanosec, step, episode_id, vehicle_id, accel, controller, shield)
    message = AccelCommand(step=step, episode_id=episode_id, vehicle_id=vehicle_id,
                           accel=accel, controller=controller, shield_active=shield)
    message.stamp.sec, message.stamp.nanosec = sec, nanosec
    data = encode_command(command)
    assert len(data) == len(serialize_message(message))
    back = deserialize_message(data, AccelCommand)
    assert (back.stamp.sec, back.stamp.nanosec, back.step, back.episode_id, back.vehicle_id,
            back.controller, back.shield_active) == (sec, nanosec, step, episode_id,
                                                     vehicle_id, controller, shield)
    assert episode_of(data) == episode_id
    assert stamp_ns_of(data) == sec * 1_000_000_000 + nanosec
    assert same(back.accel, accel)
    decoded = decode_command(serialize_message(message))
    assert all(same(x, y) for x, y in zip(decoded.__dict__.values(), command.__dict__.values()))


@settings(max_examples=100, deadline=None)
@given(st.lists(states, max_size=6), st.data())
def test_snapshot_bytes_equal_rclpy(vehicles, data):
    n = len(vehicles)
    flags = st.lists(st.booleans(), min_size=n, max_size=n)
    floats = st.lists(reals, min_size=n, max_size=n)
    snapshot = Snapshot(
        sec=data.draw(st.integers(0, 2**31 - 1)), nanosec=data.draw(st.integers(0, 999_999_999)),
        step=data.draw(st.integers(0, 2**63)), episode_id=data.draw(episodes),
        dt=data.draw(reals), vehicles=vehicles,
        controllable=data.draw(flags), commanded_accel=data.draw(floats),
        applied_accel=data.draw(floats), controller=data.draw(st.lists(names, min_size=n,
                                                                        max_size=n)),
        fallback=data.draw(flags), clipped=data.draw(flags), shield_active=data.draw(flags),
        rejected_commands=data.draw(st.integers(0, 2**32 - 1)),
        late_commands=data.draw(st.integers(0, 2**32 - 1)),
        foreign_commands=data.draw(st.integers(0, 2**32 - 1)),
        collision_colliders=data.draw(st.lists(names, max_size=3)),
        collision_victims=data.draw(st.lists(names, max_size=3)))
    message = TrafficSnapshot(step=snapshot.step, episode_id=snapshot.episode_id,
                              dt=snapshot.dt)
    message.stamp.sec, message.stamp.nanosec = snapshot.sec, snapshot.nanosec
    message.vehicles = [state_to_msg(v, snapshot.episode_id) for v in vehicles]
    for name in ("controllable", "commanded_accel", "applied_accel", "controller", "fallback",
                 "clipped", "shield_active", "collision_colliders", "collision_victims"):
        setattr(message, name, getattr(snapshot, name))
    message.rejected_commands = snapshot.rejected_commands
    message.late_commands = snapshot.late_commands
    message.foreign_commands = snapshot.foreign_commands
    encoded = encode_snapshot(snapshot)
    back = deserialize_message(encoded, TrafficSnapshot)
    assert all(same_state(state_from_message(a), b) for a, b in zip(back.vehicles, vehicles))
    assert list(back.controller) == snapshot.controller and back.step == snapshot.step
    assert [bool(x) for x in back.fallback] == snapshot.fallback
    assert list(back.collision_victims) == snapshot.collision_victims
    assert back.late_commands == snapshot.late_commands
    assert back.foreign_commands == snapshot.foreign_commands
    assert back.episode_id == snapshot.episode_id == episode_of(encoded)
    assert all(v.episode_id == snapshot.episode_id for v in back.vehicles)
    assert all(map(same, back.applied_accel, snapshot.applied_accel))
    decoded = decode_snapshot(serialize_message(message))
    assert all(same_state(a, b) for a, b in zip(decoded.vehicles, vehicles))
    assert len(decoded.vehicles) == n
    for name in ("sec", "nanosec", "step", "episode_id", "foreign_commands", "controllable", "controller", "fallback", "clipped",
                 "shield_active", "rejected_commands", "late_commands", "collision_colliders",
                 "collision_victims"):
        assert getattr(decoded, name) == getattr(snapshot, name), name
    assert all(map(same, decoded.applied_accel, snapshot.applied_accel))
    assert all(map(same, decoded.commanded_accel, snapshot.commanded_accel))


def test_sim_time_and_the_codec_agree_on_stamps():
    for time_s in (0.0, 0.1, 12.3, 359.9, 1e6 + 0.7):
        stamp = sim_time(time_s)
        state = VehicleState("a", 1, time_s, 0, 0, 0, 5, 30)
        assert decode_vehicle_state(encode_vehicle_state(state, 3)).time_s == \
            stamp.sec + stamp.nanosec * 1e-9
        clock = serialize_message(Clock(clock=stamp))
        assert stamp_ns_of(clock) == stamp.sec * 1_000_000_000 + stamp.nanosec
