"""The safety shield, and property tests of models and metrics over the observation space."""

import math

import pytest
from hypothesis import given, settings, strategies as st

from cf_harness.experiment import make_experiment, run_direct
from policies import metrics
from policies.models.rl import shipped_models
from policies.observation import Observation
from policies.registry import make_controller
from policies.safety import ShieldParameters, shield, stopping_slack

speeds = st.floats(0.0, 45.0)
gaps = st.floats(-5.0, 400.0)
relative = st.floats(-45.0, 45.0)


@st.composite
def observations(draw):
    speed = draw(speeds)
    has_leader, has_follower = draw(st.booleans()), draw(st.booleans())
    leader_dv = max(draw(relative), -speed) if has_leader else 0.0
    follower_dv = min(draw(relative), speed) if has_follower else 0.0
    return Observation(
        speed=speed,
        leader_gap=draw(gaps) if has_leader else 0.0,
        leader_relative_speed=leader_dv,
        follower_gap=draw(gaps) if has_follower else 0.0,
        follower_relative_speed=follower_dv,
        target_speed=draw(st.floats(0.0, 40.0)),
        previous_accel=draw(st.floats(-6.0, 3.0)),
        dt=0.1,
        has_leader=has_leader,
        has_follower=has_follower,
        leader_length=5.0 if has_leader else 0.0,
    )


CLASSICAL = ("idm", "gipps", "bcm", "cfm")


@settings(max_examples=300, deadline=None)
@given(observations())
def test_every_classical_model_gives_a_finite_command(obs):
    for name in CLASSICAL:
        value = make_controller(name).command(obs)
        assert math.isfinite(value), (name, obs)


@settings(max_examples=200, deadline=None)
@given(observations(), st.floats(-1e6, 1e6))
def test_shield_output_is_finite_bounded_and_safe_when_possible(obs, accel):
    p = ShieldParameters()
    out, active = shield(obs, accel, p)
    assert math.isfinite(out)
    if active:  # an override brakes within the emergency limit, never harder than needed
        assert -p.emergency_decel <= out <= max(accel, p.accel_min)
    if active and obs.has_leader and stopping_slack(obs, -p.emergency_decel, p) >= 0.0:
        assert stopping_slack(obs, out, p) >= -1e-6
    if not active:
        assert out == accel


@settings(max_examples=300, deadline=None)
@given(st.floats(-10.0, 500.0), speeds, speeds, st.floats(0.0, 20.0))
def test_metrics_never_raise_and_stay_in_range(gap, speed, leader_speed, length):
    ttc = metrics.time_to_collision(gap, speed, leader_speed)
    assert ttc >= 0.0
    assert metrics.safety_term(ttc) <= 0.0
    headway = metrics.time_headway(gap, length, speed)
    value = metrics.efficiency_term(headway)
    assert 0.0 <= value < 1.0
    assert metrics.comfort_term(metrics.jerk(3.0, -3.0, 0.1)) == pytest.approx(-1.0)


# The premise of the shield tests: a leader braking at the simulated vehicles' physical
# limit (SUMO's emergencyDecel of the human and leader types, 9 m/s^2, written here by hand)
# from 30 m/s, 20 s into the run; three controlled followers.
HARD_BRAKING = {
    "steps": 350,
    "num_controlled": 3,
    "initial_speed": 30.0,
    "leader_profile": "brake",
    "leader_brake_time": 20.0,
    "leader_brake_decel": 9.0,
}
# every model a controller node can run; ``sumo`` (SUMO's own model) is not ours to filter
SHIELDED_MODELS = [
    (headway, model) for headway in (1.26, 0.8) for model in (*CLASSICAL, *shipped_models(headway))
]


@pytest.mark.parametrize("headway, model", SHIELDED_MODELS)
def test_shield_prevents_collisions_behind_a_leader_braking_at_the_physical_limit(headway, model):
    values = {**HARD_BRAKING, "target_headway": headway}
    raw = run_direct(make_experiment("platoon", model, values))
    assert raw["collisions"] >= 1  # the premise: unshielded, the actuator limit is too weak
    shielded = run_direct(make_experiment("platoon", model, {**values, "safety_shield": True}))
    assert shielded["collisions"] == 0
    assert shielded["shield_interventions"] > 0


def test_the_shield_assumes_the_physical_limit_by_default_and_warns_when_a_leader_exceeds_it():
    from cf_harness.settings import run_settings, shield_assumption_warning

    settings = run_settings(
        "platoon", {"safety_shield": True, "leader_profile": "brake", "leader_brake_decel": 12.0}
    )
    assert settings.control.leader_max_decel == 9.0
    assert settings.control.emergency_decel == 6.0  # the ego's guarantee, a separate value
    built = make_experiment("platoon", "idm", settings.values()).build()
    assert shield_assumption_warning(built, settings.control) == (
        "safety shield: a leader in platoon can brake at 12 m/s^2, harder than the shield "
        "assumes (leader_max_decel 9 m/s^2); its no-collision guarantee does not hold"
    )
    calm = make_experiment("platoon", "idm", {**settings.values(), "leader_brake_decel": 9.0})
    assert shield_assumption_warning(calm.build(), calm.control) is None
    unshielded = make_experiment("platoon", "idm", {**settings.values(), "safety_shield": False})
    assert shield_assumption_warning(unshielded.build(), unshielded.control) is None
    with pytest.warns(UserWarning, match="leader_max_decel 9 m/s"):
        run_direct(make_experiment("platoon", "idm", {**settings.values(), "steps": 5}))
