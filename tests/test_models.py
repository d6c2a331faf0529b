"""Each model against values computed by hand from its equation in the paper."""

import math
from pathlib import Path

import pytest
import yaml

from cf_core.parameters import ParameterError
from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S
from policies.models.gipps import GippsParameters, gipps_accel, safe_speed
from policies.models.idm import IDMParameters, desired_gap, idm_accel
from policies.models.linear import LinearParameters, bcm_accel, cfm_accel
from policies.observation import Observation
from policies.registry import MODELS, make_controller


def obs(**kw):
    base = dict(
        speed=20.0,
        leader_gap=30.0,
        leader_relative_speed=-2.0,
        follower_gap=25.0,
        follower_relative_speed=1.0,
        target_speed=28.0,
        previous_accel=0.0,
        dt=0.1,
        has_leader=True,
        has_follower=True,
        leader_length=5.0,
    )
    base.update(kw)
    return Observation(**base)


def test_idm_equation_8_and_9():
    p = IDMParameters(
        max_accel=3.0, comfortable_decel=2.0, time_headway=1.26, min_gap=2.0, delta=4.0
    )
    # v=20, dv = v - v_l = 2: s* = 2 + max(0, 20*1.26 + 20*2/(2*sqrt(6)))
    s_star = 2.0 + 25.2 + 40.0 / (2.0 * math.sqrt(6.0))
    assert desired_gap(20.0, 2.0, p) == pytest.approx(s_star, abs=1e-12)
    expected = 3.0 * (1.0 - (20.0 / 28.0) ** 4 - (s_star / 30.0) ** 2)
    assert idm_accel(obs(), p) == pytest.approx(expected, abs=1e-12)


def test_idm_desired_gap_never_below_jam_distance():
    p = IDMParameters()
    # leader pulling away fast: dynamic part negative -> s* = s0
    assert desired_gap(5.0, -30.0, p) == p.min_gap


def test_idm_free_road_without_leader():
    p = IDMParameters()
    value = idm_accel(obs(has_leader=False, leader_gap=0.0, leader_relative_speed=0.0), p)
    assert value == pytest.approx(3.0 * (1.0 - (20.0 / 28.0) ** 4), abs=1e-12)


def test_gipps_equation_7_safe_speed_binds():
    p = GippsParameters(max_accel=3.0, decel=3.0, leader_decel=3.0, reaction_time=1.0, min_gap=2.0)
    o = obs()  # leader at 18 m/s, gap 30
    v_safe = -3.0 + math.sqrt(9.0 + 3.0 * (2.0 * 28.0 - 20.0 + 18.0**2 / 3.0))
    assert safe_speed(o, p) == pytest.approx(v_safe, abs=1e-12)
    expected = (min(20.0 + 0.3, 28.0, v_safe) - 20.0) / 0.1
    assert gipps_accel(o, p) == pytest.approx(expected, abs=1e-9)
    assert v_safe < 20.3  # the safe speed is the binding term here


def test_gipps_free_flow_and_desired_speed():
    p = GippsParameters()
    free = obs(has_leader=False, leader_gap=0.0, leader_relative_speed=0.0)
    assert gipps_accel(free, p) == pytest.approx(3.0, abs=1e-9)  # v + a dt binds
    near_limit = obs(has_leader=False, leader_gap=0.0, leader_relative_speed=0.0, speed=27.9)
    assert gipps_accel(near_limit, p) == pytest.approx((28.0 - 27.9) / 0.1, abs=1e-9)


def test_bcm_equation_10_bilateral():
    p = LinearParameters(gap_gain=0.2, speed_gain=0.8, time_headway=1.26, respect_speed_limit=False)
    # k_d (30 - 25) + k_v ((-2) - (1)) = 1.0 - 2.4
    assert bcm_accel(obs(), p) == pytest.approx(0.2 * 5.0 + 0.8 * (-3.0), abs=1e-12)


def test_bcm_switches_to_equation_11_without_follower():
    p = LinearParameters(gap_gain=0.2, speed_gain=0.8, time_headway=1.26, respect_speed_limit=False)
    o = obs(has_follower=False, follower_gap=0.0, follower_relative_speed=0.0)
    expected = 0.2 * (30.0 - 20.0 * 1.26) + 0.8 * (-2.0)
    assert bcm_accel(o, p) == pytest.approx(expected, abs=1e-12)
    assert cfm_accel(obs(), p) == pytest.approx(expected, abs=1e-12)  # CFM ignores follower


def test_bcm_bilateral_weight_mixes_equations_10_and_11():
    base = dict(gap_gain=0.2, speed_gain=0.8, time_headway=1.26, respect_speed_limit=False)
    bilateral = 0.2 * 5.0 + 0.8 * (-3.0)  # eq. 10, as above
    unilateral = 0.2 * (30.0 - 20.0 * 1.26) + 0.8 * (-2.0)  # eq. 11
    mixed = LinearParameters(**base, bilateral_weight=0.25)
    assert bcm_accel(obs(), mixed) == pytest.approx(0.25 * bilateral + 0.75 * unilateral, abs=1e-12)
    assert bcm_accel(obs(), LinearParameters(**base, bilateral_weight=0.0)) == pytest.approx(
        cfm_accel(obs(), LinearParameters(**base)), abs=1e-12
    )
    assert cfm_accel(obs(), mixed) == cfm_accel(obs(), LinearParameters(**base))


def test_linear_models_capped_by_speed_limit():
    p = LinearParameters(gap_gain=0.2, speed_gain=0.8, time_headway=1.26)
    far = obs(leader_gap=200.0, leader_relative_speed=0.0, speed=27.0)
    assert cfm_accel(far, p) == pytest.approx(0.8 * (28.0 - 27.0), abs=1e-12)
    no_leader = obs(has_leader=False, leader_gap=0.0, leader_relative_speed=0.0)
    assert bcm_accel(no_leader, p) == pytest.approx(0.8 * 8.0, abs=1e-12)


def test_cfm_ttc_guard_brakes_only_below_its_tau():
    plain = LinearParameters(
        gap_gain=0.05, speed_gain=0.2, time_headway=0.8, respect_speed_limit=False
    )
    guarded = LinearParameters(
        gap_gain=0.05,
        speed_gain=0.2,
        time_headway=0.8,
        respect_speed_limit=False,
        ttc_guard=10.0,
        guard_gain=4.0,
    )
    # closing at 2 m/s on a 30 m gap: TTC 15 s > tau, the guard is silent
    assert cfm_accel(obs(), guarded) == cfm_accel(obs(), plain)
    # closing at 5 m/s on a 30 m gap: TTC 6 s, extra -4 * 5 * (1 - 6/10)^2 = -3.2
    fast = obs(leader_relative_speed=-5.0)
    assert cfm_accel(fast, guarded) == pytest.approx(cfm_accel(fast, plain) - 3.2, abs=1e-12)
    # leader pulling away: no TTC, no guard
    away = obs(leader_relative_speed=1.0, leader_gap=5.0)
    assert cfm_accel(away, guarded) == cfm_accel(away, plain)
    # off by default: the paper's models are unchanged
    assert LinearParameters().ttc_guard == 0.0 and LinearParameters().guard_gain == 0.0


def test_registry_binds_target_headway_and_rejects_bad_values():
    controller = make_controller("idm", target_headway=0.8)
    assert controller.parameters.time_headway == 0.8
    tuned = make_controller("idm", {"time_headway": "1.5"}, target_headway=0.8)
    assert tuned.parameters.time_headway == 1.5
    assert make_controller("sumo").drives_itself
    with pytest.raises(ParameterError, match="unknown model 'nope'"):
        make_controller("nope")
    with pytest.raises(ParameterError, match="below the minimum"):
        make_controller("idm", {"max_accel": -1.0})
    with pytest.raises(ParameterError, match="unknown parameter 'accel'"):
        make_controller("gipps", {"accel": 1.0})
    with pytest.raises(ParameterError, match="expected true or false"):
        make_controller("bcm", {"respect_speed_limit": "maybe"})
    assert set(MODELS) >= {"idm", "gipps", "bcm", "cfm", "sumo"}


BRINGUP_CONFIG = Path(__file__).resolve().parent.parent / "ros2_ws/src/cf_bringup/config"


@pytest.mark.parametrize("scenario", ["platoon", "ring", "ring_ramps"])
def test_a_bringup_params_file_targets_the_protocols_human_headway(scenario):
    """A bring-up file spells its target headway out (ros2 launch reads no Python): it is
    the protocol's human headway, so the two cannot drift apart."""
    shared = yaml.safe_load((BRINGUP_CONFIG / f"{scenario}.yaml").read_text())["/**"]
    assert shared["ros__parameters"]["target_headway"] == HUMAN_TIME_HEADWAY_S


def test_a_tuned_time_headway_is_the_one_the_model_drives_with():
    """T is the model's bumper-to-bumper headway; the target is front to front (eq. 5):
    the cfm with T = the target, in steady following at the target (gap = v H - L),
    brakes by k_d L; with T = H - L / v it holds the gap. A given T (the tuner's, issue #24)
    overrides the target's."""
    speed, target, length = 20.0, 1.26, 5.0
    steady = obs(
        leader_gap=speed * target - length,
        leader_relative_speed=0.0,
        target_speed=30.0,
        has_follower=False,
        leader_length=length,
    )
    paper = make_controller("cfm", {}, target_headway=target)
    assert paper.parameters.time_headway == target
    assert paper.command(steady) == pytest.approx(-0.2 * length)
    holding = make_controller("cfm", {"time_headway": target - length / speed}, target)
    assert holding.parameters.time_headway == pytest.approx(1.01)
    assert holding.command(steady) == pytest.approx(0.0, abs=1e-12)
