"""Hostile input: no node dies of what arrives on its topics, nothing garbage is applied,
and every dropped message is counted where the summary can say so.

Parts: the codec refuses every malformed input with ``cdr.DecodeError`` only (Hypothesis);
the plausibility checks and the drop counter by hand; the bridge's rules for a failed
model's command; a controller node in-process whose model raises at given steps; the whole
graph with a broken learned policy (a real checkpoint whose metadata makes inference raise);
and a property test firing garbage, truncated, oversized, NaN, infinite, out-of-range and
misaddressed messages at every subscribed topic of a running graph.
"""

import json
import math
import shutil
import struct
import time

import pytest
from hypothesis import HealthCheck, Phase, given, settings, strategies as st

rclpy = pytest.importorskip("rclpy")

from cf_common import cdr  # noqa: E402
from cf_common.cdr import (  # noqa: E402
    Command,
    DecodeError,
    Snapshot,
    decode_command,
    decode_snapshot,
    decode_uint64,
    decode_vehicle_state,
    encode_command,
    encode_snapshot,
    encode_uint64,
    encode_vehicle_state,
    episode_of,
    stamp_ns_of,
)
from cf_common.input_checks import (  # noqa: E402
    MALFORMED,
    NON_FINITE,
    OUT_OF_RANGE,
    WRONG_VEHICLE,
    DroppedInputs,
    snapshot_problem,
    state_problem,
)
from cf_core.vehicle_state import VehicleState  # noqa: E402
from hypothesis_profiles import graph_examples  # noqa: E402
from test_faults import DdsPeer  # noqa: E402

EPISODE = 777


def good_state(vehicle_id="av_0", step=3, **changes):
    values = dict(
        vehicle_id=vehicle_id,
        step=step,
        time_s=step * 0.1,
        position=120.0,
        speed=20.0,
        accel=0.1,
        length=5.0,
        speed_limit=28.0,
        has_leader=True,
        leader_id="leader",
        leader_gap=25.0,
        leader_speed=19.0,
        leader_length=5.0,
        has_follower=True,
        follower_id="av_1",
        follower_gap=30.0,
        follower_speed=20.5,
    )
    values.update(changes)
    return VehicleState(**values)


def good_command(vehicle_id="av_0", step=3, accel=0.5, episode_id=EPISODE):
    return Command(0, 0, step, episode_id, vehicle_id, accel, "idm", False)


def good_snapshot(step=3, states=None):
    states = states if states is not None else [good_state(), good_state("av_1")]
    n = len(states)
    return Snapshot(
        0,
        0,
        step,
        EPISODE,
        0.1,
        vehicles=states,
        controllable=[True] * n,
        commanded_accel=[math.nan] * n,
        applied_accel=[0.1] * n,
        controller=["idm"] * n,
        fallback=[False] * n,
        clipped=[False] * n,
        shield_active=[False] * n,
        collision_colliders=["av_0"],
        collision_victims=["leader"],
    )


ENCODED = {
    "VehicleState": (encode_vehicle_state(good_state(), EPISODE), decode_vehicle_state),
    "AccelCommand": (encode_command(good_command()), decode_command),
    "TrafficSnapshot": (encode_snapshot(good_snapshot()), decode_snapshot),
    "UInt64": (encode_uint64(12), decode_uint64),
}
DECODERS = [decode for _, decode in ENCODED.values()]


# ------------------------------------------------------------------------- the codec
@pytest.mark.parametrize("name", ENCODED)
def test_every_truncation_and_too_long_a_tail_is_a_decode_error(name):
    data, decode = ENCODED[name]
    decode(data)
    for end in range(len(data)):
        with pytest.raises(DecodeError):
            decode(data[:end])
    decode(data + b"\x00" * cdr.MAX_TRAILING)  # what rmw may pad with is accepted
    with pytest.raises(DecodeError):
        decode(data + b"\x00" * (cdr.MAX_TRAILING + 1))


@pytest.mark.parametrize("name", ["VehicleState", "TrafficSnapshot"])
def test_a_huge_length_field_is_refused_without_allocating_it(name):
    """Every 4-byte word set to 2^32 - 1 in turn: a length among them must be refused at
    once (no list of 4 billion items, no read past the end)."""
    data, decode = ENCODED[name]
    started = time.process_time()
    for offset in range(4, len(data) - 3, 4):
        mutated = data[:offset] + struct.pack("<I", 0xFFFFFFFF) + data[offset + 4 :]
        try:
            decode(mutated)
        except DecodeError:
            pass
    assert time.process_time() - started < 5.0


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(list(ENCODED)), st.data())
def test_random_corruption_decodes_or_raises_decode_error_only(name, data):
    encoded, decode = ENCODED[name]
    raw = bytearray(encoded)
    for _ in range(data.draw(st.integers(1, 8))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(raw) + 16))
    mutated = bytes(raw[:cut]) + data.draw(st.binary(max_size=16))
    try:
        decode(mutated)
    except DecodeError:
        pass


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400), st.sampled_from(DECODERS))
def test_random_bytes_decode_or_raise_decode_error_only(data, decode):
    try:
        decode(data)
    except DecodeError:
        pass
    for peek in (episode_of, stamp_ns_of):
        try:
            peek(data)
        except DecodeError:
            assert len(data) < 28


def test_strings_need_their_nul_and_valid_utf8():
    data = bytearray(ENCODED["AccelCommand"][0])
    at = data.index(b"av_0\x00")
    broken = bytes(data[: at + 4]) + b"X" + bytes(data[at + 5 :])  # NUL overwritten
    with pytest.raises(DecodeError):
        decode_command(broken)
    not_utf8 = bytes(data[:at]) + b"\xff\xfe_0" + bytes(data[at + 4 :])
    with pytest.raises(DecodeError):
        decode_command(not_utf8)


def test_the_new_fields_default_from_the_msg_files():
    command = good_command()
    assert command.model_failed is False and command.dropped_inputs == 0
    back = decode_command(
        encode_command(Command(0, 0, 1, 2, "av_0", math.nan, "idm", False, True, 7))
    )
    assert back.model_failed is True and back.dropped_inputs == 7 and math.isnan(back.accel)
    snapshot = decode_snapshot(encode_snapshot(good_snapshot()))
    assert (
        snapshot.malformed_commands,
        snapshot.model_errors,
        snapshot.controller_dropped_inputs,
    ) == (0, 0, 0)


# ------------------------------------------------------------ checks and counts (no ROS)
@pytest.mark.parametrize(
    "changes, kind",
    [
        ({"speed": math.nan}, NON_FINITE),
        ({"leader_gap": math.inf}, NON_FINITE),
        ({"follower_speed": -math.inf}, NON_FINITE),
        ({"speed": 1e30}, OUT_OF_RANGE),
        ({"speed": -1.0}, OUT_OF_RANGE),
        ({"accel": -5e3}, OUT_OF_RANGE),
        ({"length": 0.0}, OUT_OF_RANGE),
        ({"leader_gap": -1e6}, OUT_OF_RANGE),
        ({"position": 1e12}, OUT_OF_RANGE),
        ({"speed_limit": 1e9}, OUT_OF_RANGE),
        ({"vehicle_id": "av_9"}, WRONG_VEHICLE),
    ],
)
def test_state_problems(changes, kind):
    assert state_problem(good_state(), "av_0") is None
    assert state_problem(good_state(**changes), "av_0").kind == kind


def test_a_collision_like_state_is_still_usable():
    """Negative gaps and hard decelerations happen in collisions: not refused."""
    assert state_problem(good_state(leader_gap=-4.0, accel=-300.0, speed=0.0), "av_0") is None


def test_snapshot_problems():
    assert snapshot_problem(good_snapshot(), 0.1, 100, 2) is None
    short = good_snapshot()
    short.applied_accel = [0.1]
    assert snapshot_problem(short, 0.1, 100, 2).kind == MALFORMED
    assert snapshot_problem(good_snapshot(step=2), 0.1, 100, 2).kind == OUT_OF_RANGE
    assert snapshot_problem(good_snapshot(step=100), 0.1, 100, 2).kind == OUT_OF_RANGE
    other_dt = good_snapshot()
    other_dt.dt = 0.2
    assert snapshot_problem(other_dt, 0.1, 100, 2).kind == OUT_OF_RANGE
    nan_dt = good_snapshot()
    nan_dt.dt = math.nan
    assert snapshot_problem(nan_dt, 0.1, 100, 2).kind == NON_FINITE
    bad_state = good_snapshot(states=[good_state(speed=1e30), good_state("av_1")])
    assert snapshot_problem(bad_state, 0.1, 100, 2).kind == OUT_OF_RANGE


def test_dropped_inputs_counts_every_message_and_logs_per_topic_and_kind_throttled():
    class Log:
        lines = []

        def warning(self, text):
            self.lines.append(text)

    now = [0.0]
    dropped = DroppedInputs(Log(), every_s=5.0, clock=lambda: now[0])
    for second in range(10):
        now[0] = float(second)
        dropped.drop("/a", MALFORMED, "x")
        dropped.drop("/a", NON_FINITE, "y")
        dropped.drop("/b", MALFORMED, "z")
    assert dropped.counts[MALFORMED] == 20 and dropped.counts[NON_FINITE] == 10
    assert dropped.total == 30 and dropped.take() == 30 and dropped.take() == 0
    assert len(Log.lines) == 6  # at 0 s and 5 s, for each of the three topic/kind pairs
    assert "dropped 6 malformed message(s) on /a" in Log.lines[3]


def test_a_command_whose_model_failed_is_not_applied_and_is_counted():
    from cf_bridge.lockstep import CommandInbox, Verdict, step_commands

    inbox = CommandInbox(EPISODE)
    failed = Command(0, 0, 4, EPISODE, "av_0", math.nan, "bcm_dlrl", False, True, 2)
    assert inbox.offer("av_0", failed, 4) is Verdict.ACCEPTED
    inbox.offer("av_1", Command(0, 0, 4, EPISODE, "av_1", 0.3, "idm", False, False, 1), 4)
    inbox.offer("av_1", Command(0, 0, 3, EPISODE, "av_1", 0.3, "idm", False, False, 4), 4)
    inbox.note_malformed()
    given_ = step_commands(inbox.source(4))
    assert given_.commands == {"av_1": 0.3} and "av_0" not in given_.names
    counts = inbox.close_step(0)
    assert (counts.malformed, counts.model_errors, counts.controller_dropped) == (1, 1, 7)
    assert counts.late == 1 and inbox.close_step(0).model_errors == 0


# --------------------------------------------------- a controller node, model raising
class RaisingAt:
    """A controller whose model raises on its calls number ``calls`` (0 first) and drives
    as ``inner`` otherwise: in-process, the node's own controller is replaced by it."""

    def __init__(self, inner, calls):
        self.inner, self.calls, self.count = inner, calls, 0
        self.name, self.joint, self.drives_itself = inner.name, False, False

    def command(self, obs):
        self.count += 1
        if self.count - 1 in self.calls:
            raise ZeroDivisionError("float division by zero")
        return self.inner.command(obs)


@pytest.mark.graph
def test_a_controller_node_whose_model_raises_falls_back_that_step_and_serves_the_next(tmp_path):
    from rclpy.executors import SingleThreadedExecutor

    from cf_common.qos import CONTROL_QOS
    from cf_controller.controller_node import ControllerNode
    from cf_msgs.msg import AccelCommand, VehicleState as VehicleStateMsg

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = ControllerNode("controller_av_0", vehicle_id="av_0", context=context)
        node.controller = RaisingAt(node.controller, {2, 5})
        probe = rclpy.create_node("probe", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.add_node(probe)
        commands = []
        probe.create_subscription(
            AccelCommand,
            "/vehicles/av_0/cmd_accel",
            lambda data: commands.append(decode_command(data)),
            CONTROL_QOS,
            raw=True,
        )
        publisher = probe.create_publisher(VehicleStateMsg, "/vehicles/av_0/state", CONTROL_QOS)
        deadline = time.monotonic() + 10.0
        while (
            node.publisher is None or node.publisher.get_subscription_count() == 0
        ) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        hostile = [
            b"\x00\x01\x00\x00garbage",
            b"\x07",
            encode_vehicle_state(good_state(), 1)[:-8],
            encode_vehicle_state(good_state(speed=math.nan), 1),
            encode_vehicle_state(good_state(leader_gap=1e30), 1),
            encode_vehicle_state(good_state("av_1"), 1),
        ]
        for step in range(8):
            if step == 3:
                for data in hostile:
                    publisher.publish(data)
            publisher.publish(encode_vehicle_state(good_state(step=step), 1))
            deadline = time.monotonic() + 5.0
            while len(commands) <= step and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
        assert [c.step for c in commands] == list(range(8))
        failed = [c.step for c in commands if c.model_failed]
        assert failed == [2, 5] and all(math.isnan(c.accel) for c in commands if c.model_failed)
        assert all(math.isfinite(c.accel) for c in commands if not c.model_failed)
        assert node.model_errors == 2
        assert node.dropped.counts == {
            MALFORMED: 3,
            NON_FINITE: 1,
            OUT_OF_RANGE: 1,
            WRONG_VEHICLE: 1,
        }
        assert [c.dropped_inputs for c in commands] == [0, 0, 0, 6, 0, 0, 0, 0]
        node.destroy_node()
        probe.destroy_node()
    finally:
        rclpy.shutdown(context=context)


# ------------------------------------------------- the graph, a learned policy raising
def broken_policy(folder):
    """The shipped bcm_dlrl policy with a speed scale of 0 in its metadata: it loads (the
    metadata is not checked at load), and every inference raises ZeroDivisionError."""
    from policies.models.rl import CHECKPOINT_DIR

    checkpoint = folder / "bcm_dlrl_broken.pt"
    shutil.copy(CHECKPOINT_DIR / "bcm_dlrl_h1.26.pt", checkpoint)
    metadata = json.loads((CHECKPOINT_DIR / "bcm_dlrl_h1.26.json").read_text())
    metadata["observation"]["speed_scale"] = 0.0
    checkpoint.with_suffix(".json").write_text(json.dumps(metadata))
    return checkpoint


@pytest.mark.graph
def test_a_policy_that_raises_in_the_graph_falls_back_each_step_until_swapped(tmp_path):
    from cf_common.graph_runner import GraphOptions, run_graph
    from cf_harness.experiment import make_experiment
    from cf_harness.run_options import parse_controller_assignment
    from policies.models.rl import RLParameters, resolve_policy
    from policies.observation import Observation
    from policies.registry import make_controller

    checkpoint = broken_policy(tmp_path)
    broken = make_controller("bcm_dlrl", {"checkpoint": str(checkpoint)})
    with pytest.raises(ZeroDivisionError):  # the premise: it loads, then raises when run
        broken.command(Observation.from_state(good_state(), 0.1))
    assert resolve_policy("bcm_dlrl", RLParameters(checkpoint=str(checkpoint)))
    experiment = make_experiment(
        "platoon",
        parse_controller_assignment("av_0=bcm_dlrl,av_1=idm"),
        {"steps": 150, "num_controlled": 2, "bcm_dlrl.checkpoint": str(checkpoint)},
    )
    logs = tmp_path / "logs"
    summary = run_graph(
        experiment,
        {"bcm_dlrl": {"checkpoint": str(checkpoint)}},
        GraphOptions(swaps=["8:av_0=idm"], log_dir=logs),
    )
    assert summary["steps_recorded"] == 150 and summary["node_failures"] == []
    assert summary["model_errors"] == 80  # steps 0..79, then idm from step 80
    assert summary["fallback_steps"] == 80  # SUMO's model drove av_0 those steps
    assert summary["rejected_commands"] == 0 and summary["late_commands"] == 0
    assert {"step": 80, "vehicle": "av_0", "controller": "idm"} in summary["controller_timeline"]
    log = (logs / "controller_av_0.log").read_text()
    errors = [line for line in log.splitlines() if "model bcm_dlrl failed" in line]
    assert errors and "av_0: model bcm_dlrl failed at step 0 (ZeroDivisionError" in errors[0]
    assert len(errors) <= 3  # throttled: at most one per 5 s
    assert "model errors: 80" in log  # the node's own count at exit
    assert "80 model errors" in (logs / "bridge.log").read_text()


# ------------------------------------------- the property test: a graph under fire
STEPS = 120
VEHICLES = ("av_0", "av_1", "av_2")
FIRST_INJECTION = 3  # the first step whose state triggers a hostile message
BAD_COMMAND_STEPS = range(60, 80)  # where av_0's own (peer) commands may be garbage
# which controller nodes read each vehicle's state topic (av_2 runs the centralized bcm_clrl:
# its group is av_0 .. av_2, so it also reads av_0's and av_1's states and departures; av_0
# is driven by the test's peer, which is not a node of the graph)
STATE_READERS = {"av_0": 1, "av_1": 2, "av_2": 1}
DEPARTURE_TOPICS = ("av_0", "av_1")
BROKEN = ("garbage", "truncated", "huge_length", "padded")  # not a message: DecodeError
# a UInt64 has no length field, and Fast DDS sends no sample longer than a bounded type's
# largest (12 bytes here: "cannot publish data"), so it cannot be padded either
DEPARTURE_KINDS = ("garbage", "truncated")
COMMAND_KINDS = (*BROKEN, "wrong_vehicle", "foreign", "stale_nan")
STATE_KINDS = (*BROKEN, "nan", "inf", "out_of_range", "wrong_vehicle", "foreign")
SNAPSHOT_KINDS = (*BROKEN, "unparallel", "nan_dt", "beyond", "bad_state", "foreign")
FIRST_LENGTH_AT = {"command": 28, "state": 28, "snapshot": 36}  # vehicle_id / vehicles

seeds = st.integers(0, 2**31 - 1)
hostile_items = st.lists(
    st.one_of(
        st.tuples(
            st.just("command"), st.sampled_from(VEHICLES), st.sampled_from(COMMAND_KINDS), seeds
        ),
        st.tuples(st.just("state"), st.sampled_from(VEHICLES), st.sampled_from(STATE_KINDS), seeds),
        st.tuples(
            st.just("departed"),
            st.sampled_from(DEPARTURE_TOPICS),
            st.sampled_from(DEPARTURE_KINDS),
            seeds,
        ),
        st.tuples(st.just("snapshot"), st.just(""), st.sampled_from(SNAPSHOT_KINDS), seeds),
    ),
    min_size=10,
    max_size=30,
)
bad_commands = st.dictionaries(
    st.sampled_from(BAD_COMMAND_STEPS),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e30]),
    max_size=6,
)


def broken_bytes(kind, valid, seed, where):
    """Bytes of ``kind`` (one of BROKEN) made from the valid encoding ``valid``."""
    import random

    rng = random.Random(seed)
    if kind == "garbage":  # a big-endian CDR header (Fast DDS refuses to send some other
        # encapsulation ids, e.g. 01 00: "cannot publish data"), then noise
        longest = 8 if where == "departed" else 80
        return b"\x00\x00\x00\x00" + bytes(
            rng.randrange(256) for _ in range(rng.randrange(longest + 1))
        )
    if kind == "truncated":  # at least 4 bytes short: see on_the_wire
        return valid[: rng.randrange(1, len(valid) - 3)]
    if kind == "padded":
        return valid + bytes(rng.randrange(256) for _ in range(cdr.MAX_TRAILING + 1 + seed % 40))
    offset = FIRST_LENGTH_AT[where]  # "huge_length": the first length field says 2^32 - 1
    return valid[:offset] + struct.pack("<I", 0xFFFFFFFF) + valid[offset + 4 :]


def on_the_wire(data):
    """What a reader gets of raw bytes published through Fast DDS: zero-filled up to a
    multiple of 4 bytes (so a message cut by 1 to 3 bytes arrives whole-length)."""
    return data + b"\x00" * (-len(data) % 4)


def hostile_payload(item, step):
    """The bytes the peer sends for ``item`` on the state of ``step``."""
    where, vehicle, kind, seed = item
    other = VEHICLES[(VEHICLES.index(vehicle) + 1) % 3] if vehicle else "av_0"
    if where == "command":
        if kind == "wrong_vehicle":
            return encode_command(good_command(other, step))
        if kind == "foreign":
            return encode_command(good_command(vehicle, step, episode_id=EPISODE + 1))
        if kind == "stale_nan":  # this vehicle, this episode, an older step: late
            return encode_command(good_command(vehicle, step - 1, accel=math.nan))
        return broken_bytes(kind, encode_command(good_command(vehicle, step)), seed, where)
    if where in ("state", "departed"):
        if where == "departed":
            return broken_bytes(kind, encode_uint64(step), seed, where)
        changes = {
            "nan": {"speed": math.nan},
            "inf": {"leader_gap": math.inf},
            "out_of_range": {"speed": 1e30},
        }.get(kind, {})
        state = good_state(other if kind == "wrong_vehicle" else vehicle, step, **changes)
        episode = EPISODE + 1 if kind == "foreign" else EPISODE
        valid = encode_vehicle_state(state, episode)
        return broken_bytes(kind, valid, seed, where) if kind in BROKEN else valid
    snapshot = good_snapshot(step=STEPS + 7 if kind == "beyond" else STEPS - 1)
    if kind == "unparallel":
        snapshot.fallback = snapshot.fallback[:1]
    elif kind == "nan_dt":
        snapshot.dt = math.nan
    elif kind == "bad_state":
        snapshot.vehicles[0] = good_state(speed=1e30)
    elif kind == "foreign":
        snapshot.episode_id = EPISODE + 1
    valid = encode_snapshot(snapshot)
    return broken_bytes(kind, valid, seed, where) if kind in BROKEN else valid


def expected_counts(items, bad):
    """What the summary must say for ``items`` and av_0's ``bad`` commands."""
    counts = {
        "bridge": 0,
        "controllers": 0,
        "recorder": 0,
        "rejected": 0,
        "late": 0,
        "foreign_commands": 0,
        "foreign_not_recorded": 0,
        "fallback": 0,
        "clipped": 0,
        "recorder_kinds": dict.fromkeys((MALFORMED, NON_FINITE, OUT_OF_RANGE, WRONG_VEHICLE), 0),
    }
    recorder_kind = {
        "unparallel": MALFORMED,
        "nan_dt": NON_FINITE,
        "beyond": OUT_OF_RANGE,
        "bad_state": OUT_OF_RANGE,
    }
    for where, vehicle, kind, _ in items:
        if kind == "foreign":
            counts["foreign_not_recorded"] += 1
            counts["foreign_commands"] += where == "command"
        elif where == "command":
            if kind in BROKEN:
                counts["bridge"] += 1
                counts["recorder"] += 1
                counts["recorder_kinds"][MALFORMED] += 1
            else:
                counts["rejected" if kind == "wrong_vehicle" else "late"] += 1
        elif where == "state":
            counts["controllers"] += STATE_READERS[vehicle]
            if kind in BROKEN:
                counts["recorder"] += 1
                counts["recorder_kinds"][MALFORMED] += 1
        elif where == "departed":
            counts["controllers"] += 1
        else:
            counts["recorder"] += 1
            counts["recorder_kinds"][recorder_kind.get(kind, MALFORMED)] += 1
    for accel in bad.values():
        if math.isfinite(accel):
            counts["clipped"] += 1
        else:
            counts["rejected"] += 1
            counts["fallback"] += 1
    return counts


def test_every_hostile_payload_is_of_the_kind_the_expectation_assumes():
    """The premise of the property test, checked with the decoders and checks alone."""
    decoders = {
        "command": decode_command,
        "state": decode_vehicle_state,
        "departed": decode_uint64,
        "snapshot": decode_snapshot,
    }
    for where, kinds, vehicles in (
        ("command", COMMAND_KINDS, VEHICLES),
        ("state", STATE_KINDS, VEHICLES),
        ("departed", DEPARTURE_KINDS, DEPARTURE_TOPICS),
        ("snapshot", SNAPSHOT_KINDS, [""]),
    ):
        for kind in kinds:
            for vehicle in vehicles:
                for seed in range(40):
                    data = on_the_wire(hostile_payload((where, vehicle, kind, seed), 10))
                    if kind in BROKEN:
                        with pytest.raises(DecodeError):
                            decoders[where](data)
                        continue
                    message = decoders[where](data)
                    if where == "state" and kind != "foreign":
                        problem = state_problem(message, vehicle)
                        assert problem is not None and (problem.kind == WRONG_VEHICLE) == (
                            kind == "wrong_vehicle"
                        )
                    if where == "snapshot" and kind != "foreign":
                        assert snapshot_problem(message, 0.1, STEPS, 20) is not None


class HostilePeer(DdsPeer):
    """av_0's controller (IDM, or the ``bad`` value at a step) and, from step 1 on, a
    publisher on every topic a node of the graph subscribes to, sending one hostile message
    (``items``, in order) on each state from FIRST_INJECTION on, before answering it."""

    def __init__(self, items, bad):
        from rclpy.executors import SingleThreadedExecutor

        from cf_common.qos import CONTROL_QOS
        from cf_msgs.msg import AccelCommand, VehicleState as VehicleStateMsg
        from policies.registry import make_controller

        self.items, self.bad = list(items), dict(bad)
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("controller_av_0", context=self.context)
        self.idm = make_controller("idm")
        self.command_publisher = self.node.create_publisher(
            AccelCommand, "/vehicles/av_0/cmd_accel", CONTROL_QOS
        )
        self.node.create_subscription(
            VehicleStateMsg, "/vehicles/av_0/state", self.on_state, CONTROL_QOS, raw=True
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.publishers = None
        self.expected_step = 0
        self.sent = []
        self.matched = False

    def open_hostile_publishers(self):
        """One publisher per subscribed topic, used once every reader has matched it."""
        from rclpy.qos import QoSProfile
        from std_msgs.msg import UInt64

        from cf_common.qos import CONTROL_QOS, DEPARTURE_QOS, SNAPSHOT_QOS, SNAPSHOT_TOPIC
        from cf_msgs.msg import AccelCommand, TrafficSnapshot, VehicleState as VehicleStateMsg

        create = self.node.create_publisher
        publishers, readers = {}, {}
        for v in VEHICLES:
            publishers["command", v] = (
                self.command_publisher
                if v == "av_0"
                else create(AccelCommand, f"/vehicles/{v}/cmd_accel", CONTROL_QOS)
            )
            readers["command", v] = 2  # the bridge and the recorder
            publishers["state", v] = create(VehicleStateMsg, f"/vehicles/{v}/state", CONTROL_QOS)
            readers["state", v] = STATE_READERS[v] + 1 + (v == "av_0")  # + recorder, + us
        # the bridge's departure QoS, but a deeper history: UInt64 is a bounded type, so Fast
        # DDS may deliver it through shared memory, where a writer keeping only its last
        # sample can overwrite one before the reader took it
        deep = QoSProfile(
            depth=100,
            reliability=DEPARTURE_QOS.reliability,
            history=DEPARTURE_QOS.history,
            durability=DEPARTURE_QOS.durability,
        )
        for v in DEPARTURE_TOPICS:
            publishers["departed", v] = create(UInt64, f"/vehicles/{v}/departed", deep)
            readers["departed", v] = 1
        publishers["snapshot", ""] = create(TrafficSnapshot, SNAPSHOT_TOPIC, SNAPSHOT_QOS)
        readers["snapshot", ""] = 1
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and any(
            publishers[key].get_subscription_count() < n for key, n in readers.items()
        ):
            time.sleep(0.01)
        self.matched = all(
            publishers[key].get_subscription_count() >= n for key, n in readers.items()
        )
        # matched on our side is not yet matched on the reader's: a reader drops samples of a
        # writer it has not matched yet (a first message was lost so, now and then)
        time.sleep(1.0)
        self.publishers = publishers

    def on_state(self, data):
        from policies.observation import Observation

        try:
            state = decode_vehicle_state(data)
        except DecodeError:
            return  # our own hostile messages come back to us too
        if (
            episode_of(data) != EPISODE
            or state.step != self.expected_step
            or state_problem(state, "av_0") is not None
        ):
            return
        step = state.step
        self.expected_step = step + 1
        if step == 1:
            self.open_hostile_publishers()  # the bridge waits: we have not answered step 1
        index = step - FIRST_INJECTION
        if 0 <= index < len(self.items):
            item = self.items[index]
            # one per step, reliable, each reader's queue deep enough: none is lost, and the
            # episode goes on long after the last (no wait for acknowledgements: Fast DDS
            # acknowledges at its heartbeat period, seconds)
            self.publishers[item[0], item[1]].publish(hostile_payload(item, step))
            self.sent.append(item)
        accel = self.bad.get(step, self.idm.command(Observation.from_state(state, 0.1)))
        sec, nanosec = cdr.time_parts(state.time_s)
        self.command_publisher.publish(
            encode_command(Command(sec, nanosec, step, EPISODE, "av_0", accel, "peer", False))
        )


def run_graph_under_fire(folder, items, bad):
    """Recorder, controllers av_1 (idm) and av_2 (bcm_clrl), bridge in processes; av_0 and
    the fire from a HostilePeer. Returns the summary, each node's status, the log."""
    import yaml

    from cf_common.graph_runner import GraphOptions, executable, params_document
    from cf_harness.experiment import make_experiment
    from child_process import exit_codes_after_sigint
    from test_graph import start, start_controller, start_recorder, stop_all

    experiment = make_experiment("platoon", "idm", {"steps": STEPS, "num_controlled": 3})
    params = folder / "params.yaml"
    params.write_text(
        yaml.safe_dump(params_document(experiment, {}, GraphOptions(command_timeout_s=30.0)))
    )
    common = ["--ros-args", "--params-file", str(params), "-p", f"episode_id:={EPISODE}"]
    log_path = folder / "graph.log"
    log = open(log_path, "w")
    summary_path = folder / "summary.json"
    recorder = start_recorder(
        common, log, f"summary_path:={summary_path}", f"bag_path:={folder / 'bag'}"
    )
    controllers = [
        start_controller(common, v, log, f"model:={model}")
        for v, model in (("av_1", "idm"), ("av_2", "bcm_clrl"))
    ]
    peer = HostilePeer(items, bad)
    bridge = start([executable("cf_bridge", "bridge_node"), *common], log)
    try:
        peer.spin_until(bridge)
        # running, or ended with the episode (status 0): none died of the hostile input
        alive_at_end = [p.poll() in (None, 0) for p in controllers]
        recorder.wait(timeout=30)
        codes = {"bridge": bridge.wait(timeout=10), "recorder": recorder.returncode}
        codes["controllers"] = exit_codes_after_sigint(controllers)
    finally:
        stop_all([bridge, recorder, *controllers])
        peer.close()
        log.close()
    text = log_path.read_text()
    assert peer.matched, text[-4000:]
    assert peer.sent == items, text[-4000:]
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
    return summary, codes, alive_at_end, text


# no shrinking: each example is a whole graph run; a failure prints its example as drawn
# several whole graph runs (the explicit examples and the profile's drawn ones, 3 by
# default, tests/hypothesis_profiles.py): on a slow machine 3 took longer than the suite's
# 300 s per test, so this one gets 300 s per drawn example (900 s by default)
@pytest.mark.slow
@pytest.mark.graph
@pytest.mark.timeout(300 * graph_examples())
@settings(
    max_examples=graph_examples(),
    deadline=None,
    suppress_health_check=list(HealthCheck),
    phases=[Phase.explicit, Phase.reuse, Phase.generate],
    database=None,
)
@given(hostile_items, bad_commands)
def test_a_graph_under_fire_finishes_its_episode_and_counts_every_message(items, bad):
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory(prefix="cf-hostile-") as temporary:
        summary, codes, alive, log = run_graph_under_fire(Path(temporary), items, bad)
    assert alive == [True, True], log[-4000:]
    assert codes == {"bridge": 0, "recorder": 0, "controllers": [0, 0]}, log[-4000:]
    assert summary is not None and summary["steps_recorded"] == STEPS, log[-4000:]
    expected = expected_counts(items, bad)
    assert summary["malformed_messages"] == {
        "bridge": expected["bridge"],
        "controllers": expected["controllers"],
        "recorder": expected["recorder"],
    }, log[-4000:]
    assert summary["dropped_by_recorder"] == expected["recorder_kinds"]
    assert summary["rejected_commands"] == expected["rejected"]
    assert summary["late_commands"] == expected["late"]
    assert summary["foreign_commands"] == expected["foreign_commands"]
    assert summary["foreign_messages_not_recorded"] == expected["foreign_not_recorded"]
    assert summary["fallback_steps"] == expected["fallback"]
    assert summary["clipped_commands"] == expected["clipped"]
    assert summary["model_errors"] == 0
    if expected["bridge"] or expected["controllers"] or expected["recorder"]:
        assert "dropped" in log and "message(s) on /" in log  # said on the console


STEPS_UNDER_FLOOD = 1500


@pytest.mark.graph
@pytest.mark.timeout(600)
def test_a_flood_on_three_vehicles_topics_displaces_no_real_message():
    """A peer floods every vehicle's state and command topics (forged, wrong-vehicle,
    garbage and truncated messages, thousands per second, tests/flood_peer.py) for the whole
    run: nothing of it is applied, and no real state or command is pushed out of a queue by
    it, so no step falls back and the run equals its in-process twin."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    from cf_common.graph_runner import GraphOptions, run_graph
    from cf_harness.experiment import make_experiment, run_direct
    from test_graph import assert_same_figures

    settings = {"steps": STEPS_UNDER_FLOOD, "num_controlled": 3}
    experiment = make_experiment("platoon", "idm", settings)
    flood = subprocess.Popen(
        [sys.executable, str(Path(__file__).parent / "flood_peer.py"), str(EPISODE), *VEHICLES],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert flood.stdout is not None and flood.stdout.readline() == "ready\n"
        ros = run_graph(
            experiment,
            {},
            GraphOptions(
                command_timeout_s=30.0,
                domain_id=int(os.environ["ROS_DOMAIN_ID"]),
                episode_id=EPISODE,
            ),
        )
    finally:
        flood.terminate()
        output, error = flood.communicate(timeout=60)
    assert flood.returncode == 0, (flood.returncode, output, error)
    report = json.loads(output)
    # each command writer reached the bridge, each state writer a controller
    assert report["sent"] > 10_000 and min(report["matched"].values()) >= 1, report
    direct = run_direct(experiment)
    assert ros["steps_recorded"] == STEPS_UNDER_FLOOD
    assert ros["fallback_steps"] == 0, ros.get("fallback_events")
    # the driving equals its twin; the rejected count is the flood's misaddressed commands
    assert_same_figures(ros, {**direct, "rejected_commands": ros["rejected_commands"]})
    # the flood reached every kind of reader, and each counted what it dropped
    counts = {k: ros[k] for k in ("foreign_commands", "rejected_commands", "malformed_messages")}
    assert ros["foreign_commands"] > 0 and ros["rejected_commands"] > 0, (report, counts)
    dropped = ros["malformed_messages"]
    assert dropped["bridge"] > 0 and dropped["controllers"] > 0  # no bag: no recorder reader
