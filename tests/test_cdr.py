"""The codec derived from the .msg files writes the bytes rclpy and rosbags write.

References independent of the code under test: rclpy's own serializer (over the types built
from msgs_schema) and rosbags' (from the .msg text). rclpy leaves alignment padding
uninitialised and may append 4 or 8 bytes that readers ignore, so its bytes are compared on
every byte the codec does not leave as zero padding; rosbags zeroes padding and appends
nothing, so its bytes are compared one for one."""

import importlib
import math
import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings, strategies as st  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from cf_common import cdr  # noqa: E402
from cf_common.cdr import (  # noqa: E402
    Command,
    MessageCodec,
    Snapshot,
    decode_command,
    decode_snapshot,
    decode_vehicle_state,
    encode_command,
    encode_snapshot,
    encode_vehicle_state,
    episode_of,
    generated_binding,
    stamp_ns_of,
)
from cf_common.conversions import sim_time, state_to_msg  # noqa: E402
from cf_core.message_definitions import SOURCE, parse  # noqa: E402
from cf_core.vehicle_state import MessageMismatch, VehicleState, state_from_message  # noqa: E402
from cf_harness.reporting.bags import typestore_with_cf_msgs  # noqa: E402
from cf_msgs.msg import AccelCommand, TrafficSnapshot, VehicleState as VehicleStateMsg  # noqa: E402

names = st.text(st.characters(min_codepoint=32, max_codepoint=0x2FFF), max_size=12)
reals = st.floats(allow_nan=True, allow_infinity=True, width=64)
episodes = st.integers(0, 2**64 - 1)
states = st.builds(
    VehicleState,
    vehicle_id=names,
    step=st.integers(0, 2**63),
    time_s=st.floats(0, 1e6),
    position=reals,
    speed=reals,
    accel=reals,
    length=reals,
    speed_limit=reals,
    has_leader=st.booleans(),
    leader_id=names,
    leader_gap=reals,
    leader_speed=reals,
    leader_length=reals,
    has_follower=st.booleans(),
    follower_id=names,
    follower_gap=reals,
    follower_speed=reals,
)


def same(a, b):
    return a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


def same_state(a: VehicleState, b: VehicleState) -> bool:
    """Equal fields; the time to the nanosecond the message holds."""
    return abs(a.time_s - b.time_s) < 1e-9 * max(1.0, b.time_s) and all(
        same(x, y)
        for k, x, y in zip(a.__dict__, a.__dict__.values(), b.__dict__.values(), strict=True)
        if k != "time_s"
    )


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
@given(
    st.integers(0, 2**31 - 1),
    st.integers(0, 999_999_999),
    st.integers(0, 2**63),
    episodes,
    names,
    reals,
    names,
    st.booleans(),
)
def test_command_bytes_equal_rclpy(
    sec, nanosec, step, episode_id, vehicle_id, accel, controller, shield
):
    command = Command(sec, nanosec, step, episode_id, vehicle_id, accel, controller, shield)
    message = AccelCommand(
        step=step,
        episode_id=episode_id,
        vehicle_id=vehicle_id,
        accel=accel,
        controller=controller,
        shield_active=shield,
    )
    message.stamp.sec, message.stamp.nanosec = sec, nanosec
    data = encode_command(command)
    assert len(data) == len(serialize_message(message))
    back = deserialize_message(data, AccelCommand)
    assert (
        back.stamp.sec,
        back.stamp.nanosec,
        back.step,
        back.episode_id,
        back.vehicle_id,
        back.controller,
        back.shield_active,
    ) == (sec, nanosec, step, episode_id, vehicle_id, controller, shield)
    assert episode_of(data) == episode_id
    assert stamp_ns_of(data) == sec * 1_000_000_000 + nanosec
    assert same(back.accel, accel)
    decoded = decode_command(serialize_message(message))
    assert all(
        same(x, y)
        for x, y in zip(decoded.__dict__.values(), command.__dict__.values(), strict=True)
    )


@settings(max_examples=100, deadline=None)
@given(st.lists(states, max_size=6), st.data())
def test_snapshot_bytes_equal_rclpy(vehicles, data):
    n = len(vehicles)
    flags = st.lists(st.booleans(), min_size=n, max_size=n)
    floats = st.lists(reals, min_size=n, max_size=n)
    snapshot = Snapshot(
        sec=data.draw(st.integers(0, 2**31 - 1)),
        nanosec=data.draw(st.integers(0, 999_999_999)),
        step=data.draw(st.integers(0, 2**63)),
        episode_id=data.draw(episodes),
        dt=data.draw(reals),
        vehicles=vehicles,
        controllable=data.draw(flags),
        commanded_accel=data.draw(floats),
        applied_accel=data.draw(floats),
        controller=data.draw(st.lists(names, min_size=n, max_size=n)),
        fallback=data.draw(flags),
        clipped=data.draw(flags),
        shield_active=data.draw(flags),
        rejected_commands=data.draw(st.integers(0, 2**32 - 1)),
        late_commands=data.draw(st.integers(0, 2**32 - 1)),
        foreign_commands=data.draw(st.integers(0, 2**32 - 1)),
        collision_colliders=data.draw(st.lists(names, max_size=3)),
        collision_victims=data.draw(st.lists(names, max_size=3)),
    )
    message = TrafficSnapshot(step=snapshot.step, episode_id=snapshot.episode_id, dt=snapshot.dt)
    message.stamp.sec, message.stamp.nanosec = snapshot.sec, snapshot.nanosec
    message.vehicles = [state_to_msg(v, snapshot.episode_id) for v in vehicles]
    for name in (
        "controllable",
        "commanded_accel",
        "applied_accel",
        "controller",
        "fallback",
        "clipped",
        "shield_active",
        "collision_colliders",
        "collision_victims",
    ):
        setattr(message, name, getattr(snapshot, name))
    message.rejected_commands = snapshot.rejected_commands
    message.late_commands = snapshot.late_commands
    message.foreign_commands = snapshot.foreign_commands
    encoded = encode_snapshot(snapshot)
    back = deserialize_message(encoded, TrafficSnapshot)
    assert all(
        same_state(state_from_message(a), b) for a, b in zip(back.vehicles, vehicles, strict=True)
    )
    assert list(back.controller) == snapshot.controller and back.step == snapshot.step
    assert [bool(x) for x in back.fallback] == snapshot.fallback
    assert list(back.collision_victims) == snapshot.collision_victims
    assert back.late_commands == snapshot.late_commands
    assert back.foreign_commands == snapshot.foreign_commands
    assert back.episode_id == snapshot.episode_id == episode_of(encoded)
    assert all(v.episode_id == snapshot.episode_id for v in back.vehicles)
    assert all(map(same, back.applied_accel, snapshot.applied_accel))
    decoded = decode_snapshot(serialize_message(message))
    assert all(same_state(a, b) for a, b in zip(decoded.vehicles, vehicles, strict=True))
    assert len(decoded.vehicles) == n
    for name in (
        "sec",
        "nanosec",
        "step",
        "episode_id",
        "foreign_commands",
        "controllable",
        "controller",
        "fallback",
        "clipped",
        "shield_active",
        "rejected_commands",
        "late_commands",
        "collision_colliders",
        "collision_victims",
    ):
        assert getattr(decoded, name) == getattr(snapshot, name), name
    assert all(map(same, decoded.applied_accel, snapshot.applied_accel))
    assert all(map(same, decoded.commanded_accel, snapshot.commanded_accel))


def test_sim_time_and_the_codec_agree_on_stamps():
    for time_s in (0.0, 0.1, 12.3, 359.9, 1e6 + 0.7):
        stamp = sim_time(time_s)
        state = VehicleState("a", 1, time_s, 0, 0, 0, 5, 30)
        assert (
            decode_vehicle_state(encode_vehicle_state(state, 3)).time_s
            == stamp.sec + stamp.nanosec * 1e-9
        )
        clock = serialize_message(Clock(clock=stamp))
        assert stamp_ns_of(clock) == stamp.sec * 1_000_000_000 + stamp.nanosec


# ------------------------------------- the derived codec against the references, byte for byte
SCALARS = {
    "boolean": st.booleans(),
    "double": st.floats(allow_nan=False, width=64),
    "uint64": st.integers(0, 2**64 - 1),
    "uint32": st.integers(0, 2**32 - 1),
    "int32": st.integers(-(2**31), 2**31 - 1),
    "string": names,
}
NUMPY = {
    "boolean": np.bool_,
    "double": np.float64,
    "uint64": np.uint64,
    "uint32": np.uint32,
    "int32": np.int32,
}


def rclpy_type(name: str):
    package, kind = name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), kind)


def rclpy_messages(kind, **fixed):
    """Random rclpy messages of ``kind``, built from rclpy's own introspection of the type."""

    def strategy(ros_type: str):
        if ros_type.startswith("sequence<"):
            return st.lists(strategy(ros_type[9:-1]), max_size=4)
        return SCALARS[ros_type] if ros_type in SCALARS else rclpy_messages(rclpy_type(ros_type))

    fields = {
        name: fixed.get(name, strategy(ros_type))
        for name, ros_type in kind.get_fields_and_field_types().items()
    }
    return st.builds(lambda **values: kind(**values), **fields)


def to_rosbags(message, store):
    """The same message as a rosbags object (walking rclpy's introspection, not the .msg)."""
    kind = type(message)
    package = kind.__module__.split(".")[0]
    values = {}
    for name, ros_type in kind.get_fields_and_field_types().items():
        value = getattr(message, name)
        if ros_type.startswith("sequence<") and ros_type[9:-1] in NUMPY:
            value = np.array(list(value), dtype=NUMPY[ros_type[9:-1]])
        elif ros_type.startswith("sequence<") and ros_type[9:-1] != "string":
            value = [to_rosbags(item, store) for item in value]
        elif "/" in ros_type:
            value = to_rosbags(value, store)
        values[name] = value
    return store.types[f"{package}/msg/{kind.__name__}"](**values)


def assert_reference_bytes(data: bytes, message) -> None:
    """``data`` is what rosbags writes for ``message``, and what rclpy writes on every byte
    that is not zero padding (rclpy's padding and trailing bytes are uninitialised)."""
    store = typestore_with_cf_msgs()
    kind = type(message)
    assert data == store.serialize_cdr(to_rosbags(message, store), f"cf_msgs/msg/{kind.__name__}")
    reference = serialize_message(message)
    assert len(reference) - len(data) in (0, 4, 8)
    # rclpy may write up to 8 trailing bytes more: compare the bytes both have
    assert all(ours == theirs or ours == 0 for ours, theirs in zip(data, reference, strict=False))
    assert deserialize_message(data, kind) == message


# float stamps of VehicleState.time_s are exact to the nanosecond up to ~10^6 s
stamps = rclpy_messages(
    rclpy_type("builtin_interfaces/Time"),
    sec=st.integers(0, 10**6),
    nanosec=st.integers(0, 999_999_999),
)


@settings(max_examples=150, deadline=None)
@given(rclpy_messages(VehicleStateMsg, stamp=stamps))
def test_vehicle_state_reencodes_to_the_reference_bytes(message):
    data = serialize_message(message)
    state = decode_vehicle_state(data)
    assert_reference_bytes(encode_vehicle_state(state, episode_of(data)), message)
    assert_reference_bytes(
        encode_vehicle_state(state_from_message(message), message.episode_id), message
    )


@settings(max_examples=150, deadline=None)
@given(rclpy_messages(AccelCommand))
def test_command_reencodes_to_the_reference_bytes(message):
    assert_reference_bytes(encode_command(decode_command(serialize_message(message))), message)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 2**64 - 1).flatmap(
        lambda episode: rclpy_messages(
            TrafficSnapshot,
            episode_id=st.just(episode),
            vehicles=st.lists(
                rclpy_messages(VehicleStateMsg, stamp=stamps, episode_id=st.just(episode)),
                max_size=4,
            ),
        )
    )
)
def test_snapshot_reencodes_to_the_reference_bytes(message):
    """(The codec stamps each vehicle with its snapshot's episode, so the reference does.)"""
    assert_reference_bytes(encode_snapshot(decode_snapshot(serialize_message(message))), message)


def test_the_built_types_have_the_fields_of_the_source_definitions():
    """The overlay's rclpy types were generated from msgs_schema/msg as it is (else rebuild)."""
    for kind in (VehicleStateMsg, AccelCommand, TrafficSnapshot):
        names = [f.name for f in parse((SOURCE / f"{kind.__name__}.msg").read_text())]
        assert names == list(kind.get_fields_and_field_types()), kind.__name__
        codec = MessageCodec(
            f"cf_msgs/{kind.__name__}", parse((SOURCE / f"{kind.__name__}.msg").read_text())
        )
        assert codec.offsets["episode_id"] == cdr.EPISODE_OFFSET


EXTENDED_COMMAND = (
    (SOURCE / "AccelCommand.msg").read_text()
    + """
float64 jerk                      # added fields: the codec needs no other edit
int32[] lanes
string[] notes
builtin_interfaces/Time deadline  # flattened to deadline_sec, deadline_nanosec
VehicleState[] seen
float64[3] box                    # a fixed-size array (no length), after a sequence
uint8 level
"""
)


def test_a_field_added_to_a_msg_needs_no_other_edit():
    """A modified AccelCommand.msg: the derived codec and dataclass follow it, byte for byte
    against rosbags' serializer of the same modified text."""
    codec = MessageCodec("cf_msgs/AccelCommand", parse(EXTENDED_COMMAND))
    binding = generated_binding(codec, "Command", bindings=dict(cdr.BINDINGS))
    state = VehicleState("av_1", 3, 0.5, 10.0, 20.0, -1.0, 5.0, 28.0, True, "ℓ", 9.0, 19.0, 5.0)
    command = binding.type(
        sec=1,
        nanosec=300_000_000,
        step=3,
        episode_id=2**63 + 5,
        vehicle_id="av_1",
        accel=-2.5,
        controller="idm",
        shield_active=True,
        jerk=-0.125,
        lanes=[-1, 2**31 - 1],
        notes=["", "é"],
        deadline_sec=-7,
        deadline_nanosec=9,
        seen=[state],
        box=[1.0, -2.0, 3.5],
        level=255,
    )
    data = binding.encode(command)

    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(
        get_types_from_msg((SOURCE / "VehicleState.msg").read_text(), "cf_msgs/msg/VehicleState")
    )
    store.register(get_types_from_msg(EXTENDED_COMMAND, "cf_msgs/msg/AccelCommand"))
    Time = store.types["builtin_interfaces/msg/Time"]
    seen = store.types["cf_msgs/msg/VehicleState"](
        stamp=Time(sec=0, nanosec=500_000_000),
        step=3,
        episode_id=2**63 + 5,
        vehicle_id="av_1",
        position=10.0,
        speed=20.0,
        accel=-1.0,
        length=5.0,
        speed_limit=28.0,
        has_leader=True,
        leader_id="ℓ",
        leader_gap=9.0,
        leader_speed=19.0,
        leader_length=5.0,
        has_follower=False,
        follower_id="",
        follower_gap=0.0,
        follower_speed=0.0,
    )
    reference = store.types["cf_msgs/msg/AccelCommand"](
        stamp=Time(sec=1, nanosec=300_000_000),
        step=3,
        episode_id=2**63 + 5,
        vehicle_id="av_1",
        accel=-2.5,
        controller="idm",
        shield_active=True,
        model_failed=False,
        dropped_inputs=0,
        jerk=-0.125,  # rosbags' types take no .msg defaults
        lanes=np.array([-1, 2**31 - 1], dtype=np.int32),
        notes=["", "é"],
        deadline=Time(sec=-7, nanosec=9),
        seen=[seen],
        box=np.array([1.0, -2.0, 3.5]),
        level=255,
    )
    assert data == store.serialize_cdr(reference, "cf_msgs/msg/AccelCommand")
    assert binding.decode(data) == command
    assert episode_of(data) == 2**63 + 5 and stamp_ns_of(data) == 1_300_000_000


def test_a_changed_vehicle_state_msg_stops_the_codec():
    """VehicleState is hand-written (cf_core is ROS-free): building its codec from a
    changed .msg raises, naming the field — what a node would do when it starts."""
    changed = (SOURCE / "VehicleState.msg").read_text() + "float64 jerk\n"
    with pytest.raises(MessageMismatch, match="jerk"):
        cdr.vehicle_state_binding(MessageCodec("cf_msgs/VehicleState", parse(changed)))
