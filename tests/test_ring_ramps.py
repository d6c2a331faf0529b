"""The paper's closed loop over a simulated hour: inflow enters, humans leave, AVs stay."""

from cf_harness.experiment import make_experiment
from policies.observation import Observation
from sumo_bridge.world import World


def test_ring_ramps_hour_under_idm():
    experiment = make_experiment("ring_ramps", "idm", {"steps": 36000})
    built = experiment.build()
    world = World(built)
    entered_loop: set[str] = set()
    merged_leader_seen = False
    try:
        states = world.reset()
        assert len(states) == 10
        while not world.done:
            commands = {
                v: experiment.controllers[v].command(Observation.from_state(states[v], 0.1))
                for v in built.controllable_ids
            }
            world.step(commands)
            states = world.states()
            for vehicle_id, state in states.items():
                if vehicle_id.startswith("ramp") and state.speed_limit == 28.0:
                    entered_loop.add(vehicle_id)
            for vehicle_id in built.controllable_ids:
                leader = states[vehicle_id].leader_id
                merged_leader_seen |= leader.startswith("ramp") and leader not in entered_loop
        counters = world.counters
    finally:
        world.close()
    assert abs(len(entered_loop) - 180) <= 18
    assert counters.collisions == 0
    assert not any(v.startswith("av_") for v in counters.arrived)
    arrived_humans = [v for v in counters.arrived if not v.startswith("av_")]
    assert len(arrived_humans) >= len(entered_loop) - 10
    assert merged_leader_seen  # merging ramp vehicles are visible to the controllers
