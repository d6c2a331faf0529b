"""Metrics against values computed by hand (DESIGN.md section 6)."""

import math
import sys

import numpy as np
import pytest

from cf_core.vehicle_state import VehicleState
from policies import figures as registry, metrics
from policies.episode_metrics import EpisodeMetrics
from policies.figures import (
    CONTROLLED,
    FIGURES,
    EpisodeFigures,
    Figure,
    PooledFigures,
    StringStability,
    figure,
)


def test_time_to_collision_closing_and_not_closing():
    assert metrics.time_to_collision(20.0, 15.0, 10.0) == pytest.approx(4.0)
    assert metrics.time_to_collision(20.0, 10.0, 10.0) == math.inf
    assert metrics.time_to_collision(20.0, 9.0, 10.0) == math.inf
    assert metrics.time_to_collision(20.0, 10.0 + 4e-15, 10.0) == math.inf  # rounding noise


def test_time_headway_definition_and_low_speed():
    assert metrics.time_headway(20.0, 5.0, 20.0) == pytest.approx(1.25)
    assert metrics.time_headway(20.0, 5.0, 0.5) is None


def test_jerk_and_comfort():
    assert metrics.jerk(1.0, 0.4, 0.1) == pytest.approx(6.0)
    assert metrics.comfort_term(6.0) == pytest.approx(-36.0 / 3600.0)


def test_safety_term_equation_13():
    assert metrics.safety_term(2.0) == pytest.approx(math.log(0.5))
    assert metrics.safety_term(4.0) == 0.0
    assert metrics.safety_term(5.0) == 0.0
    assert metrics.safety_term(math.inf) == 0.0
    assert metrics.safety_term(0.0) == 0.0


def test_efficiency_term_equation_14_and_target_shift():
    h = 1.0
    expected = math.exp(-((math.log(h) - 0.4226) ** 2) / (2 * 0.4365**2)) / (
        math.sqrt(2 * math.pi) * h * 0.4365
    )
    assert metrics.efficiency_term(h) == pytest.approx(expected, abs=1e-12)
    # paper: maximum near h = 1.26 with value about 0.659
    assert metrics.efficiency_term(1.26) == pytest.approx(0.659, abs=0.002)
    mode = math.exp(metrics.lognormal_mu(0.8) - 0.4365**2)
    assert mode == pytest.approx(0.8, abs=0.002)
    assert metrics.efficiency_term(None) == 0.0


def test_string_stability_ratios():
    leader = [0.0, 2.0, 0.0, 2.0]  # amplitude sqrt(4 * 1) = 2
    first = [0.0, 1.0, 0.0, 1.0]  # 1
    second = [0.0, 1.5, 0.0, 1.5]  # 1.5
    result = metrics.string_stability([leader, first, second])
    assert result["amplification"] == pytest.approx([0.5, 0.75])
    assert result[registry.HEAD_TO_TAIL.key] == pytest.approx(0.75)
    assert result[registry.WORST_PAIRWISE.key] == pytest.approx(1.5)


def test_speed_spread_is_the_second_half_mean_of_the_speed_std_across_vehicles():
    nan = math.nan
    speeds = np.array([[9.0, 1.0], [5.0, 5.0], [4.0, 6.0], [3.0, nan], [2.0, 4.0]])
    # second half: rows 2-4, stds 1, 0 (one vehicle), 1
    assert metrics.speed_spread_mean(speeds) == pytest.approx(2 / 3)


def state(vehicle_id, step, speed, leader=True, gap=20.0, leader_speed=10.0):
    return VehicleState(
        vehicle_id=vehicle_id,
        step=step,
        time_s=step * 0.1,
        position=0.0,
        speed=speed,
        accel=0.0,
        length=5.0,
        speed_limit=30.0,
        has_leader=leader,
        leader_id="x" if leader else "",
        leader_gap=gap if leader else 0.0,
        leader_speed=leader_speed if leader else 0.0,
        leader_length=5.0 if leader else 0.0,
    )


def test_episode_metrics_by_hand():
    m = EpisodeMetrics(0.1, ["a"])
    m.add_step(0, {"a": state("a", 0, 15.0)}, {"a": 1.0})  # TTC 4, H 25/15
    m.add_step(1, {"a": state("a", 1, 12.0, gap=4.0)}, {"a": 0.5})  # TTC 2, H 9/12
    m.add_step(2, {"a": state("a", 2, 8.0)}, {"a": 0.5})  # not closing
    m.add_step(3, {"a": state("a", 3, 8.0, leader=False)}, {"a": 0.0})  # no leader
    figures = m.summary()["controlled"]
    assert figures["samples"] == 4
    assert figures[registry.HEADWAY.key] == pytest.approx((25 / 15 + 9 / 12 + 25 / 8) / 3)
    assert figures[registry.JERK.key] == pytest.approx((5.0 + 0.0 + 5.0) / 3)
    assert figures[registry.TTC_MIN.key] == pytest.approx(2.0)
    assert figures[registry.TTC_MEDIAN.key] == pytest.approx(3.0)
    assert figures[registry.UNSAFE_TTC.key] == pytest.approx(1 / 4)
    assert figures[registry.SAFETY.key] == pytest.approx(math.log(0.5) / 4)
    assert figures[registry.SPEED.key] == pytest.approx((15 + 12 + 8 + 8) / 4)


def test_the_safety_term_of_a_vanishing_ttc_is_finite():
    # hypothesis found it: a gap of 5e-324 m closing at 1 m/s made TTC / 4 underflow to 0
    assert metrics.safety_term(5e-324) == math.log(sys.float_info.min)
    assert metrics.safety_term(2.0) == math.log(0.5)


def test_the_registry_spells_each_figure_key_once():
    # the summaries' and tables' spelling on disk (results/, runs/): everything else reads it
    named = {name: v.key for name, v in vars(registry).items() if isinstance(v, Figure)}
    assert named == {
        "HEADWAY": "headway_mean_s",
        "JERK": "jerk_abs_mean",
        "TTC_MIN": "ttc_min_s",
        "TTC_P5": "ttc_p5_s",
        "TTC_MEDIAN": "ttc_median_s",
        "UNSAFE_TTC": "unsafe_ttc_share",
        "SAFETY": "safety_mean",
        "SPEED": "speed_mean",
        "COLLISIONS": "collisions",
        "HEAD_TO_TAIL": "head_to_tail",
        "WORST_PAIRWISE": "worst_pairwise",
        "SPEED_SPREAD": "speed_spread_mean",
    }
    assert registry.HEADWAY.eval_key == "eval_headway_mean_s"  # a training run's rows


def test_the_figure_registry_names_every_pooled_figure_and_reads_each_source():
    m = EpisodeMetrics(0.1, ["a"], platoon_order=["a"])
    m.add_step(0, {"a": state("a", 0, 15.0)}, {"a": 1.0})
    summary = {**m.summary(), registry.COLLISIONS.key: 2, registry.SPEED_SPREAD.key: 0.5}
    pooled = set(summary["controlled"])
    assert pooled == set(PooledFigures.__annotations__)
    assert {f.key for f in FIGURES.values() if f.source == CONTROLLED} == pooled - {"samples"}
    assert registry.COLLISIONS.value(summary) == 2.0
    assert registry.SPEED_SPREAD.value(summary) == 0.5
    assert registry.HEADWAY.value(summary) == pytest.approx(25 / 15)
    pairwise = registry.WORST_PAIRWISE
    assert pairwise.value(summary) == summary["string_stability"][pairwise.key]
    assert pairwise.value({"controlled": {}}) is None
    assert registry.UNSAFE_TTC.cell(0.00012) == "0.0001"
    assert figure(pairwise.key) is pairwise and FIGURES[pairwise.key] is pairwise
    assert all(len(f.short) <= 11 for f in FIGURES.values())  # the terminal table's width
    with pytest.raises(KeyError, match="unknown figure 'jerk'"):
        figure("jerk")


def test_the_typed_summary_has_the_registrys_keys_and_is_what_a_platoon_gives():
    """EpisodeFigures and StringStability spell the registry's string-stability keys, and a
    platoon's summary has exactly the typed keys."""
    assert {registry.HEAD_TO_TAIL.key, registry.WORST_PAIRWISE.key} == set(
        StringStability.__annotations__
    ) - {"amplification"}
    m = EpisodeMetrics(0.1, ["a", "b"], platoon_order=["a", "b"])
    for step, speed in enumerate((15.0, 16.0, 14.0, 15.0)):
        m.add_step(step, {v: state(v, step, speed) for v in "ab"}, {})
    summary = m.summary()
    assert set(summary) == set(EpisodeFigures.__annotations__)
    assert set(summary["string_stability"]) == set(StringStability.__annotations__)
    assert set(summary["vehicles"]) == {"a", "b"}
    assert set(EpisodeMetrics(0.1, ["a"]).summary()) == {"controlled", "vehicles"}
