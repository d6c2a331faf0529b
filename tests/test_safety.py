"""The safety shield, and property tests of models and metrics over the observation space."""
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policies import metrics
from cf_harness.experiment import make_experiment, run_direct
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
    return Observation(speed=speed, leader_gap=draw(gaps) if has_leader else 0.0,
                       leader_relative_speed=leader_dv,
                       follower_gap=draw(gaps) if has_follower else 0.0,
                       follower_relative_speed=follower_dv, target_speed=draw(st.floats(0.0, 40.0)),
                       previous_accel=draw(st.floats(-6.0, 3.0)), dt=0.1,
                       has_leader=has_leader, has_follower=has_follower,
                       leader_length=5.0 if has_leader else 0.0)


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


@pytest.mark.parametrize("model", [*CLASSICAL, *shipped_models(1.26)])
def test_shield_prevents_collisions_under_hardest_leader_braking(model):
    values = {"steps": 1200, "leader_profile": "brake", "leader_brake_decel": 6.0,
              "emergency_decel": 6.0, "leader_brake_time": 40.0}
    raw = run_direct(make_experiment("platoon", model, values))
    shielded = run_direct(make_experiment("platoon", model, {**values, "safety_shield": True}))
    assert shielded["collisions"] == 0
    assert shielded["shield_interventions"] > 0
    assert raw["shield_interventions"] == 0
