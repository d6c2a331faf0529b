"""The learning protocol: training, validation and test are disjoint; the test suites are
stochastic where the paper's traffic is; selection and tuning follow one rule."""

import numpy as np
import pytest

from cf_harness.experiment import make_experiment, run_direct
from cf_harness.protocol import (
    TEST_SEEDS,
    TEST_SUITES,
    TRAINING_SEED_BASE,
    VALIDATION_SEEDS,
    TrainingDistribution,
    evaluation_seeds,
)
from cf_harness.reporting.tables import aggregate_over_training
from cf_harness.training.config import TrainConfig
from cf_harness.training.trainer import Trainer
from cf_harness.validation import eligible, selection_key
from policies.figures import COLLISIONS, HEADWAY, JERK, UNSAFE_TTC
from policies.learning.learner_config import LearnerConfig

HEADWAYS = (1.26, 0.8)


def test_validation_and_test_share_no_seed_and_no_setting():
    assert not set(VALIDATION_SEEDS) & set(TEST_SEEDS)
    assert min(VALIDATION_SEEDS) > max(TEST_SEEDS) and max(VALIDATION_SEEDS) < TRAINING_SEED_BASE
    test_settings = [
        {k: v for k, v in case.values.items() if k != "seed"}
        for suite in TEST_SUITES.values()
        for case in suite.cases
    ]
    for headway in HEADWAYS:
        cases = TrainingDistribution(headway).validation_cases()
        assert {c.values["seed"] for c in cases} <= set(VALIDATION_SEEDS)
        assert len({c.values["seed"] for c in cases}) == len(cases)
        assert {c.scenario for c in cases} == {"ring_ramps", "platoon"}
        for case in cases:
            assert case.values.get("leader_profile", "sine") == "sine"  # never the test's
            settings = {k: v for k, v in case.values.items() if k != "seed"}
            assert settings not in test_settings
        # the same validation set every time it is drawn
        assert cases == TrainingDistribution(headway).validation_cases()
    for suite in TEST_SUITES.values():
        for case in suite.cases:
            assert "seed" not in case.values  # the test seeds are given at evaluation
            if case.scenario == "platoon":
                assert case.values["leader_profile"] == "bangbang"


def test_training_episodes_are_randomized_and_never_a_test_or_validation_episode():
    distribution = TrainingDistribution(1.26, platoon_share=0.3)
    rng = np.random.default_rng(0)
    cases = [distribution.training_case(7, episode, rng) for episode in range(200)]
    seeds = [c.values["seed"] for c in cases]
    assert min(seeds) >= TRAINING_SEED_BASE and len(set(seeds)) == 200
    scenarios = [c.scenario for c in cases]
    assert 0.2 < scenarios.count("platoon") / 200 < 0.4
    road = [c.values for c in cases if c.scenario == "ring_ramps"]
    platoons = [c.values for c in cases if c.scenario == "platoon"]
    assert all(v["leader_profile"] == "sine" for v in platoons)
    for name in (
        "inflow_vph",
        "human_headway",
        "human_max_accel",
        "human_speed_deviation",
        "initial_gap",
        "num_controlled",
    ):
        assert len({v[name] for v in road}) > 3, name
    assert {v["num_controlled"] for v in road} == {3, 4, 5, 6, 7}
    assert {v["num_controlled"] for v in platoons} <= set(range(5, 11))
    # a centralized agent's episodes all have its joint size
    fixed = TrainingDistribution(1.26, fixed_vehicles=5)
    assert {fixed.sample(rng, 1_000_001).values["num_controlled"] for _ in range(30)} == {5}


def test_the_stochastic_test_suite_differs_by_seed_and_repeats_on_a_seed():
    case = TEST_SUITES["closed_loop"].cases[0]
    figures = []
    for seed in (0, 1, 0):
        summary = run_direct(
            make_experiment(case.scenario, "idm", {**case.values, "seed": seed, "steps": 900})
        )
        figures.append((summary["controlled"][HEADWAY.key], summary["controlled"][JERK.key]))
    assert figures[0] == figures[2]
    assert figures[0] != figures[1]
    assert evaluation_seeds(5) == TEST_SEEDS
    with pytest.raises(ValueError):
        evaluation_seeds(6)


def test_selection_prefers_eligible_then_collision_free_then_score():
    reference = {COLLISIONS.key: 0, UNSAFE_TTC.key: 0.01}
    safe = {"score": 0.9, COLLISIONS.key: 0, UNSAFE_TTC.key: 0.005}
    risky = {"score": 1.2, COLLISIONS.key: 0, UNSAFE_TTC.key: 0.02}
    crashing = {"score": 1.5, COLLISIONS.key: 1, UNSAFE_TTC.key: 0.0}
    assert eligible(safe, reference) and not eligible(risky, reference)
    assert not eligible(crashing, reference)
    assert selection_key(safe, reference) == (2, 0.9)
    assert selection_key(risky, reference) == (1, 1.2)
    assert selection_key(crashing, reference) == (0, 1.5)
    best = max([crashing, risky, safe], key=lambda c: selection_key(c, reference))
    assert best is safe
    assert max([crashing, risky], key=lambda c: selection_key(c, reference)) is risky
    assert selection_key(risky, None) == (2, 1.2)


def test_tables_give_the_spread_over_training_seeds_and_over_test_seeds():
    def summary(headway):
        return {"controlled": {HEADWAY.key: headway}, COLLISIONS.key: 0}

    # training seed 0: test seeds give 1.0 and 1.2; training seed 1: 1.4 and 1.4
    table = aggregate_over_training([[summary(1.0), summary(1.2)], [summary(1.4), summary(1.4)]])
    cell = table[HEADWAY.key]
    assert cell["mean"] == pytest.approx(1.25)  # mean of 1.1 and 1.4
    assert cell["training_std"] == pytest.approx(0.15)  # std of 1.1 and 1.4
    assert cell["std"] == pytest.approx(0.05)  # mean of 0.1 and 0.0
    assert cell["n"] == 4 and cell["training_seeds"] == 2
    single = aggregate_over_training([[summary(1.0), summary(1.2)]])[HEADWAY.key]
    assert single["training_std"] is None and single["std"] == pytest.approx(0.1)


def test_a_protocol_run_trains_on_drawn_episodes_and_selects_on_validation(tmp_path):
    config = TrainConfig(
        agent="bcm_dlrl",
        episodes=2,
        steps=150,
        seed=4,
        out=str(tmp_path),
        warmup_steps=40,
        train_every=4,
        batch_size=32,
        eval_every=2,
        save_every=0,
        protocol=True,
        platoon_share=0.5,
        validation_steps=100,
        selection_reference="idm",
        learner=LearnerConfig(hidden=(16, 16)),
    )
    trainer = Trainer(config)
    history = trainer.train()
    assert trainer.validation_cases == TrainingDistribution(1.26).validation_cases(steps=100)
    evaluations = [row for row in history if "eval_tier" in row]
    assert evaluations and all(row["eval_tier"] in (0, 1, 2) for row in evaluations)
    assert trainer.reference["model"] == "idm" and len(trainer.reference["cases"]) == 4
    assert {row["scenario"] for row in history} <= {"ring_ramps", "platoon"}
    assert (tmp_path / "best_policy.pt").exists()


def test_follower_sensitivity_of_the_linear_laws_is_their_gains():
    from policies.registry import make_controller
    from policies.sensitivity import follower_sensitivity, member_command, operating_points

    points = operating_points(1.26)
    bcm = make_controller("bcm", None, target_headway=1.26)
    figures = follower_sensitivity(bcm.command, points)
    # eq. 10 with k_d 0.2, k_v 0.8: -k_d x (50 - 15) m and +k_v x (2 - (-2)) m/s
    assert figures["gap_effect"] == pytest.approx(-7.0)
    assert figures["closing_effect"] == pytest.approx(3.2)
    cfm = make_controller("cfm", None, target_headway=1.26)
    assert follower_sensitivity(cfm.command, points) == {
        "gap_effect": 0.0,
        "gap_effect_abs": 0.0,
        "closing_effect": 0.0,
        "closing_effect_abs": 0.0,
    }
    # a joint controller where member 1 follows BCM and the others do nothing
    joint = member_command(lambda group: [0.0, bcm.command(group[1]), 0.0], 3, 1)
    assert follower_sensitivity(joint, points)["gap_effect"] == pytest.approx(-7.0)


def test_free_road_rule_commands_the_free_road_law_with_no_leader_in_numpy_and_torch():
    import torch

    from cf_harness.env import CarFollowingEnv
    from cf_harness.training.exploration import action_head
    from policies.inference.observation_vector import ObservationSpec, vectorize
    from policies.learning.networks import Actor
    from policies.observation import Observation

    env = CarFollowingEnv("platoon", {"num_controlled": 2, "steps": 10})
    head = action_head(LearnerConfig(free_road_gain=0.5), env)
    spec = ObservationSpec()
    alone = Observation(
        speed=20.0,
        leader_gap=0.0,
        leader_relative_speed=0.0,
        follower_gap=20.0,
        follower_relative_speed=0.0,
        target_speed=28.0,
        previous_accel=0.0,
        dt=0.1,
        has_leader=False,
    )
    following = Observation(
        speed=20.0,
        leader_gap=20.0,
        leader_relative_speed=-1.0,
        follower_gap=20.0,
        follower_relative_speed=0.0,
        target_speed=28.0,
        previous_accel=0.0,
        dt=0.1,
    )
    rows = np.stack([vectorize(alone, spec), vectorize(following, spec)])
    squashed = np.array([[-0.9], [-0.9]])
    # 0.5 x (28 - 20) = 4, clipped to the 3 m/s^2 action bound; the follower keeps the actor's
    assert head.accelerations(squashed, rows, np.clip, np.where).tolist() == [[3.0], [-2.7]]
    actor = Actor(7, 1, (8,), 3.0, head)
    torch_actions = actor(torch.as_tensor(rows, dtype=torch.float32)).detach().numpy()
    assert torch_actions[0, 0] == pytest.approx(3.0)
    assert abs(torch_actions[1, 0]) < 3.0
