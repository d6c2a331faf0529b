"""Direct CDR encoding and decoding of the cf_msgs types on the per-step hot path.

rclpy turns every message into Python objects and converts them field by field (a
``getattr``/``setattr`` per field, a nested object per ``VehicleState``); with 100
controlled vehicles that cost more than the simulation step itself. The nodes publish and
subscribe these types as serialized bytes (``publish(bytes)``, ``raw=True`` subscriptions)
and use the functions here, which read and write the same bytes rclpy would (XCDR1,
little endian, as rmw_fastrtps writes them): ``tests/test_cdr.py`` checks them byte for
byte against ``rclpy.serialization`` on random messages. The field order follows
``msgs_schema/msg/*.msg``; a change there must be made here too (the test fails if not).

Every cf_msgs type starts with ``stamp``, ``step`` and ``episode_id``, so the sim time and
the episode of any serialized message can be read at fixed offsets without decoding it
(``stamp_ns_of``, ``episode_of``): the recorder stamps and filters what it bags that way.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field

from cf_core.vehicle_state import VehicleState

HEADER = b"\x00\x01\x00\x00"  # CDR, little endian
_U32, _I32, _U64, _F64 = struct.Struct("<I"), struct.Struct("<i"), struct.Struct("<Q"), \
    struct.Struct("<d")
_STAMP = struct.Struct("<iI")
STAMP_OFFSET = 4     # builtin_interfaces/Time right after the header (also rosgraph_msgs/Clock)
EPISODE_OFFSET = 20  # stamp (8 bytes), step (uint64 at 12), then episode_id (uint64 at 20)


def stamp_ns_of(data: bytes) -> int:
    """The leading builtin_interfaces/Time of a serialized cf_msgs message or Clock, in ns."""
    sec, nanosec = _STAMP.unpack_from(data, STAMP_OFFSET)
    return sec * 1_000_000_000 + nanosec


def episode_of(data: bytes) -> int:
    """The episode_id of a serialized VehicleState, AccelCommand or TrafficSnapshot."""
    return _U64.unpack_from(data, EPISODE_OFFSET)[0]


def time_parts(time_s: float) -> tuple[int, int]:
    """(sec, nanosec) of builtin_interfaces/Time for a time in seconds, to the nanosecond."""
    nanoseconds = round(time_s * 1e9)
    return nanoseconds // 1_000_000_000, nanoseconds % 1_000_000_000


class Encoder:
    """Appends CDR primitives with their alignment (relative to the end of the header)."""

    def __init__(self) -> None:
        self.buffer = bytearray(HEADER)

    def _align(self, size: int) -> None:
        padding = -(len(self.buffer) - 4) % size
        if padding:
            self.buffer += b"\x00" * padding

    def uint32(self, value: int) -> None:
        self._align(4)
        self.buffer += _U32.pack(value)

    def time(self, time_s: float) -> None:
        self.stamp(*time_parts(time_s))

    def stamp(self, sec: int, nanosec: int) -> None:
        self._align(4)
        self.buffer += _I32.pack(sec) + _U32.pack(nanosec)

    def uint64(self, value: int) -> None:
        self._align(8)
        self.buffer += _U64.pack(value)

    def float64(self, value: float) -> None:
        self._align(8)
        self.buffer += _F64.pack(value)

    def float64s(self, *values: float) -> None:
        self._align(8)
        self.buffer += struct.pack(f"<{len(values)}d", *values)

    def boolean(self, value: bool) -> None:
        self.buffer.append(1 if value else 0)

    def string(self, value: str) -> None:
        data = value.encode()
        self.uint32(len(data) + 1)
        self.buffer += data + b"\x00"

    def sequence(self, values: list, write) -> None:
        self.uint32(len(values))
        for value in values:
            write(value)

    def booleans(self, values: list[bool]) -> None:
        self.uint32(len(values))
        self.buffer += bytes(1 if v else 0 for v in values)

    def float64_sequence(self, values: list[float]) -> None:
        self.uint32(len(values))
        if values:
            self.float64s(*values)

    def vehicle_state(self, state: VehicleState, episode_id: int) -> None:
        self.time(state.time_s)
        self.uint64(state.step)
        self.uint64(episode_id)
        self.string(state.vehicle_id)
        self.float64s(state.position, state.speed, state.accel, state.length,
                      state.speed_limit)
        self.boolean(state.has_leader)
        self.string(state.leader_id)
        self.float64s(state.leader_gap, state.leader_speed, state.leader_length)
        self.boolean(state.has_follower)
        self.string(state.follower_id)
        self.float64s(state.follower_gap, state.follower_speed)

    def bytes(self) -> bytes:
        return bytes(self.buffer)


class Decoder:
    """Reads CDR primitives in order from serialized bytes."""

    def __init__(self, data: bytes) -> None:
        if data[:2] != HEADER[:2]:
            raise ValueError("not a little-endian CDR message")
        self.data = data
        self.offset = 4

    def _align(self, size: int) -> None:
        self.offset += -(self.offset - 4) % size

    def uint32(self) -> int:
        self._align(4)
        (value,) = _U32.unpack_from(self.data, self.offset)
        self.offset += 4
        return value

    def stamp(self) -> tuple[int, int]:
        self._align(4)
        sec, nanosec = struct.unpack_from("<iI", self.data, self.offset)
        self.offset += 8
        return sec, nanosec

    def uint64(self) -> int:
        self._align(8)
        (value,) = _U64.unpack_from(self.data, self.offset)
        self.offset += 8
        return value

    def float64s(self, count: int) -> tuple[float, ...]:
        self._align(8)
        values = struct.unpack_from(f"<{count}d", self.data, self.offset)
        self.offset += 8 * count
        return values

    def boolean(self) -> bool:
        value = self.data[self.offset] != 0
        self.offset += 1
        return value

    def string(self) -> str:
        size = self.uint32()
        value = self.data[self.offset:self.offset + size - 1].decode()
        self.offset += size
        return value

    def booleans(self) -> list[bool]:
        size = self.uint32()
        values = [b != 0 for b in self.data[self.offset:self.offset + size]]
        self.offset += size
        return values

    def float64_sequence(self) -> list[float]:
        size = self.uint32()
        return list(self.float64s(size)) if size else []

    def strings(self) -> list[str]:
        return [self.string() for _ in range(self.uint32())]

    def vehicle_state(self) -> VehicleState:
        sec, nanosec = self.stamp()
        step = self.uint64()
        self.uint64()  # episode_id: read with episode_of() where it matters
        vehicle_id = self.string()
        position, speed, accel, length, speed_limit = self.float64s(5)
        has_leader = self.boolean()
        leader_id = self.string()
        leader_gap, leader_speed, leader_length = self.float64s(3)
        has_follower = self.boolean()
        follower_id = self.string()
        follower_gap, follower_speed = self.float64s(2)
        return VehicleState(vehicle_id, step, sec + nanosec * 1e-9, position, speed, accel,
                            length, speed_limit, has_leader, leader_id, leader_gap,
                            leader_speed, leader_length, has_follower, follower_id,
                            follower_gap, follower_speed)


# ------------------------------------------------------------------ VehicleState
def encode_vehicle_state(state: VehicleState, episode_id: int) -> bytes:
    """cf_msgs/VehicleState of ``state`` (stamp = its simulation time) in ``episode_id``."""
    encoder = Encoder()
    encoder.vehicle_state(state, episode_id)
    return encoder.bytes()


def decode_vehicle_state(data: bytes) -> VehicleState:
    """The state of a serialized VehicleState (its episode: ``episode_of(data)``)."""
    return Decoder(data).vehicle_state()


# ------------------------------------------------------------------ AccelCommand
@dataclass(frozen=True)
class Command:
    """The fields of cf_msgs/AccelCommand."""

    sec: int
    nanosec: int
    step: int
    episode_id: int
    vehicle_id: str
    accel: float
    controller: str
    shield_active: bool


def encode_command(command: Command) -> bytes:
    encoder = Encoder()
    encoder.stamp(command.sec, command.nanosec)
    encoder.uint64(command.step)
    encoder.uint64(command.episode_id)
    encoder.string(command.vehicle_id)
    encoder.float64(command.accel)
    encoder.string(command.controller)
    encoder.boolean(command.shield_active)
    return encoder.bytes()


def decode_command(data: bytes) -> Command:
    decoder = Decoder(data)
    sec, nanosec = decoder.stamp()
    step = decoder.uint64()
    episode_id = decoder.uint64()
    vehicle_id = decoder.string()
    (accel,) = decoder.float64s(1)
    return Command(sec, nanosec, step, episode_id, vehicle_id, accel, decoder.string(),
                   decoder.boolean())


# ---------------------------------------------------------------- TrafficSnapshot
@dataclass
class Snapshot:
    """The fields of cf_msgs/TrafficSnapshot, vehicles as VehicleState dataclasses."""

    sec: int
    nanosec: int
    step: int
    episode_id: int
    dt: float
    vehicles: list[VehicleState] = field(default_factory=list)
    controllable: list[bool] = field(default_factory=list)
    commanded_accel: list[float] = field(default_factory=list)
    applied_accel: list[float] = field(default_factory=list)
    controller: list[str] = field(default_factory=list)
    fallback: list[bool] = field(default_factory=list)
    clipped: list[bool] = field(default_factory=list)
    shield_active: list[bool] = field(default_factory=list)
    rejected_commands: int = 0
    late_commands: int = 0
    foreign_commands: int = 0
    collision_colliders: list[str] = field(default_factory=list)
    collision_victims: list[str] = field(default_factory=list)


def encode_snapshot(snapshot: Snapshot) -> bytes:
    encoder = Encoder()
    encoder.stamp(snapshot.sec, snapshot.nanosec)
    encoder.uint64(snapshot.step)
    encoder.uint64(snapshot.episode_id)
    encoder.float64(snapshot.dt)
    encoder.sequence(snapshot.vehicles,
                     lambda state: encoder.vehicle_state(state, snapshot.episode_id))
    encoder.booleans(snapshot.controllable)
    encoder.float64_sequence(snapshot.commanded_accel)
    encoder.float64_sequence(snapshot.applied_accel)
    encoder.sequence(snapshot.controller, encoder.string)
    encoder.booleans(snapshot.fallback)
    encoder.booleans(snapshot.clipped)
    encoder.booleans(snapshot.shield_active)
    encoder.uint32(snapshot.rejected_commands)
    encoder.uint32(snapshot.late_commands)
    encoder.uint32(snapshot.foreign_commands)
    encoder.sequence(snapshot.collision_colliders, encoder.string)
    encoder.sequence(snapshot.collision_victims, encoder.string)
    return encoder.bytes()


def decode_snapshot(data: bytes) -> Snapshot:
    decoder = Decoder(data)
    sec, nanosec = decoder.stamp()
    step = decoder.uint64()
    episode_id = decoder.uint64()
    (dt,) = decoder.float64s(1)
    vehicles = [decoder.vehicle_state() for _ in range(decoder.uint32())]
    return Snapshot(sec, nanosec, step, episode_id, dt, vehicles, decoder.booleans(),
                    decoder.float64_sequence(), decoder.float64_sequence(), decoder.strings(),
                    decoder.booleans(), decoder.booleans(), decoder.booleans(),
                    decoder.uint32(), decoder.uint32(), decoder.uint32(), decoder.strings(),
                    decoder.strings())
