"""Direct CDR encoding and decoding of the cf_msgs types, derived from their .msg files.

rclpy turns every message into Python objects and converts them field by field (a
``getattr``/``setattr`` per field, a nested object per ``VehicleState``); with 100
controlled vehicles that cost more than the simulation step itself. The nodes publish and
subscribe these types as serialized bytes (``publish(bytes)``, ``raw=True`` subscriptions)
and use the functions here, which read and write the same bytes rclpy does (XCDR1, little
endian, as rmw_fastrtps writes them; ``tests/test_cdr.py`` compares them byte for byte).

Nothing here lists a message's fields: at import, each type's .msg file (the installed
cf_msgs' ``share/cf_msgs/msg``, which the rclpy types were generated from, else
``msgs_schema/msg``) is parsed (``cf_core.message_definitions``) and compiled into a
``MessageCodec``: runs of fixed-size fields become precompiled ``struct.Struct`` layouts
(one per start offset modulo 8, padding included), each run ending in the length of the
string or sequence that follows it. ``Command`` and ``Snapshot`` are dataclasses generated
from the same lists; the ROS-free ``cf_core.vehicle_state.VehicleState`` is checked field by
field against VehicleState.msg here (``check_against``), so a node refuses to start on a
mismatch. Adding a field to a .msg thus changes every reader and writer, or stops them.

Hostile input: every decoder here raises ``DecodeError`` (a ValueError) and nothing else on
bytes that are not a message of its type: a wrong header, a truncated message, a string or
sequence length that runs past the end (checked before anything is allocated: a length
field of 2^32 - 1 in a 100-byte message is refused at once), a string without its NUL or
not UTF-8, more than ``MAX_TRAILING`` bytes after the message. A node's callback catches
exactly that, counts the message and drops it (``cf_common.input_checks``).

Every cf_msgs type starts with ``stamp``, ``step`` and ``episode_id`` (checked at import),
so the sim time and the episode of any serialized message can be read at fixed offsets
without decoding it (``stamp_ns_of``, ``episode_of``): the recorder stamps and filters what
it bags that way.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import field as dataclass_field, fields, make_dataclass
from operator import attrgetter, itemgetter
from typing import TYPE_CHECKING, Any

from cf_core import message_definitions
from cf_core.message_definitions import PRIMITIVES, Field
from cf_core.vehicle_state import VehicleState, check_against

HEADER = b"\x00\x01\x00\x00"  # CDR, little endian
_U32 = struct.Struct("<I")
_STAMP, _EPISODE = struct.Struct("<iI"), struct.Struct("<Q")
LEADING = (
    Field("stamp", "builtin_interfaces/Time"),
    Field("step", "uint64"),
    Field("episode_id", "uint64"),
)
# rmw_fastrtps may append up to 8 bytes of padding after a message's last field (rclpy's
# serialize_message appends 0, 4 or 8); more than this after the last field is malformed
MAX_TRAILING = 8
Writer = Callable[[bytearray, Sequence], None]
Reader = Callable[[bytes, int, list], int]


class DecodeError(ValueError):
    """Bytes that are not a serialized message of the expected type (see module doc)."""


def stamp_ns_of(data: bytes) -> int:
    """The leading builtin_interfaces/Time of a serialized cf_msgs message or Clock, in ns."""
    if len(data) < STAMP_OFFSET + _STAMP.size:
        raise DecodeError(f"{len(data)} bytes: too short for a stamp")
    return nanoseconds(*_STAMP.unpack_from(data, STAMP_OFFSET))


def episode_of(data: bytes) -> int:
    """The episode_id of a serialized VehicleState, AccelCommand or TrafficSnapshot."""
    if len(data) < EPISODE_OFFSET + _EPISODE.size:
        raise DecodeError(f"{len(data)} bytes: too short for an episode_id")
    return _EPISODE.unpack_from(data, EPISODE_OFFSET)[0]


def nanoseconds(sec: int, nanosec: int) -> int:
    """A builtin_interfaces/Time's (sec, nanosec) as one count of nanoseconds (the inverse
    of ``time_parts``): what bags and Foxglove log times take."""
    return sec * 1_000_000_000 + nanosec


def time_parts(time_s: float) -> tuple[int, int]:
    """(sec, nanosec) of builtin_interfaces/Time for a time in seconds, to the nanosecond."""
    nanoseconds = round(time_s * 1e9)
    return nanoseconds // 1_000_000_000, nanoseconds % 1_000_000_000


def load_definition(type_name: str) -> tuple[Field, ...]:
    """The fields of ``package/Name``: the installed definition first (see module doc)."""
    return message_definitions.load(type_name, installed_first=True)


# ------------------------------------------------------------------ the derived codec
class _Run:
    """Consecutive fixed-size fields as one struct per start offset modulo 8 (from the
    end of the header), alignment padding included."""

    def __init__(self, formats: str) -> None:
        self.formats = formats
        self.layouts = []
        for phase in range(8):
            layout, position = "<", phase
            for code in formats:
                size = struct.calcsize(code)
                padding = -position % size
                layout += "x" * padding + code
                position += padding + size
            self.layouts.append(struct.Struct(layout))


def _aligned(buffer: bytearray, size: int) -> None:
    padding = -(len(buffer) - 4) % size
    if padding:
        buffer += b"\x00" * padding


def _write_strings(buffer: bytearray, values: Sequence[str]) -> None:
    for value in values:
        data = value.encode()
        _aligned(buffer, 4)
        buffer += _U32.pack(len(data) + 1)
        buffer += data + b"\x00"


def _string_at(data: bytes, offset: int, size: int) -> str:
    """The CDR string of ``size`` bytes (its NUL included) at ``offset``."""
    end = offset + size
    if size < 1 or end > len(data) or data[end - 1] != 0:
        raise DecodeError(
            f"string of {size} bytes at {offset} in {len(data)} bytes: "
            "runs past the end or lacks its NUL"
        )
    return data[offset : end - 1].decode()


def _check_count(data: bytes, offset: int, count: int, least: int, what: str) -> None:
    """Refuse a sequence length that cannot fit before the end (before allocating it)."""
    if count * least > len(data) - offset:
        raise DecodeError(
            f"{what}: {count} elements of at least {least} bytes at {offset} in {len(data)} bytes"
        )


def _read_strings(data: bytes, offset: int, count: int) -> tuple[list[str], int]:
    _check_count(data, offset, count, 5, "string sequence")
    values = []
    for _ in range(count):
        offset += -(offset - 4) % 4
        (size,) = _U32.unpack_from(data, offset)
        offset += 4
        values.append(_string_at(data, offset, size))
        offset += size
    return values, offset


class MessageCodec:
    """Serialized bytes <-> the flat values of one message type, in .msg order.

    Nested messages that are not in a sequence or array are flattened into their fields
    (``stamp`` becomes ``sec``, ``nanosec``; a name taken already is prefixed with the
    field's, ``other_sec``); a string, a sequence or an array is one value (a list; a
    nested message in one is a list of its own codec's flat values).
    """

    def __init__(
        self,
        type_name: str,
        definition: Sequence[Field],
        load: Callable[[str], Sequence[Field]] = load_definition,
    ) -> None:
        self.type_name, self.fields = type_name, tuple(definition)
        self.leaves: list[Field] = []  # one per flat value, named by its flat name
        self._flatten(self.fields, load, {f.name for f in self.fields}, "")
        self.names = tuple(leaf.name for leaf in self.leaves)
        self.nested = {
            leaf.name: MessageCodec(leaf.type, load(leaf.type), load)
            for leaf in self.leaves
            if leaf.type != "string" and not leaf.primitive
        }
        self._writers: list[Writer] = []
        self._readers: list[Reader] = []
        formats, first = "", 0
        for index, leaf in enumerate(self.leaves):
            if leaf.primitive and leaf.array is None:
                formats += PRIMITIVES[leaf.type][0]
                continue
            self._compile(formats, first, index, leaf)
            formats, first = "", index + 1
        if formats:
            self._compile(formats, first, len(self.leaves), None)
        self.min_size = sum(self._least(leaf) for leaf in self.leaves)  # no padding counted
        self.offsets = {}  # the fixed offsets of the leading fixed-size fields
        position = 4
        for leaf in self.leaves:
            if not leaf.primitive or leaf.array is not None:
                break
            size = struct.calcsize(PRIMITIVES[leaf.type][0])
            position += -(position - 4) % size
            self.offsets[leaf.name] = position
            position += size

    def _flatten(self, definition: Sequence[Field], load, taken: set[str], prefix: str) -> None:
        for f in definition:
            name = f.name if not prefix or f.name not in taken else f"{prefix}_{f.name}"
            taken.add(name)
            if f.array is None and f.type != "string" and not f.primitive:
                self._flatten(load(f.type), load, taken, name)
            else:
                self.leaves.append(Field(name, f.type, f.array, f.default))

    def _least(self, leaf: Field) -> int:
        """The fewest bytes ``leaf`` takes (alignment padding aside)."""
        if leaf.type == "string":
            each = 5  # length and NUL
        elif leaf.primitive:
            each = struct.calcsize(PRIMITIVES[leaf.type][0])
        else:
            each = self.nested[leaf.name].min_size
        if leaf.array is None:
            return each
        return 4 if leaf.sequence or leaf.length is None else each * leaf.length

    def encode(self, values: Sequence) -> bytes:
        buffer = bytearray(HEADER)
        self.write(buffer, values)
        return bytes(buffer)

    def decode(self, data: bytes) -> list:
        """The flat values of ``data``; DecodeError if it is not a message of this type."""
        if len(data) < 4 or data[:2] != HEADER[:2]:
            raise DecodeError(f"not a little-endian CDR message ({self.type_name})")
        try:
            values, end = self.read(data, 4)
        except (struct.error, UnicodeDecodeError) as error:
            raise DecodeError(f"malformed {self.type_name}: {error}") from None
        if len(data) - end > MAX_TRAILING:
            raise DecodeError(
                f"malformed {self.type_name}: {len(data) - end} bytes after its last field"
            )
        return values

    def write(self, buffer: bytearray, values: Sequence) -> None:
        for writer in self._writers:
            writer(buffer, values)

    def read(self, data: bytes, offset: int) -> tuple[list, int]:
        values: list = []
        for reader in self._readers:
            offset = reader(data, offset, values)
        return values, offset

    def _compile(self, formats: str, first: int, index: int, leaf: Field | None) -> None:
        """A writer and a reader for the fixed-size run ``leaves[first:index]`` and the
        variable-size ``leaf`` after it (its length, when it has one, ends the run)."""
        counted = leaf is not None and (leaf.type == "string" or leaf.sequence)
        run = _Run(formats + ("I" if counted else ""))
        layouts, span = run.layouts, slice(first, index)
        if leaf is None:

            def write(buffer, values):
                buffer += layouts[(len(buffer) - 4) & 7].pack(*values[span])

            def read(data, offset, out):
                layout = layouts[(offset - 4) & 7]
                out += layout.unpack_from(data, offset)
                return offset + layout.size
        elif leaf.type == "string" and leaf.array is None:

            def write(buffer, values):
                text = values[index].encode()
                buffer += layouts[(len(buffer) - 4) & 7].pack(*values[span], len(text) + 1)
                buffer += text + b"\x00"

            def read(data, offset, out):
                layout = layouts[(offset - 4) & 7]
                out += layout.unpack_from(data, offset)
                offset += layout.size
                size = out.pop()
                out.append(_string_at(data, offset, size))
                return offset + size
        else:
            write_items, read_items = self._items(leaf)
            length = leaf.length

            def write(buffer, values):
                items = values[index]
                if length is not None and len(items) != length:
                    raise ValueError(
                        f"{self.type_name}.{leaf.name} holds {length} elements, not {len(items)}"
                    )
                head = (*values[span], len(items)) if counted else values[span]
                if run.formats:
                    buffer += layouts[(len(buffer) - 4) & 7].pack(*head)
                if len(items):
                    write_items(buffer, items)

            def read(data, offset, out):
                if run.formats:
                    layout = layouts[(offset - 4) & 7]
                    out += layout.unpack_from(data, offset)
                    offset += layout.size
                count = out.pop() if counted else length
                items, offset = read_items(data, offset, count) if count else ([], offset)
                out.append(items)
                return offset

        self._writers.append(write)
        self._readers.append(read)

    def _items(self, leaf: Field):
        """Writer and reader of the elements of a sequence or array ``leaf``."""
        if leaf.type == "string":
            return _write_strings, _read_strings
        if leaf.primitive:
            code = PRIMITIVES[leaf.type][0]
            size = struct.calcsize(code)

            def write_items(buffer, items):
                _aligned(buffer, size)
                buffer += struct.pack(f"<{len(items)}{code}", *items)

            def read_items(data, offset, count):
                offset += -(offset - 4) % size
                _check_count(data, offset, count, size, f"{self.type_name}.{leaf.name}")
                items = list(struct.unpack_from(f"<{count}{code}", data, offset))
                return items, offset + count * size

            return write_items, read_items
        element = self.nested[leaf.name]

        def write_messages(buffer, items):
            for item in items:
                element.write(buffer, item)

        def read_messages(data, offset, count):
            _check_count(
                data, offset, count, max(1, element.min_size), f"{self.type_name}.{leaf.name}"
            )
            items = []
            for _ in range(count):
                item, offset = element.read(data, offset)
                items.append(item)
            return items, offset

        return write_messages, read_messages


# ------------------------------------------------ Python types of the flat values
def _getter(get, keys: Sequence) -> Callable:
    """``attrgetter``/``itemgetter`` of ``keys`` that always returns a tuple."""
    many = get(*keys)
    return many if len(keys) > 1 else lambda source: (many(source),)


class Binding:
    """A Python type of a message and its conversion to and from the codec's flat values.

    ``values(obj, episode_id)`` takes the episode of the enclosing message, if any (a
    VehicleState in a TrafficSnapshot is stamped with the snapshot's episode)."""

    def __init__(
        self,
        codec: MessageCodec,
        python_type: type,
        values: Callable[[Any, int], Sequence[Any]],
        make: Callable[[list[Any]], Any],
    ):
        self.codec, self.type, self.values, self.make = codec, python_type, values, make

    def encode(self, obj, episode_id: int = 0) -> bytes:
        return self.codec.encode(self.values(obj, episode_id))

    def decode(self, data: bytes):
        return self.make(self.codec.decode(data))


def _default(leaf: Field):
    if leaf.array is not None:
        return dataclass_field(default_factory=list)
    if leaf.default is not None:
        return leaf.default
    return {"bool": False, "int": 0, "float": 0.0, "str": ""}[leaf.python_type]


def generated_binding(
    codec: MessageCodec, name: str, frozen: bool = False, bindings: dict[str, Binding] | None = None
) -> Binding:
    """A dataclass ``name`` with the codec's flat fields, and its Binding.

    The fields before the first sequence or array, or the first with a default in the .msg,
    are required; the rest default to their .msg default, else zero, "" or []; a nested
    message in a sequence is of its own Binding's type (from ``bindings`` by type name, else
    generated the same way, named after the type)."""
    bindings = {} if bindings is None else bindings
    nested = {}
    for index, leaf in enumerate(codec.leaves):
        if leaf.name in codec.nested:
            if leaf.type not in bindings:
                bindings[leaf.type] = generated_binding(
                    codec.nested[leaf.name], leaf.type.rsplit("/", 1)[-1], bindings=bindings
                )
            nested[index] = bindings[leaf.type]
    optional = next(
        (
            i
            for i, leaf in enumerate(codec.leaves)
            if leaf.array is not None or leaf.default is not None
        ),
        len(codec.leaves),
    )
    specification = []
    for index, leaf in enumerate(codec.leaves):
        kind = nested[index].type.__name__ if index in nested else leaf.python_type
        kind = f"list[{kind}]" if leaf.array is not None else kind
        specification.append(
            (leaf.name, kind) if index < optional else (leaf.name, kind, _default(leaf))
        )
    python_type = make_dataclass(name, specification, frozen=frozen)
    python_type.__module__ = __name__
    python_type.__doc__ = f"The fields of {codec.type_name} (generated from its .msg)."
    get = _getter(attrgetter, codec.names)
    own_episode = codec.names.index("episode_id") if "episode_id" in codec.names else None

    def values(obj, episode_id: int = 0) -> Sequence:
        flat = get(obj)
        if not nested:
            return flat
        flat = list(flat)
        episode_id = episode_id if own_episode is None else flat[own_episode]
        for i, inner in nested.items():
            flat[i] = [inner.values(item, episode_id) for item in flat[i]]
        return flat

    def make(flat: list):
        for i, inner in nested.items():
            flat[i] = [inner.make(item) for item in flat[i]]
        return python_type(*flat)

    return Binding(codec, python_type, values, make)


def vehicle_state_binding(codec: MessageCodec) -> Binding:
    """cf_core's VehicleState (checked against the definition first): ``time_s`` is the
    stamp, ``episode_id`` is given to ``values`` and dropped by ``make``."""
    check_against(codec.fields, codec.type_name)
    names = codec.names
    if names[:4] != ("sec", "nanosec", "step", "episode_id"):
        raise ValueError(f"{codec.type_name} must start with {LEADING}")
    shared = _getter(attrgetter, names[4:])
    order = _getter(
        itemgetter,
        [len(names) if f.name == "time_s" else names.index(f.name) for f in fields(VehicleState)],
    )

    def values(state: VehicleState, episode_id: int) -> tuple:
        return (*time_parts(state.time_s), state.step, episode_id, *shared(state))

    def make(flat: list) -> VehicleState:
        flat.append(flat[0] + flat[1] * 1e-9)
        return VehicleState(*order(flat))

    return Binding(codec, VehicleState, values, make)


def _codec(type_name: str) -> MessageCodec:
    codec = MessageCodec(type_name, load_definition(type_name))
    if codec.fields[:3] != LEADING:
        raise ValueError(f"{type_name} must start with {', '.join(map(str, LEADING))}")
    return codec


_STATE = vehicle_state_binding(_codec("cf_msgs/VehicleState"))
BINDINGS = {"cf_msgs/VehicleState": _STATE}  # the Python type of each message type, by name
_COMMAND = generated_binding(
    _codec("cf_msgs/AccelCommand"), "Command", frozen=True, bindings=BINDINGS
)
_SNAPSHOT = generated_binding(_codec("cf_msgs/TrafficSnapshot"), "Snapshot", bindings=BINDINGS)
if TYPE_CHECKING:  # dataclasses made from the .msg files at import: no static type for them
    Command = Any
    Snapshot = Any
else:
    Command, Snapshot = _COMMAND.type, _SNAPSHOT.type
BINDINGS.update({"cf_msgs/AccelCommand": _COMMAND, "cf_msgs/TrafficSnapshot": _SNAPSHOT})
# the same leading fields, so the same offsets in all three (stamp at 4, episode_id at 20)
STAMP_OFFSET = _STATE.codec.offsets["sec"]  # also rosgraph_msgs/Clock's
EPISODE_OFFSET = _STATE.codec.offsets["episode_id"]


_UINT64 = MessageCodec("std_msgs/UInt64", (Field("data", "uint64"),))


def decode_uint64(data: bytes) -> int:
    """The value of a serialized std_msgs/UInt64 (the bridge's departure notices)."""
    return _UINT64.decode(data)[0]


def encode_uint64(value: int) -> bytes:
    return _UINT64.encode((value,))


def encode_vehicle_state(state: VehicleState, episode_id: int) -> bytes:
    """cf_msgs/VehicleState of ``state`` (stamp = its simulation time) in ``episode_id``."""
    return _STATE.encode(state, episode_id)


def decode_vehicle_state(data: bytes) -> VehicleState:
    """The state of a serialized VehicleState (its episode: ``episode_of(data)``)."""
    return _STATE.decode(data)


def encode_command(command: Command) -> bytes:
    return _COMMAND.encode(command)


def decode_command(data: bytes) -> Command:
    return _COMMAND.decode(data)


def encode_snapshot(snapshot: Snapshot) -> bytes:
    """cf_msgs/TrafficSnapshot; its vehicles are stamped with the snapshot's episode."""
    return _SNAPSHOT.encode(snapshot)


def decode_snapshot(data: bytes) -> Snapshot:
    return _SNAPSHOT.decode(data)
