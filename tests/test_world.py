"""The libsumo World: exact integration, limits, rejection, fallback, collisions, neighbours."""

import math

import pytest

from cf_harness.experiment import make_experiment, run_direct
from policies.observation import Observation
from sumo_bridge.scenarios import build_scenario, scenario_parameters
from sumo_bridge.world import World


def make_world(name, **values):
    built = build_scenario(name, scenario_parameters(name, values))
    return built, World(built)


def test_commands_are_integrated_exactly_and_limits_enforced():
    built, world = make_world("platoon", steps=50, num_controlled=3)
    try:
        states = world.reset()
        before = states["av_1"]
        outcome = world.step({"av_0": 0.0, "av_1": 1.5, "av_2": 7.0})
        after = world.states()["av_1"]
        assert after.speed == pytest.approx(before.speed + 1.5 * 0.1, abs=1e-9)
        assert after.position - before.position == pytest.approx(
            0.1 * (before.speed + after.speed) / 2.0, abs=1e-9
        )
        assert outcome.applied["av_1"] == pytest.approx(1.5, abs=1e-9)
        assert outcome.clipped == {"av_2"}
        assert outcome.applied["av_2"] == pytest.approx(3.0, abs=1e-9)
        assert world.counters.clipped_commands == 1
    finally:
        world.close()


def test_non_finite_and_missing_commands_fall_back_to_sumo():
    built, world = make_world("platoon", steps=50, num_controlled=3)
    try:
        world.reset()
        outcome = world.step({"av_0": math.nan, "av_1": math.inf, "ghost": 1.0})
        assert outcome.rejected == {"av_0", "av_1", "ghost"}
        assert outcome.fallback == {"av_0", "av_1", "av_2"}
        for vehicle in ("av_0", "av_1", "av_2"):
            assert math.isfinite(world.states()[vehicle].speed)
        outcome = world.step({}, sumo_driven=["av_0", "av_1", "av_2"])
        assert outcome.fallback == set()
        assert world.counters.fallback_steps == 3
        assert world.counters.rejected_commands == 3
    finally:
        world.close()


def test_collision_detected_on_real_overlap():
    built, world = make_world("platoon", steps=400, num_controlled=2, initial_gap=10.0)
    try:
        world.reset()
        collisions = []
        while not world.done and not collisions:
            collisions = world.step({"av_0": -3.0, "av_1": 3.0}).collisions
        assert collisions == [("av_1", "av_0")]
        assert world.counters.collisions == 1
    finally:
        world.close()


def test_platoon_leader_follows_its_profile():
    built, world = make_world("platoon", steps=600, leader_start_time=5.0)
    profile = built.leader_profile
    try:
        world.reset()
        while not world.done:
            world.step({}, sumo_driven=built.controllable_ids)
            assert world.states()["leader"].speed == pytest.approx(
                profile.speed(world.time_s), abs=1e-9
            )
    finally:
        world.close()


def test_ring_neighbours_are_consistent():
    built, world = make_world("ring", steps=100, num_controlled=2)
    try:
        world.reset()
        for _ in range(100):
            world.step({}, sumo_driven=built.controllable_ids)
        states = world.states()
        assert len(states) == 22
        for vehicle_id, state in states.items():
            assert state.has_leader and state.has_follower
            leader = states[state.leader_id]
            assert leader.follower_id == vehicle_id
            assert leader.follower_gap == pytest.approx(state.leader_gap)
            assert state.leader_speed == leader.speed
    finally:
        world.close()


def trajectories(experiment):
    built = experiment.build()
    world = World(built, experiment.runtime)
    out = []
    try:
        states = world.reset()
        sumo_driven = [v for v, c in experiment.controllers.items() if c.drives_itself]
        while not world.done:
            commands = {
                v: c.command(Observation.from_state(states[v], built.dt))
                for v, c in experiment.controllers.items()
                if not c.drives_itself
            }
            world.step(commands, sumo_driven)
            states = world.states()
            out.append({v: (states[v].position, states[v].speed) for v in built.controllable_ids})
    finally:
        world.close()
    return out


def test_idm_controller_drives_exactly_like_sumo_idm_in_the_platoon():
    values = {"steps": 1500, "leader_start_time": 10.0}
    ours = trajectories(make_experiment("platoon", "idm", values))
    sumo = trajectories(make_experiment("platoon", "sumo", values))
    assert len(ours) == len(sumo) == 1500
    worst = max(
        abs(a[v][i] - b[v][i]) for a, b in zip(ours, sumo, strict=True) for v in a for i in (0, 1)
    )
    assert worst < 1e-6
    # and the perturbation really reached the followers
    speeds = [step["av_0"][1] for step in ours]
    assert max(speeds) - min(speeds) > 1.0


def test_same_seed_same_summary():
    values = {"steps": 800}
    first = run_direct(make_experiment("ring", "idm", values))
    second = run_direct(make_experiment("ring", "idm", values))
    for summary in (first, second):
        summary.pop("wall_s")
        summary.pop("steps_per_s")
    assert first == second
    other = run_direct(make_experiment("ring", "idm", {"steps": 800, "seed": 1}))
    assert other["controlled"] != first["controlled"]  # the seed drives the human noise


def test_traci_backend_gives_the_same_summary_as_libsumo():
    values = {"steps": 200}
    in_process = run_direct(make_experiment("ring_ramps", "idm", values))
    over_socket = run_direct(make_experiment("ring_ramps", "idm", {**values, "backend": "traci"}))
    for key in ("controlled", "vehicles", "collisions", "clipped_commands"):
        assert over_socket[key] == in_process[key]
    assert over_socket["params"]["runtime"]["backend"] == "traci"
