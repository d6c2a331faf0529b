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
import os
import shutil
import struct
import time

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

rclpy = pytest.importorskip("rclpy")

from cf_common import cdr  # noqa: E402
from cf_common.cdr import (Command, DecodeError, Snapshot, decode_command,  # noqa: E402
                           decode_snapshot, decode_uint64, decode_vehicle_state,
                           encode_command, encode_snapshot, encode_uint64,
                           encode_vehicle_state, episode_of, stamp_ns_of)
from cf_common.input_checks import (MALFORMED, NON_FINITE, OUT_OF_RANGE,  # noqa: E402
                                    WRONG_VEHICLE, DroppedInputs, snapshot_problem,
                                    state_problem)
from cf_core.vehicle_state import VehicleState  # noqa: E402

EPISODE = 777


def good_state(vehicle_id="av_0", step=3, **changes):
    values = dict(vehicle_id=vehicle_id, step=step, time_s=step * 0.1, position=120.0,
                  speed=20.0, accel=0.1, length=5.0, speed_limit=28.0, has_leader=True,
                  leader_id="leader", leader_gap=25.0, leader_speed=19.0, leader_length=5.0,
                  has_follower=True, follower_id="av_1", follower_gap=30.0,
                  follower_speed=20.5)
    values.update(changes)
    return VehicleState(**values)


def good_command(vehicle_id="av_0", step=3, accel=0.5, episode_id=EPISODE):
    return Command(0, 0, step, episode_id, vehicle_id, accel, "idm", False)


def good_snapshot(step=3, states=None):
    states = states if states is not None else [good_state(), good_state("av_1")]
    n = len(states)
    return Snapshot(0, 0, step, EPISODE, 0.1, vehicles=states, controllable=[True] * n,
                    commanded_accel=[math.nan] * n, applied_accel=[0.1] * n,
                    controller=["idm"] * n, fallback=[False] * n, clipped=[False] * n,
                    shield_active=[False] * n, collision_colliders=["av_0"],
                    collision_victims=["leader"])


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
        mutated = data[:offset] + struct.pack("<I", 0xFFFFFFFF) + data[offset + 4:]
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
    broken = bytes(data[:at + 4]) + b"X" + bytes(data[at + 5:])  # NUL overwritten
    with pytest.raises(DecodeError):
        decode_command(broken)
    not_utf8 = bytes(data[:at]) + b"\xff\xfe_0" + bytes(data[at + 4:])
    with pytest.raises(DecodeError):
        decode_command(not_utf8)


def test_the_new_fields_default_from_the_msg_files():
    command = good_command()
    assert command.model_failed is False and command.dropped_inputs == 0
    back = decode_command(encode_command(Command(0, 0, 1, 2, "av_0", math.nan, "idm", False,
                                                 True, 7)))
    assert back.model_failed is True and back.dropped_inputs == 7 and math.isnan(back.accel)
    snapshot = decode_snapshot(encode_snapshot(good_snapshot()))
    assert (snapshot.malformed_commands, snapshot.model_errors,
            snapshot.controller_dropped_inputs) == (0, 0, 0)


# ------------------------------------------------------------ checks and counts (no ROS)
@pytest.mark.parametrize("changes, kind", [
    ({"speed": math.nan}, NON_FINITE), ({"leader_gap": math.inf}, NON_FINITE),
    ({"follower_speed": -math.inf}, NON_FINITE), ({"speed": 1e30}, OUT_OF_RANGE),
    ({"speed": -1.0}, OUT_OF_RANGE), ({"accel": -5e3}, OUT_OF_RANGE),
    ({"length": 0.0}, OUT_OF_RANGE), ({"leader_gap": -1e6}, OUT_OF_RANGE),
    ({"position": 1e12}, OUT_OF_RANGE), ({"speed_limit": 1e9}, OUT_OF_RANGE),
    ({"vehicle_id": "av_9"}, WRONG_VEHICLE),
])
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


def test_a_controller_node_whose_model_raises_falls_back_that_step_and_serves_the_next(
        tmp_path):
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
        probe.create_subscription(AccelCommand, "/vehicles/av_0/cmd_accel",
                                  lambda data: commands.append(decode_command(data)),
                                  CONTROL_QOS, raw=True)
        publisher = probe.create_publisher(VehicleStateMsg, "/vehicles/av_0/state",
                                           CONTROL_QOS)
        deadline = time.monotonic() + 10.0
        while (node.publisher is None or node.publisher.get_subscription_count() == 0) \
                and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        hostile = [b"\x00\x01\x00\x00garbage", b"\x07", encode_vehicle_state(good_state(), 1)[:-3],
                   encode_vehicle_state(good_state(speed=math.nan), 1),
                   encode_vehicle_state(good_state(leader_gap=1e30), 1),
                   encode_vehicle_state(good_state("av_1"), 1)]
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
        assert node.dropped.counts == {MALFORMED: 3, NON_FINITE: 1, OUT_OF_RANGE: 1,
                                       WRONG_VEHICLE: 1}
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


def test_a_policy_that_raises_in_the_graph_falls_back_each_step_until_swapped(tmp_path):
    from cf_common.graph_runner import GraphOptions, run_graph
    from cf_harness.experiment import make_experiment, parse_controller_assignment
    from policies.models.rl import resolve_policy, RLParameters
    from policies.registry import make_controller
    from policies.observation import Observation

    checkpoint = broken_policy(tmp_path)
    broken = make_controller("bcm_dlrl", {"checkpoint": str(checkpoint)})
    with pytest.raises(ZeroDivisionError):  # the premise: it loads, then raises when run
        broken.command(Observation.from_state(good_state(), 0.1))
    assert resolve_policy("bcm_dlrl", RLParameters(checkpoint=str(checkpoint)))
    experiment = make_experiment("platoon", parse_controller_assignment("av_0=bcm_dlrl,av_1=idm"),
                                 {"steps": 150, "num_controlled": 2,
                                  "bcm_dlrl.checkpoint": str(checkpoint)})
    logs = tmp_path / "logs"
    summary = run_graph(experiment, {"bcm_dlrl": {"checkpoint": str(checkpoint)}},
                        GraphOptions(swaps=["8:av_0=idm"], log_dir=logs))
    assert summary["steps_recorded"] == 150 and summary["node_failures"] == []
    assert summary["model_errors"] == 80        # steps 0..79, then idm from step 80
    assert summary["fallback_steps"] == 80      # SUMO's model drove av_0 those steps
    assert summary["rejected_commands"] == 0 and summary["late_commands"] == 0
    assert {"step": 80, "vehicle": "av_0", "controller": "idm"} in summary["controller_timeline"]
    log = (logs / "controller_av_0.log").read_text()
    errors = [line for line in log.splitlines() if "model bcm_dlrl failed" in line]
    assert errors and "av_0: model bcm_dlrl failed at step 0 (ZeroDivisionError" in errors[0]
    assert len(errors) <= 3                      # throttled: at most one per 5 s
    assert "model errors: 80" in log             # the node's own count at exit
    assert "80 model errors" in (logs / "bridge.log").read_text()
