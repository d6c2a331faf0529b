"""The learnable task's options (issue #24), each by hand: neighbour flags, per-vehicle
termination, the follower and front reward forms, the normalised actor objective, the
absolute selection rule, the larger validation set and follower dropout. The paper's form
stays the default."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
import torch

from cf_core.vehicle_state import VehicleState
from cf_harness.env import CarFollowingEnv
from cf_harness.protocol import TEST_SEEDS, TrainingDistribution
from cf_harness.training.trainer import TrainConfig, Trainer
from cf_harness.validation import SANE_RULE, selection_key
from policies import metrics
from policies.figures import COLLISIONS, HEADWAY, SPEED, UNSAFE_TTC
from policies.inference.action_head import ActionHead
from policies.inference.observation_vector import ObservationSpec, vectorize
from policies.inference.policy import load_policy
from policies.learning.algorithms import actor_objective
from policies.learning.learner_config import LearnerConfig
from policies.learning.networks import Actor
from policies.learning.reward import RewardForm, back_terms, front_terms, reward
from policies.observation import Observation
from policies.registry import make_controller
from test_learning import make_state  # noqa: E402 (tests/ is on the path)


def observation(**kw) -> Observation:
    base: dict[str, Any] = dict(
        speed=20.0,
        leader_gap=25.2,
        leader_relative_speed=0.0,
        follower_gap=25.2,
        follower_relative_speed=0.0,
        target_speed=28.0,
        previous_accel=0.0,
        dt=0.1,
    )
    base.update(kw)
    return Observation(**base)


def test_flags_tell_a_missing_follower_from_one_at_the_sensing_edge():
    flagged = ObservationSpec(neighbour_flags=True)
    assert flagged.size == 9 and flagged.names[-2:] == ("has_leader", "has_follower")
    assert ObservationSpec(kind="unilateral", neighbour_flags=True).names[-1] == "has_leader"
    none = observation(has_follower=False, follower_gap=0.0)
    far = observation(follower_gap=250.0)
    # the paper's form: the same vector for "no follower" and "a follower 250 m back"
    paper = ObservationSpec()
    assert np.array_equal(vectorize(none, paper), vectorize(far, paper))
    # flagged: told apart, the missing one's entries 0 and its flag 0
    assert vectorize(none, flagged).tolist() == [
        20 / 30,
        0.252,
        0.0,
        0.0,
        0.0,
        28 / 30,
        0.0,
        1.0,
        0.0,
    ]
    assert vectorize(far, flagged).tolist()[3:5] == [2.5, 0.0]
    assert vectorize(far, flagged).tolist()[-1] == 1.0


def test_with_flags_a_missing_followers_command_does_not_depend_on_a_placeholder():
    torch.manual_seed(0)
    none = observation(has_follower=False, follower_gap=0.0)
    commands = {}
    for flags in (False, True):
        actor = Actor(ObservationSpec(neighbour_flags=flags).size, 1, (16, 16), 3.0)
        for sensing_range in (150.0, 250.0):
            spec = ObservationSpec(neighbour_flags=flags, sensing_range=sensing_range)
            with torch.no_grad():
                commands[flags, sensing_range] = float(
                    actor(torch.as_tensor(vectorize(none, spec), dtype=torch.float32)[None, :])[
                        0, 0
                    ]
                )
    # the paper's placeholder is the sensing edge, so the command moves with it; flagged, not
    assert commands[False, 150.0] != commands[False, 250.0]
    assert commands[True, 150.0] == commands[True, 250.0]


def test_the_free_road_rule_reads_the_leader_flag_when_there_is_one():
    spec = ObservationSpec(neighbour_flags=True)
    head = ActionHead(
        block_size=spec.size, free_road_gain=0.25, leader_flag_column=spec.names.index("has_leader")
    )
    alone = vectorize(observation(has_leader=False, leader_gap=0.0, speed=20.0), spec)
    close = vectorize(observation(leader_gap=0.0, speed=20.0), spec)  # a leader at gap 0
    out = head.accelerations(np.zeros((2, 1)), np.stack([alone, close]), np.clip, np.where)
    assert out[:, 0].tolist() == [pytest.approx(0.25 * (28.0 - 20.0)), 0.0]


def small(tmp_path, **kw) -> TrainConfig:
    return TrainConfig(
        agent="bcm_dlrl",
        scenario="platoon",
        episodes=1,
        steps=80,
        seed=3,
        out=str(tmp_path / "run"),
        warmup_steps=20,
        train_every=2,
        batch_size=16,
        eval_every=0,
        save_every=0,
        learner=LearnerConfig(hidden=(8, 8)),
        scenario_values={"num_controlled": 3, "initial_gap": 8.0},
        **kw,
    )


def test_a_flagged_policy_deploys_with_its_flags(tmp_path):
    trainer = Trainer(small(tmp_path, neighbour_flags=True))
    trainer.train()
    trainer.save_policy(tmp_path / "p.pt", None, "test")
    policy = load_policy(tmp_path / "p.pt")
    assert policy.spec.neighbour_flags and policy.spec.size == 9
    assert policy.metadata["training"]["neighbour_flags"] is True
    controller = make_controller("bcm_dlrl", {"checkpoint": str(tmp_path / "p.pt")}, 1.26)
    obs = observation(has_follower=False, follower_gap=0.0)
    expected = trainer.act(vectorize(obs, policy.spec)[None, :], explore=False)[0]
    assert controller.command(obs) == pytest.approx(expected, abs=1e-12)


def collide(env: CarFollowingEnv) -> dict:
    """Drive av_2 into a braking av_1 until they collide; the step's info."""
    env.reset(seed=0)
    for _ in range(400):
        _, _, terminated, _, info = env.step(np.array([0.0, -3.0, 3.0]))
        if terminated:
            return info
    raise AssertionError("no collision")


@pytest.mark.parametrize("per_vehicle", [False, True])
def test_a_collision_is_terminal_for_the_vehicles_involved_only_when_asked(tmp_path, per_vehicle):
    trainer = Trainer(small(tmp_path, per_vehicle_termination=per_vehicle))
    info = collide(trainer.env)
    assert info["collisions"] and info["agent_terminated"].tolist() == [False, True, True]
    rewards = info["agent_rewards"]
    assert rewards[1] < -90 and rewards[2] < -90 and rewards[0] > -10  # penalty: involved only
    observation = np.zeros((3, trainer.env.spec_.size))
    trainer.store(observation, np.zeros(3), rewards, observation, True, info["agent_terminated"])
    dones = trainer.buffer.dones[:3, 0].tolist()
    assert dones == ([0.0, 1.0, 1.0] if per_vehicle else [1.0, 1.0, 1.0])
    trainer.env.close()


def state(**kw) -> VehicleState:
    """Steady following at 20 m/s, 1.25 s behind the leader, the follower 2.5 s behind."""
    return make_state(
        **{
            "accel": 0.0,
            "leader_gap": 20.0,
            "leader_speed": 20.0,
            "follower_gap": 45.0,
            "follower_speed": 20.0,
            **kw,
        }
    )


def test_the_follower_and_front_forms_by_hand():
    mode = metrics.efficiency_mode(1.26)
    assert mode == pytest.approx(math.exp(0.4226 - 0.4365**2), abs=1e-12)
    peak = metrics.efficiency_term(mode, 1.26)
    one_sided = RewardForm(follower="one_sided", follower_weight=0.5)
    # follower 50 m (2.5 s) back: the paper pays the log-normal there, one-sided its peak
    far = state(follower_gap=45.0)
    assert back_terms(far, 1.26)[1] == pytest.approx(metrics.efficiency_term(2.5, 1.26))
    assert back_terms(far, 1.26, one_sided)[1] == pytest.approx(0.5 * peak)
    near = state(follower_gap=15.0)  # 1.0 s: below the mode, both pay the log-normal
    assert back_terms(near, 1.26, one_sided)[1] == pytest.approx(
        0.5 * metrics.efficiency_term(1.0, 1.26)
    )
    # front 5 s behind the leader: eq. 14 pays 0.0045, the tail peak x mode / 5
    tail = RewardForm(front="tail")
    gap = state(leader_gap=95.0)
    assert front_terms(gap, 1.26)[1] == pytest.approx(0.004535, abs=1e-6)
    assert front_terms(gap, 1.26, tail)[1] == pytest.approx(peak * mode / 5.0)
    assert front_terms(state(), 1.26, tail) == front_terms(state(), 1.26)  # 1.25 s: below mode
    with pytest.raises(ValueError, match="follower reward"):
        RewardForm(follower="two_sided")


def test_a_missing_follower_is_no_cliff_at_the_sensing_range():
    """Hand values at 20 m/s, 1.26 s (the one-sided term's peak 0.659 is eq. 14 at its
    mode): a follower 240 m back pays the peak, none paid 0; "beyond" pays the peak there
    too. The paper's log-normal pays ~0 for a far follower, so there it changes nothing."""
    one_sided = RewardForm(follower="one_sided")
    beyond = RewardForm(follower="one_sided", missing_follower="beyond")
    far = make_state(follower_gap=240.0, follower_speed=20.0, speed=20.0)
    none = make_state(has_follower=False, follower_id="", follower_gap=0.0, follower_speed=0.0)
    peak = metrics.efficiency_term(metrics.efficiency_mode(1.26), 1.26)
    assert round(peak, 3) == 0.659
    assert back_terms(far, 1.26, one_sided) == (0.0, pytest.approx(peak))
    assert back_terms(none, 1.26, one_sided) == (0.0, 0.0)  # the cliff
    assert back_terms(none, 1.26, beyond) == (0.0, pytest.approx(peak))
    assert back_terms(none, 0.8, beyond)[1] == pytest.approx(
        metrics.efficiency_term(metrics.efficiency_mode(0.8), 0.8)
    )
    weighted = RewardForm(follower="one_sided", follower_weight=0.5, missing_follower="beyond")
    assert back_terms(none, 1.26, weighted)[1] == pytest.approx(0.5 * peak)
    assert back_terms(none, 1.26, RewardForm(missing_follower="beyond")) == (0.0, 0.0)
    assert back_terms(far, 1.26, beyond) == back_terms(far, 1.26, one_sided)  # sensed: as before
    with pytest.raises(ValueError, match="missing follower must be one of"):
        RewardForm(missing_follower="peak")


def platoon_speeds(distribution: TrainingDistribution, episodes: int = 40) -> list[float]:
    rng = np.random.default_rng(7)
    cases = [distribution.training_case(0, episode, rng) for episode in range(episodes)]
    return [case.values["initial_speed"] for case in cases if case.scenario == "platoon"]


def test_slow_training_platoons_leave_the_validation_set_as_it_was():
    paper = TrainingDistribution(1.26)
    slow = dataclasses.replace(paper, platoon_speed_min=2.0)
    # the first training platoons' speeds as drawn before the option (main at 6cda8c1)
    assert platoon_speeds(paper)[:5] == [23.1, 10.18, 17.65, 10.76, 10.3]
    assert platoon_speeds(slow)[:5] == [22.09, 2.27, 13.73, 3.17, 2.46]
    assert all(2.0 <= v <= 25.0 for v in platoon_speeds(slow, 400))
    assert min(platoon_speeds(paper, 400)) >= 10.0
    assert slow.validation_cases(4, 4) == paper.validation_cases(4, 4)


def test_platoon_speed_min_is_an_option_with_its_range(tmp_path):
    from cf_harness.training.cli import configure, make_parser

    def config(*options: str) -> Any:
        return configure(make_parser().parse_args(["--agent", "bcm_dlrl", *options]))

    assert config().platoon_speed_min == 10.0
    slow = config("--platoon-speed-min", "2")
    assert slow.platoon_speed_min == 2.0 and slow.to_dict()["platoon_speed_min"] == 2.0
    trained = Trainer(config("--protocol", "--platoon-speed-min", "2", "--out", str(tmp_path)))
    assert trained.distribution is not None and trained.distribution.platoon_speed_min == 2.0
    for bad in ("1.5", "26"):
        with pytest.raises(ValueError, match=r"--platoon-speed-min must be in \[2, 25\] m/s"):
            config("--platoon-speed-min", bad)


def test_a_jam_gap_moves_the_slow_peak_off_the_bumper():
    mode = metrics.efficiency_mode(1.26)
    jam = RewardForm(jam_gap=2.0)
    gaps = np.linspace(0.01, 12.0, 11991)  # 1 mm apart

    def best_gap(speed: float, form: RewardForm) -> float:
        terms = [front_terms(state(speed=speed, leader_gap=g), 1.26, form)[1] for g in gaps]
        return float(gaps[int(np.argmax(terms))])

    # at 4 m/s the paper's term peaks 0.04 m behind the 5 m leader, the jam gap's at 2 m
    assert best_gap(4.0, RewardForm()) == pytest.approx(mode * 4.0 - 5.0, abs=1e-3)
    assert best_gap(4.0, jam) == pytest.approx(2.0, abs=1e-3)
    # by hand: 1 m behind at 4 m/s reads as (1 - (2 - (4 mode - 5)) + 5) / 4 s
    slow = state(speed=4.0, leader_gap=1.0, leader_speed=4.0)
    read = (1.0 - (2.0 - (4.0 * mode - 5.0)) + 5.0) / 4.0
    assert front_terms(slow, 1.26, jam)[1] == pytest.approx(metrics.efficiency_term(read, 1.26))
    # the follower's term alike: a follower 1 m back at 4 m/s
    behind = state(speed=4.0, follower_gap=1.0, follower_speed=4.0)
    assert back_terms(behind, 1.26, jam)[1] == pytest.approx(metrics.efficiency_term(read, 1.26))
    # where the target's gap exceeds s0 (20 m/s: 20.2 m) the terms are the paper's
    for gap in (5.0, 20.0, 60.0):
        fast = state(leader_gap=gap, follower_gap=gap)
        assert front_terms(fast, 1.26, jam) == front_terms(fast, 1.26)
        assert back_terms(fast, 1.26, jam) == back_terms(fast, 1.26)
    assert RewardForm(jam_gap=0.0) == RewardForm()
    with pytest.raises(ValueError, match="jam gap"):
        RewardForm(jam_gap=-1.0)


def peaks(form: RewardForm, total: float) -> list[float]:
    """Front headways where front + follower efficiency peak, ``total`` s between leader and
    follower (follower headway = total - front headway)."""
    grid = np.linspace(0.3, total - 0.3, 4001)
    value = np.array(
        [form.front_efficiency(h, 1.26) + form.follower_efficiency(total - h, 1.26) for h in grid]
    )
    return [
        float(grid[i])
        for i in range(1, len(grid) - 1)
        if value[i] > value[i - 1] and value[i] >= value[i + 1]
    ]


def test_eq_17_is_bistable_and_the_one_sided_form_is_not():
    paper = peaks(RewardForm(), 8.0)  # the numbers: 1.26 s and 6.74 s, 0.659 each
    assert len(paper) == 2 and paper[0] == pytest.approx(1.26, abs=0.01)
    assert paper[1] == pytest.approx(6.74, abs=0.01)
    for total in (3.0, 4.26, 6.0, 8.0, 12.0):
        for form in (
            RewardForm(follower="one_sided"),
            RewardForm(follower="one_sided", front="tail"),
        ):
            (only,) = peaks(form, total)
            assert only == pytest.approx(mode_or_half(total), abs=0.01)


def mode_or_half(total: float) -> float:
    return min(metrics.efficiency_mode(1.26), total / 2)


def test_the_normalised_actor_objective_does_not_scale_with_the_value():
    q = torch.tensor([[-40.0], [-60.0]])
    smooth = torch.tensor(0.1)
    actor = Actor(3, 1, (4,), 3.0)
    normalised = LearnerConfig(normalise_q=True)
    assert float(actor_objective(q, smooth, actor, None, normalised)) == pytest.approx(1.1)
    assert float(actor_objective(2 * q, smooth, actor, None, normalised)) == pytest.approx(1.1)
    assert float(actor_objective(q, smooth, actor, None, LearnerConfig())) == pytest.approx(50.1)


def figures(**kw) -> dict:
    base = {
        COLLISIONS.key: 0,
        UNSAFE_TTC.key: 0.001,
        HEADWAY.key: 1.4,
        SPEED.key: 15.0,
        "score": 0.5,
    }
    base.update(kw)
    return base


def test_the_sane_rule_needs_many_unsafe_steps_a_sane_headway_and_speed():
    reference = {UNSAFE_TTC.key: 0.00006, SPEED.key: 15.0}
    key = lambda c: selection_key(c, reference, SANE_RULE, 1.26)  # noqa: E731
    assert key(figures()) == (2, 0.5)  # 0.1 % unsafe: the reference rule would refuse
    assert selection_key(figures(), reference) == (1, 0.5)
    assert key(figures(**{UNSAFE_TTC.key: 0.006}))[0] == 1
    assert key(figures(**{HEADWAY.key: 5.8}))[0] == 1  # timid
    assert key(figures(**{HEADWAY.key: 0.6}))[0] == 1  # tailgating
    assert key(figures(**{SPEED.key: 13.0}))[0] == 1  # below 90 % of the reference's
    assert key(figures(**{COLLISIONS.key: 1}))[0] == 0


def test_a_larger_validation_set_keeps_its_first_cases_and_stays_off_the_test_seeds():
    distribution = TrainingDistribution(1.26)
    small_set, large = distribution.validation_cases(), distribution.validation_cases(6, 4)
    assert len(large) == 10 and large[:2] == small_set[:2]
    seeds = [case.values["seed"] for case in large]
    assert len(set(seeds)) == 10 and not set(seeds) & set(TEST_SEEDS)
    assert [case.scenario for case in large] == ["ring_ramps"] * 6 + ["platoon"] * 4
    with pytest.raises(ValueError, match="at most"):
        distribution.validation_cases(60, 10)


def test_the_papers_form_is_the_default():
    config = TrainConfig()
    assert (config.neighbour_flags, config.per_vehicle_termination) == (False, False)
    assert config.reward_form == RewardForm() and config.selection_rule == "reference"
    assert dataclasses.asdict(LearnerConfig())["normalise_q"] is False


def test_follower_dropout_hides_the_follower_from_observation_and_reward():
    env = CarFollowingEnv(
        "platoon", {"num_controlled": 6, "steps": 20}, neighbour_flags=True, follower_dropout=0.5
    )
    env.reset(seed=4)
    hidden = env.hidden_followers
    assert hidden and hidden != frozenset(env.ids)  # some, not all, of 6 at one half
    flag = env.spec_.names.index("has_follower")
    action = np.zeros(len(env.ids))
    observation, _, _, _, info = env.step(action)
    for row, vehicle in enumerate(env.ids):
        state = env.states[vehicle]
        sensed = env.sensed(vehicle)
        assert state.has_follower  # the follower is on the road behind every one of them
        assert observation[row, flag] == (0.0 if vehicle in hidden else 1.0)
        assert sensed.has_follower == (vehicle not in hidden)
        # a hidden follower's vehicle is rewarded as one with no follower: the front terms
        # and comfort only
        expected = reward(sensed, info["applied"][vehicle], 0.0, env.dt, env.target_headway, True)
        assert info["agent_rewards"][row] == pytest.approx(expected, abs=1e-12)
        if vehicle in hidden:
            assert expected == pytest.approx(
                reward(state, info["applied"][vehicle], 0.0, env.dt, env.target_headway, False),
                abs=1e-12,
            )
    # drawn per episode from the env's generator, and switched off by the reset option
    env.reset(seed=4)
    assert env.hidden_followers == hidden
    env.reset(seed=4, options={"follower_dropout": 0.0})
    assert env.hidden_followers == frozenset()
    env.close()
    with pytest.raises(ValueError, match="follower_dropout"):
        CarFollowingEnv("platoon", follower_dropout=1.5)


# ------------------------------------------------------------ the residual head (issue #24)

RESIDUAL_GAINS = (0.58, 0.53)  # about the tuned cfm's at 1.26 s


def residual_head(spec: ObservationSpec, bound: float = 1.0, free_road_gain: float = 0.0):
    from cf_harness.training.exploration import action_head
    from policies.inference.action_head import RESIDUAL

    class Env:  # what action_head reads of an env
        spec_, dt, target_headway = spec, 0.1, 1.26

    learner = LearnerConfig(
        residual_bound=bound, residual_gains=RESIDUAL_GAINS, free_road_gain=free_road_gain
    )
    head = action_head(learner, Env())  # type: ignore[arg-type]
    assert head.kind == RESIDUAL
    return head


@pytest.mark.parametrize("flags", [True, False], ids=["flags", "paper_form"])
def test_a_residual_heads_law_is_the_linear_cfm_and_its_correction_is_bounded(flags):
    """With the actor's output 0 the residual head commands cfm_accel with the head's gains
    (the linear law of policies/models/linear, capped by its free-road term, that term alone
    with no leader), in numpy and torch alike; any output moves it by at most the bound."""
    from policies.models.linear import LinearParameters, cfm_accel

    spec = ObservationSpec(neighbour_flags=flags)
    head = residual_head(spec)
    law = LinearParameters(gap_gain=RESIDUAL_GAINS[0], speed_gain=RESIDUAL_GAINS[1])
    cases = [
        observation(),  # on the target gap
        observation(leader_gap=12.0, leader_relative_speed=-3.0),  # closing fast: brakes
        observation(leader_gap=60.0, leader_relative_speed=1.0, target_speed=23.0),  # capped
        observation(speed=30.0, leader_gap=60.0),  # above the limit: the cap brakes
        observation(leader_gap=0.0, target_speed=24.0, has_leader=False),  # the free road
        observation(speed=5.0, leader_gap=8.0, leader_relative_speed=0.5, has_follower=False),
    ]
    rows = np.stack([vectorize(obs, spec) for obs in cases])
    expected = np.clip([cfm_accel(obs, law) for obs in cases], -3.0, 3.0)
    assert len(set(np.round(expected, 6))) == len(cases)  # the cases tell the branches apart
    zero = np.zeros((len(cases), 1))
    np.testing.assert_allclose(head.accelerations(zero, rows, np.clip, np.where)[:, 0], expected)
    as_torch = head.accelerations(
        torch.zeros(len(cases), 1, dtype=torch.float64),
        torch.as_tensor(rows),
        torch.clamp,
        torch.where,
    )
    np.testing.assert_allclose(as_torch.numpy()[:, 0], expected)
    for squashed in (1.0, -1.0, 0.3):
        moved = head.accelerations(np.full((len(cases), 1), squashed), rows, np.clip, np.where)
        step = moved[:, 0] - expected
        assert np.all(np.abs(step) <= head.residual_bound + 1e-12)
        inside = np.abs(expected + squashed) <= 3.0  # not clipped by the action bound
        np.testing.assert_allclose(step[inside], squashed * head.residual_bound)


def test_a_residual_heads_exploration_stays_within_its_bound_around_the_law():
    from cf_harness.training.exploration import Exploration

    spec = ObservationSpec(neighbour_flags=True)
    head = residual_head(spec, bound=0.5)
    config = TrainConfig(exploration="gaussian", exploration_sigma=1.0)  # noise of 3 m/s^2
    exploration = Exploration(config, head, 3)
    rows = np.stack([vectorize(observation(leader_gap=g), spec) for g in (10.0, 25.2, 40.0)])
    base = head.base_accels(rows, np.clip, np.where).reshape(3)
    rng = np.random.default_rng(0)
    explored = np.stack([exploration.perturb(base.copy(), rows, rng) for _ in range(200)])
    assert np.all(np.abs(explored - base) <= 0.5 + 1e-12)
    assert explored.std(axis=0).min() > 0.2  # it still explores


def test_a_residual_policy_trains_and_deploys_the_same_law(tmp_path):
    """A short residual run's checkpoint records its head; the deployed numpy policy and the
    controller command what the Torch actor does, and a fresh actor's output stays within
    the bound of the law."""
    from cf_harness.training.cli import configure, make_parser

    config = configure(
        make_parser().parse_args(
            [
                "--agent",
                "bcm_dlrl",
                "--scenario",
                "platoon",
                "--episodes",
                "2",
                "--steps",
                "80",
                "--seed",
                "3",
                "--eval-every",
                "0",
                "--neighbour-flags",
                "--residual-base",
                "cfm",
                "--residual-bound",
                "0.8",
                "--free-road-gain",
                "0.8",
                "--out",
                str(tmp_path / "run"),
                "-p",
                "num_controlled:=3",
            ]
        )
    )
    config = dataclasses.replace(config, warmup_steps=20, batch_size=16)
    assert config.learner.residual_gains == (0.2, 0.8)  # the paper's cfm
    trainer = Trainer(config)
    trainer.train()
    path = tmp_path / "policy.pt"
    trainer.save_policy(path, {}, "test")
    policy = load_policy(path)
    assert policy.head == trainer.head and policy.head.kind == "residual"
    assert policy.head.residual_time_headway == 1.26
    spec = policy.spec
    cases = [
        observation(leader_gap=g, leader_relative_speed=r) for g in (8, 25, 70) for r in (-2, 1)
    ]
    rows = np.stack([vectorize(obs, spec) for obs in cases])
    with torch.no_grad():
        expected = trainer.learner.actor(torch.as_tensor(rows, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(policy.act(rows), expected, atol=1e-5)
    base = policy.head.base_accels(rows, np.clip, np.where)
    assert np.all(np.abs(policy.act(rows) - base) <= 0.8 + 1e-9)
    controller = make_controller("bcm_dlrl", {"checkpoint": str(path)})
    assert controller.command(cases[0]) == pytest.approx(float(policy.act(rows[:1])[0, 0]))


@pytest.mark.parametrize(
    "options, message",
    [
        (["--residual-bound", "1"], "go together"),
        (["--residual-base", "cfm"], "go together"),
        (["--residual-base", "cfm", "--residual-bound", "4"], "at most the action bound"),
        (
            ["--residual-base", "cfm", "--residual-bound", "1", "--max-jerk", "5"],
            "two action heads",
        ),
        (
            ["--residual-base", "cfm_tuned", "--residual-bound", "1", "--target-headway", "2"],
            "no tuned cfm for 2.00 s",
        ),
    ],
)
def test_a_residual_head_is_refused_with_its_reason(options, message):
    from cf_core.parameters import ParameterError
    from cf_harness.training.cli import configure, make_parser

    with pytest.raises(ParameterError, match=message):
        configure(make_parser().parse_args(["--agent", "bcm_dlrl", *options]))


def test_the_residual_recipe_corrects_the_tuned_cfm_with_dropout():
    from cf_harness.training.cli import recipe_config
    from cf_harness.tuned import tuned_values

    config = recipe_config("residual", "bcm_dlrl", 1.26)
    tuned = tuned_values("cfm", 1.26, "learnable")
    assert tuned is not None
    assert config.learner.residual_gains == (tuned["gap_gain"], tuned["speed_gain"])
    # the tuned cfm's own T, or the target where the study did not search it
    assert config.learner.residual_time_headway == tuned.get("time_headway", 1.26)
    assert config.learner.residual_bound == 1.0 and config.follower_dropout == 0.3
    assert dataclasses.replace(
        config,
        residual_base="none",
        follower_dropout=0.0,
        learner=dataclasses.replace(
            config.learner, residual_bound=0.0, residual_gains=(0, 0), residual_time_headway=0.0
        ),
    ) == recipe_config("learnable", "bcm_dlrl", 1.26)
