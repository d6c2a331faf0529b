"""The bridge's lockstep bookkeeping and snapshot assembly, by hand, without ROS or SUMO.

``cf_bridge.lockstep`` and ``cf_bridge.snapshot`` are plain functions of their inputs (time
passed in): every expected value below is worked out from the protocol in the bridge node's
docstring, not from running the code.
"""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

pytest.importorskip("cf_bridge", reason="the overlay: `. ros2_ws/install/setup.sh` first")

from cf_bridge.lockstep import (  # noqa: E402
    AttachTracker,
    CommandInbox,
    LockstepWait,
    StepCounts,
    Verdict,
    every_discovered_matched,
    judge,
    newly_departed,
    one_node_controls,
    recorder_listening,
    step_commands,
    step_timeout,
)
from cf_bridge.snapshot import assemble_snapshot  # noqa: E402
from cf_common.cdr import Command, decode_snapshot, encode_snapshot  # noqa: E402
from cf_core.vehicle_state import VehicleState  # noqa: E402
from sumo_bridge.world import StepOutcome  # noqa: E402

EPISODE = 42


def command(
    vehicle_id: str,
    step: int,
    accel: float = 0.5,
    episode_id: int = EPISODE,
    controller: str = "idm",
    shield_active: bool = False,
) -> Command:
    return Command(0, 0, step, episode_id, vehicle_id, accel, controller, shield_active)


def state(vehicle_id: str, step: int = 7, position: float = 0.0) -> VehicleState:
    return VehicleState(
        vehicle_id=vehicle_id,
        step=step,
        time_s=step * 0.1,
        position=position,
        speed=20.0,
        accel=0.0,
        length=5.0,
        speed_limit=30.0,
    )


# ------------------------------------------------------------------------- commands
def test_a_command_for_the_current_step_is_accepted_and_drives_it():
    inbox = CommandInbox(EPISODE)
    message = command("av_0", 5, accel=0.7)
    assert inbox.offer("av_0", message, step=5) is Verdict.ACCEPTED
    assert inbox.received == {"av_0": message} and inbox.latest == {"av_0": message}
    given = step_commands(inbox.source(5))
    assert given.commands == {"av_0": 0.7} and given.names == {"av_0": "idm"}
    assert given.sumo_driven == [] and given.shielded == []
    assert inbox.close_step(world_rejected=0) == StepCounts(0, 0, 0, False)


def test_a_command_for_an_old_step_is_late_in_lockstep_and_counted():
    inbox = CommandInbox(EPISODE)
    assert inbox.offer("av_0", command("av_0", 4), step=5) is Verdict.LATE
    assert inbox.offer("av_0", command("av_0", 2), step=5) is Verdict.LATE
    assert inbox.received == {} and inbox.source(5) == {}
    assert inbox.close_step(0) == StepCounts(rejected=0, late=2, foreign=0, first_foreign=False)
    assert inbox.late_total == 2
    # the per-step count starts afresh, the total goes on
    inbox.offer("av_0", command("av_0", 5), step=6)
    assert inbox.close_step(0).late == 1 and inbox.late_total == 3


def test_realtime_takes_the_newest_command_while_at_most_two_steps_old():
    inbox = CommandInbox(EPISODE, lockstep=False)
    old = command("av_0", 4, accel=-1.0)
    assert inbox.offer("av_0", old, step=5) is Verdict.ACCEPTED
    assert inbox.source(6) == {"av_0": old}  # 6 - 4 = 2 steps: still fresh
    assert inbox.source(7) == {}  # 3 steps: stale, SUMO drives
    inbox.new_step()
    assert inbox.received == {} and inbox.latest == {"av_0": old}


def test_a_command_of_another_episode_is_rejected_and_counted_as_foreign():
    inbox = CommandInbox(EPISODE)
    # foreign is decided first: even a command that would be late or misaddressed
    assert judge(command("av_1", 9, episode_id=7), "av_0", EPISODE, 5, True) is Verdict.FOREIGN
    assert inbox.offer("av_0", command("av_0", 5, episode_id=7), step=5) is Verdict.FOREIGN
    assert inbox.offer("av_0", command("av_0", 5, episode_id=8), step=5) is Verdict.FOREIGN
    assert inbox.received == {} and inbox.latest == {}
    assert inbox.close_step(world_rejected=0) == StepCounts(0, 0, 2, first_foreign=True)
    inbox.offer("av_0", command("av_0", 6, episode_id=7), step=6)
    assert inbox.close_step(0) == StepCounts(0, 0, 1, first_foreign=False)  # warned once
    assert inbox.foreign_total == 3


def test_a_command_from_the_future_or_for_another_vehicle_is_counted_as_rejected():
    inbox = CommandInbox(EPISODE)
    assert inbox.offer("av_0", command("av_0", 6), step=5) is Verdict.MISADDRESSED
    assert inbox.offer("av_0", command("av_1", 5), step=5) is Verdict.MISADDRESSED
    # with the World's own rejections (say one non-finite command): 2 + 1
    assert inbox.close_step(world_rejected=1) == StepCounts(3, 0, 0, False)


def test_sumo_and_shielded_commands_are_split_for_the_world():
    given = step_commands(
        {
            "av_0": command("av_0", 3, controller="sumo", accel=9.0),
            "av_1": command("av_1", 3, accel=-6.0, shield_active=True),
            "av_2": command("av_2", 3, accel=0.25, controller="bcm"),
        }
    )
    assert given.commands == {"av_1": -6.0, "av_2": 0.25}
    assert given.sumo_driven == ["av_0"] and given.shielded == ["av_1"]
    assert given.names == {"av_0": "sumo", "av_1": "idm", "av_2": "bcm"}


# ----------------------------------------------------------------------------- wait
def test_step_zero_waits_up_to_the_attach_timeout_later_steps_the_command_timeout():
    assert step_timeout(0, 1.0, 20.0) == 20.0
    assert step_timeout(0, 30.0, 20.0) == 30.0
    assert step_timeout(1, 1.0, 20.0) == 1.0


def test_a_vehicle_without_a_command_by_the_deadline_falls_back():
    """av_1's controller is attached but silent: at the deadline it is missing, gets no
    command, and the World's fallback for it shows in the snapshot as ``sumo``."""
    inbox = CommandInbox(EPISODE)
    # av_2 is attached but has left the network: not waited for; av_3 is not attached
    wait = LockstepWait.begin(
        8,
        attached={"av_0", "av_1", "av_2"},
        present={"av_0": 0, "av_1": 0, "av_3": 0},
        now=100.0,
        command_timeout_s=0.5,
        attach_timeout_s=20.0,
    )
    assert sorted(wait.waiting_for) == ["av_0", "av_1"] and wait.deadline == 100.5
    inbox.offer("av_0", command("av_0", 8, accel=0.3), step=8)
    assert not wait.complete(inbox.received)
    assert wait.remaining(100.2) == pytest.approx(0.3)
    assert wait.remaining(100.5) == 0.0  # deadline: stop waiting
    assert wait.missing(inbox.received) == ["av_1"]
    given = step_commands(inbox.source(8))
    assert given.commands == {"av_0": 0.3}  # nothing for av_1
    # what World.step makes of it: av_1 without a command falls back (counted there)
    outcome = StepOutcome(
        step=8, commanded={"av_0": 0.3}, applied={"av_0": 0.3, "av_1": -0.2}, fallback={"av_1"}
    )
    snapshot = assemble_snapshot(
        {"av_0": state("av_0", 8), "av_1": state("av_1", 8)},
        outcome,
        controllable={"av_0", "av_1"},
        names=given.names,
        shielded=given.shielded,
        counts=inbox.close_step(0),
        episode_id=EPISODE,
        dt=0.1,
    )
    assert snapshot.controller == ["idm", "sumo"] and snapshot.fallback == [False, True]
    assert snapshot.commanded_accel[0] == 0.3 and math.isnan(snapshot.commanded_accel[1])


def test_a_wait_with_every_answer_in_is_complete():
    wait = LockstepWait.begin(
        3, ["av_0"], {"av_0"}, now=5.0, command_timeout_s=1.0, attach_timeout_s=20.0
    )
    assert wait.complete({"av_0": command("av_0", 3)}) and wait.missing({"av_0": 1}) == []
    assert LockstepWait.begin(3, [], {}, 5.0, 1.0, 20.0).complete({})  # nobody to wait for


# ------------------------------------------------------------------ attach, departure
def test_attach_tracker_refreshes_at_most_every_refresh_s_and_reports_changes():
    tracker = AttachTracker(refresh_s=0.25)
    assert tracker.due(0.0)
    first = tracker.update({"av_0", "av_1"}, now=10.0, departed=())
    assert first.gone == [] and first.joined == []  # the first refresh reports nothing
    assert not tracker.due(10.2) and tracker.due(10.25)
    change = tracker.update({"av_0", "av_2"}, now=10.25, departed=())
    assert change.gone == ["av_1"] and change.joined == ["av_2"]
    assert tracker.attached == {"av_0", "av_2"}


def test_only_a_node_taking_the_states_and_publishing_the_commands_is_a_controller():
    controller, recorder, pub = ("/", "controller_av_0"), ("/", "recorder"), ("/", "_ros2cli_9")
    assert one_node_controls([controller], [recorder, controller])
    assert not one_node_controls([pub], [recorder])  # ros2 topic pub + the recorder
    assert not one_node_controls([("/a", "controller_av_0")], [("/b", "controller_av_0")])
    assert not one_node_controls([], [controller])
    # a probe publishing commands and another taking states, both discovered before their
    # nodes' names: the graph reports both as the unknown node, which is no controller
    unknown = ("_NODE_NAMESPACE_UNKNOWN_", "_NODE_NAME_UNKNOWN_")
    assert not one_node_controls([unknown], [unknown, recorder])
    assert one_node_controls([unknown, controller], [unknown, controller])


def test_the_bridge_starts_on_the_recorders_matched_subscription_only():
    recorder, echo = ("/", "recorder"), ("/", "_ros2cli_echo")
    assert not recorder_listening(1, [echo], "recorder")  # ros2 topic echo alone
    assert not recorder_listening(1, [echo, recorder], "recorder")  # recorder not matched yet
    assert recorder_listening(2, [echo, recorder], "recorder")
    assert not recorder_listening(0, [recorder], "recorder")
    assert recorder_listening(1, [echo], "")  # '': any subscriber
    assert every_discovered_matched(2, 1)  # matched before the graph shows it
    assert not every_discovered_matched(0, 0) and not every_discovered_matched(1, 2)


def test_a_departed_vehicle_is_announced_once_and_its_lost_controller_not_reported():
    ids = ("av_0", "av_1", "av_2")
    assert newly_departed(ids, present={"av_0": 0, "av_2": 0}, announced=set()) == ["av_1"]
    assert newly_departed(ids, present={"av_0": 0}, announced={"av_1"}) == ["av_2"]
    assert newly_departed(ids, present={"av_0": 0}, announced={"av_1", "av_2"}) == []
    tracker = AttachTracker()
    tracker.update({"av_0", "av_1"}, now=1.0, departed=())
    # av_1 left the network and its controller went with it: not "gone", SUMO is not driving it
    assert tracker.update({"av_0"}, now=2.0, departed={"av_1"}).gone == []


# ------------------------------------------------------------------------- snapshot
def test_snapshot_fields_are_assembled_from_the_outcome():
    states = {
        "av_0": state("av_0"),
        "human_0": state("human_0", position=40.0),
        "av_1": state("av_1", position=80.0),
    }
    outcome = StepOutcome(
        step=7,
        commanded={"av_0": -5.0, "av_1": 9.0},
        applied={"av_0": -3.0, "human_0": 0.1, "av_1": 2.6},
        fallback=set(),
        clipped={"av_0", "av_1"},
        rejected=set(),
        collisions=[("av_1", "human_0"), ("human_0", "av_0")],
    )
    snapshot = assemble_snapshot(
        states,
        outcome,
        controllable=("av_0", "av_1"),
        names={"av_0": "bcm", "av_1": "cfm"},
        shielded=["av_0"],
        counts=StepCounts(2, 1, 3, True),
        episode_id=EPISODE,
        dt=0.1,
    )
    assert (snapshot.sec, snapshot.nanosec) == (0, 700_000_000)  # 7 x 0.1 s
    assert (snapshot.step, snapshot.episode_id, snapshot.dt) == (7, EPISODE, 0.1)
    assert [v.vehicle_id for v in snapshot.vehicles] == ["av_0", "human_0", "av_1"]
    assert snapshot.controllable == [True, False, True]
    assert snapshot.commanded_accel[0] == -5.0 and snapshot.commanded_accel[2] == 9.0
    assert math.isnan(snapshot.commanded_accel[1])
    assert snapshot.applied_accel == [-3.0, 0.1, 2.6]
    assert snapshot.controller == ["bcm", "sumo", "cfm"]
    assert snapshot.fallback == [False, False, False]
    assert snapshot.clipped == [True, False, True]
    assert snapshot.shield_active == [True, False, False]
    assert (snapshot.rejected_commands, snapshot.late_commands, snapshot.foreign_commands) == (
        2,
        1,
        3,
    )
    assert snapshot.collision_colliders == ["av_1", "human_0"]
    assert snapshot.collision_victims == ["human_0", "av_0"]
    back = decode_snapshot(encode_snapshot(snapshot))
    assert back.controller == snapshot.controller and back.step == 7


def test_a_fallback_vehicle_is_sumo_driven_and_never_shielded_in_the_snapshot():
    outcome = StepOutcome(step=12, applied={"av_0": 0.0}, fallback={"av_0"})
    snapshot = assemble_snapshot(
        {"av_0": state("av_0", 12)},
        outcome,
        controllable={"av_0"},
        names={"av_0": "bcm"},
        shielded={"av_0"},
        counts=StepCounts(0, 0, 0, False),
        episode_id=1,
        dt=0.1,
    )
    assert snapshot.controller == ["sumo"] and snapshot.fallback == [True]
    assert snapshot.shield_active == [False]
    assert (snapshot.sec, snapshot.nanosec) == (1, 200_000_000)
    # a controllable vehicle with no command (the controller's name unknown): sumo as well
    outcome = StepOutcome(step=12, applied={"av_0": 0.0})
    snapshot = assemble_snapshot(
        {"av_0": state("av_0", 12)},
        outcome,
        controllable={"av_0"},
        names={},
        shielded=(),
        counts=StepCounts(0, 0, 0, False),
        episode_id=1,
        dt=0.1,
    )
    assert snapshot.controller == ["sumo"] and snapshot.fallback == [False]


@pytest.mark.cli
def test_the_pure_modules_import_no_ros():
    code = (
        "import sys, cf_bridge.lockstep, cf_bridge.snapshot; "
        "ros = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('rclpy', 'rosidl_runtime_py', 'cf_msgs', 'rosgraph_msgs', 'std_msgs')); "
        "print(ros); sys.exit(1 if ros else 0)"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_bag_ledger_owes_what_the_snapshots_say_was_sent_until_it_is_bagged():
    from cf_recorder.ledger import BagLedger

    ledger = BagLedger(("av_0", "av_1"))
    ledger.states["av_0"].bagged(0)  # a state usually comes before its snapshot
    ledger.snapshot(0, {"av_0": False, "av_1": True, "human_0": False})  # av_1 fell back
    assert ledger.owed() == (1, 1, 0)  # av_1's state, av_0's command
    ledger.commands["av_0"].bagged(0)
    ledger.states["av_1"].bagged(0)
    assert ledger.owed() == (0, 0, 0)
    ledger.snapshot(1, {"av_0": False})  # av_1 has left the network
    assert ledger.owed() == (1, 1, 0)
    ledger.states["av_0"].bagged(1)
    ledger.commands["av_0"].bagged(1)
    ledger.commands["av_0"].bagged(1)  # a duplicate (e.g. hostile) owes nothing
    assert ledger.owed() == (0, 0, 0)
    ledger.snapshot(2, {"av_0": False})
    ledger.states["av_0"].bagged(2)
    assert ledger.owed() == (0, 1, 0)  # the command of step 2 is still owed


def test_the_bag_ledger_owes_the_marker_arrays_of_the_published_steps_only():
    from cf_recorder.ledger import BagLedger

    ledger = BagLedger(("av_0",), marker_period_steps=5)
    for step in range(11):
        ledger.snapshot(step, {})
    assert ledger.owed() == (0, 0, 3)  # steps 0, 5 and 10
    ledger.markers.bagged(5)
    ledger.markers.bagged(10)
    assert ledger.owed() == (0, 0, 1)
    ledger.markers.bagged(0)
    assert ledger.owed() == (0, 0, 0)
    assert BagLedger(("av_0",)).owed() == (0, 0, 0)  # no markers, none owed
