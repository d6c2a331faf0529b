"""The .msg parser and the start-up check of the hand-written VehicleState (no ROS needed)."""

import pytest

from cf_core.message_definitions import SOURCE, DefinitionError, Field, parse
from cf_core.vehicle_state import MessageMismatch, check_against

VEHICLE_STATE = (SOURCE / "VehicleState.msg").read_text()


def test_the_parser_reads_the_subset_the_messages_use():
    fields = parse(
        "# comment\nbuiltin_interfaces/Time stamp  # trailing\nint32 A_CONSTANT=3\n"
        "float64 x 1.5\nstring<=8 name\nVehicleState[] vehicles\nbool[<=3] flags\n"
        "uint8[4] bytes\n"
    )
    assert fields == (
        Field("stamp", "builtin_interfaces/Time"),
        Field("x", "float64"),
        Field("name", "string"),
        Field("vehicles", "cf_msgs/VehicleState", "[]"),
        Field("flags", "bool", "[]"),
        Field("bytes", "uint8", "[4]"),
    )
    assert fields[-1].length == 4 and fields[3].sequence and fields[3].python_type == "VehicleState"
    for line in ("wstring w", "float64", "float64[<=2 x", "float64 x\nfloat64 x"):
        with pytest.raises(DefinitionError):
            parse(line)


def test_the_source_definitions_parse():
    names = [f.name for f in parse(VEHICLE_STATE)]
    assert names[:4] == ["stamp", "step", "episode_id", "vehicle_id"]
    check_against(parse(VEHICLE_STATE))


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda text: text + "float64 jerk  # a new field\n", "jerk"),
        (lambda text: text.replace("float64 follower_speed", "# removed"), "follower_speed"),
        (lambda text: text.replace("float64 speed ", "string speed "), "speed"),
        (lambda text: text.replace("float64 leader_gap", "float64[] leader_gap"), "leader_gap"),
        (lambda text: text.replace("builtin_interfaces/Time stamp", "uint64 stamp"), "stamp"),
    ],
)
def test_a_changed_message_is_refused_by_name_in_one_line(edit, field):
    with pytest.raises(MessageMismatch) as refused:
        check_against(parse(edit(VEHICLE_STATE)))
    message = str(refused.value)
    assert field in message and "\n" not in message
