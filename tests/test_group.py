"""A centralized controller's group collection (cf_controller.group), by hand."""

from __future__ import annotations

from cf_controller.group import GroupCollection, Readiness
from cf_core.vehicle_state import VehicleState

GROUP = ("av_0", "av_1", "av_2")


def state(vehicle_id: str, step: int) -> VehicleState:
    return VehicleState(
        vehicle_id=vehicle_id,
        step=step,
        time_s=0.1 * step,
        position=0.0,
        speed=10.0,
        accel=0.0,
        length=5.0,
        speed_limit=30.0,
    )


def test_a_step_is_answered_once_every_member_is_there_in_any_order():
    group = GroupCollection("av_1")
    assert group.readiness(3, GROUP) is Readiness.NONE  # nothing yet
    group.add(state("av_0", 3))
    assert group.readiness(3, GROUP) is Readiness.NONE  # not our own state yet
    group.add(state("av_1", 3))
    assert group.readiness(3, GROUP) is Readiness.WAIT  # av_2 missing
    group.add(state("av_2", 3))
    assert group.readiness(3, GROUP) is Readiness.ANSWER
    assert set(group.take(3)) == set(GROUP)
    assert group.answered_step == 3 and group.readiness(3, GROUP) is Readiness.NONE
    assert not group.add(state("av_0", 3)) and not group.add(state("av_0", 2))  # late


def test_taking_a_step_drops_it_and_every_earlier_one():
    group = GroupCollection("av_0")
    for step in (1, 2, 3):
        group.add(state("av_0", step))
    group.take(2)
    assert list(group.states) == [3]


def test_a_departed_member_is_not_waited_for_from_its_step_on():
    group = GroupCollection("av_1")
    group.add(state("av_1", 5))
    group.add(state("av_0", 5))
    group.add(state("av_1", 6))
    assert group.readiness(5, GROUP) is Readiness.WAIT
    assert group.depart("av_2", 6) == [5, 6]  # steps to look at again
    assert group.readiness(5, GROUP) is Readiness.WAIT  # still in the network at 5
    assert group.readiness(6, GROUP) is Readiness.WAIT  # av_0 not there at 6
    group.depart("av_2", 5)
    assert group.readiness(5, GROUP) is Readiness.ANSWER
    assert group.gone("av_2", 5) and not group.gone("av_0", 5)


def test_giving_up_leaves_the_silent_members_out_until_they_speak_again():
    group = GroupCollection("av_1")
    group.add(state("av_1", 7))
    group.add(state("av_0", 7))
    assert group.give_up(7, GROUP) == ["av_2"]
    assert group.readiness(7, GROUP) is Readiness.ANSWER
    group.take(7)
    assert group.give_up(7, GROUP) is None  # answered: nothing to do
    group.add(state("av_1", 8))
    group.add(state("av_0", 8))
    assert group.readiness(8, GROUP) is Readiness.ANSWER  # av_2 still given up on
    group.add(state("av_2", 9))  # it speaks again
    group.add(state("av_1", 9))
    assert "av_2" not in group.absent
    group.clear()
    assert group.states == {} and group.answered_step == 7
