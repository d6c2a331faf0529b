"""Learning: environment contract, reward terms, reproducible training, checkpoints."""

import dataclasses
import math
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from cf_core.parameters import ParameterError
from cf_core.vehicle_state import VehicleState
from cf_harness.env import CarFollowingEnv
from cf_harness.training import warm_start
from cf_harness.training.trainer import TrainConfig, Trainer
from policies.figures import COLLISIONS, JERK, UNSAFE_TTC
from policies.inference.policy import load_policy
from policies.learning.algorithms import imitation_penalty, smoothness_penalty
from policies.learning.learner_config import LearnerConfig
from policies.learning.networks import Actor
from policies.learning.reward import ComfortShaping, back_terms, front_terms, reward
from policies.observation import Observation
from policies.registry import make_controller


def test_environment_passes_the_gymnasium_checker():
    from gymnasium.utils.env_checker import check_env

    env = CarFollowingEnv("ring_ramps", {"steps": 100})
    try:
        check_env(env, skip_render_check=True)
        observation, info = env.reset(seed=3)
        assert observation.shape == (5, 7)
        _, total, terminated, truncated, info = env.step(np.zeros(5))
        assert info["agent_rewards"].shape == (5,)
        assert total == pytest.approx(info["agent_rewards"].sum())
    finally:
        env.close()
    unilateral = CarFollowingEnv(
        "platoon",
        {"steps": 50, "num_controlled": 3},
        observation="unilateral",
        bilateral_reward=False,
    )
    try:
        assert unilateral.reset(seed=0)[0].shape == (3, 5)
    finally:
        unilateral.close()


def make_state(**kw):
    base = dict(
        vehicle_id="a",
        step=1,
        time_s=0.1,
        position=0.0,
        speed=20.0,
        accel=0.5,
        length=5.0,
        speed_limit=28.0,
        has_leader=True,
        leader_id="l",
        leader_gap=30.0,
        leader_speed=15.0,
        leader_length=5.0,
        has_follower=True,
        follower_id="f",
        follower_gap=12.0,
        follower_speed=24.0,
    )
    base.update(kw)
    return VehicleState(**base)


def test_reward_terms_by_hand():
    state = make_state()
    # front: TTC = 30 / 5 = 6 (> 4: no penalty); H = 35 / 20 = 1.75
    safety, efficiency = front_terms(state, 1.26)
    assert safety == 0.0
    assert efficiency == pytest.approx(
        math.exp(-((math.log(1.75) - 0.4226) ** 2) / (2 * 0.4365**2))
        / (math.sqrt(2 * math.pi) * 1.75 * 0.4365),
        abs=1e-12,
    )
    # back: follower closes at 4 m/s over 12 m: TTC 3 -> ln(3/4); its H = (12 + 5) / 24
    back_safety, back_efficiency = back_terms(state, 1.26)
    assert back_safety == pytest.approx(math.log(0.75), abs=1e-12)
    # eq. 14 at the follower's headway h = 17/24, the paper's mu and sigma (target 1.26 s)
    h = 17 / 24
    assert back_efficiency == pytest.approx(
        math.exp(-((math.log(h) - 0.4226) ** 2) / (2 * 0.4365**2))
        / (math.sqrt(2 * math.pi) * h * 0.4365),
        abs=1e-12,
    )
    jerk = (1.1 - 0.5) / 0.1
    comfort = -(jerk**2) / 3600
    assert reward(state, 1.1, 0.5, 0.1, 1.26, bilateral=False) == pytest.approx(
        efficiency + comfort, abs=1e-12
    )
    assert reward(state, 1.1, 0.5, 0.1, 1.26, bilateral=True) == pytest.approx(
        efficiency + back_safety + back_efficiency + comfort, abs=1e-12
    )
    shaped = ComfortShaping(comfort_weight=40.0, jerk_penalty=0.02)
    assert reward(state, 1.1, 0.5, 0.1, 1.26, bilateral=False, comfort=shaped) == pytest.approx(
        efficiency + 40.0 * comfort - 0.02 * 6.0, abs=1e-12
    )  # comfort only
    lonely = make_state(has_leader=False, has_follower=False)
    assert reward(lonely, 0.5, 0.5, 0.1, 1.26, bilateral=True) == 0.0


def small_config(tmp_path, agent="bcm_dlrl", algo="td3", name="run"):
    return TrainConfig(
        agent=agent,
        algo=algo,
        scenario="platoon",
        episodes=2,
        steps=120,
        seed=5,
        out=str(tmp_path / name),
        warmup_steps=40,
        train_every=2,
        batch_size=32,
        eval_every=0,
        save_every=1,
        learner=LearnerConfig(hidden=(16, 16)),
        scenario_values={"num_controlled": 3, "leader_start_time": 2.0},
    )


def _strip(rows: list[dict]) -> list[dict]:
    """Training history rows without their wall times (which differ run to run)."""
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


@pytest.mark.parametrize(
    "agent, algo", [("bcm_dlrl", "td3"), ("bcm_clrl", "ddpg"), ("cfm_clrl", "td3")]
)
def test_seeded_training_is_reproducible(tmp_path, agent, algo):
    first = Trainer(small_config(tmp_path, agent, algo, "a")).train()
    second = Trainer(small_config(tmp_path, agent, algo, "b")).train()
    assert _strip(first) == _strip(second)
    assert first[-1]["updates"] > 0
    assert (tmp_path / "a" / "log.csv").read_text().count("\n") == 3


def test_training_mixed_with_random_sine_platoons_is_reproducible(tmp_path):
    def config(name):
        return TrainConfig(
            agent="bcm_dlrl",
            algo="td3",
            scenario="ring",
            episodes=4,
            steps=60,
            seed=3,
            out=str(tmp_path / name),
            warmup_steps=40,
            train_every=2,
            batch_size=32,
            eval_every=0,
            save_every=0,
            learner=LearnerConfig(hidden=(16, 16)),
            platoon_share=0.5,
        )

    first = Trainer(config("a")).train()
    second = Trainer(config("b")).train()
    assert _strip(first) == _strip(second)
    assert {row["scenario"] for row in first} == {"ring", "platoon"}
    # A centralized agent trains on a platoon of as many followers as its joint observation.
    central = Trainer(
        TrainConfig(
            **{
                **config("c").__dict__,
                "agent": "bcm_clrl",
                "scenario_values": {"num_controlled": 3},
            }
        )
    )
    assert central.agents == 3 and central.platoon.parameters.num_controlled == 3
    assert {row["scenario"] for row in central.train()} == {"ring", "platoon"}
    # Checkpoint selection scores both kinds of driving: the road and a fixed sine platoon.
    trainer = Trainer(config("d"))
    row = trainer.evaluate()
    assert row["eval_return"] == pytest.approx(
        (row["eval_road_return"] + row["eval_platoon_return"]) / 2.0, abs=1e-12
    )
    assert row["eval_road_return"] != row["eval_platoon_return"]
    leader = trainer.platoon.world.scenario.leader_profile
    assert (leader.kind, leader.period, leader.amplitude) == ("sine", 12.0, 3.0)
    trainer.env.close()
    trainer.platoon.close()
    # The platoon takes the training scenario's step and vehicle physics, not its layout.
    values = {"dt": 0.2, "accel_min": -2.5, "num_vehicles": 12}
    shared = Trainer(TrainConfig(**{**config("e").__dict__, "scenario_values": values}))
    assert (shared.env.dt, shared.platoon.dt) == (0.2, 0.2)
    assert shared.platoon.parameters.accel_min == -2.5
    assert shared.platoon.parameters.num_controlled == 10  # the platoon's own size
    shared.env.close()
    shared.platoon.close()


def test_reset_option_replaces_the_leader_profile_for_one_episode():
    import dataclasses

    env = CarFollowingEnv("platoon", {"steps": 50, "num_controlled": 2})
    sine = dataclasses.replace(
        env.built.leader_profile, kind="sine", period=8.0, amplitude=3.0, start_time=0.0
    )
    env.reset(seed=0, options={"leader_profile": sine})
    for _ in range(20):
        env.step(np.zeros(2))
    leader = env.world.states()["leader"]
    assert leader.speed == pytest.approx(sine.speed(2.0), abs=1e-6)
    assert abs(leader.speed - 20.0) > 1.0  # the default bang-bang starts only at 30 s
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.zeros(2))
    assert env.world.states()["leader"].speed == pytest.approx(20.0, abs=1e-6)
    env.close()
    ring = CarFollowingEnv("ring", {"steps": 10})
    with pytest.raises(ValueError, match="no scripted leader"):
        ring.reset(options={"leader_profile": sine})
    ring.close()


def test_the_selection_score_drives_the_deployed_policy(tmp_path):
    trainer = Trainer(small_config(tmp_path))
    trainer.train()
    score = trainer.evaluate()["eval_return"]
    # the same episode driven by hand with the deployed (float64) policy gives it exactly ...
    policy = trainer.current_policy()
    config = trainer.config
    env = CarFollowingEnv(
        "platoon", {"steps": config.steps, "target_headway": 1.26, **config.scenario_values}
    )

    def drive(act) -> float:
        observation, _ = env.reset(seed=config.seed)
        total = 0.0
        while True:
            observation, _, terminated, truncated, info = env.step(act(observation))
            total += float(info["agent_rewards"].mean())
            if terminated or truncated:
                return total / config.steps

    assert drive(lambda o: policy.act(o)[:, 0]) == score
    # ... as the trainer acts (numpy on the live weights: training drives like deployment)
    assert drive(lambda o: trainer.act(o, explore=False)) == score
    # ... which the float32 Torch actor does not: the two differ by ~1e-6 m/s^2
    with torch.no_grad():

        def torch_actor(o):
            actor = trainer.learner.actor(torch.as_tensor(o, dtype=torch.float32))
            return actor.numpy()[:, 0].astype(np.float64)

        assert drive(torch_actor) != score
    env.close()


def test_every_evaluated_actor_is_kept_and_the_best_is_one_of_them(tmp_path):
    config = TrainConfig(**{**small_config(tmp_path).__dict__, "eval_every": 1})
    trainer = Trainer(config)
    rows = trainer.train()
    folder = tmp_path / "run" / "evaluated"
    assert sorted(p.name for p in folder.glob("*.pt")) == [
        f"episode_{row['episode']}.pt" for row in rows
    ]
    best = torch.load(tmp_path / "run" / "best_policy.pt", weights_only=True)
    kept = torch.load(folder / f"episode_{trainer.best_episode}.pt", weights_only=True)
    assert all(torch.equal(best[k], kept[k]) for k in best)
    assert (
        load_policy(folder / "episode_1.pt").metadata["evaluation"]["eval_return"]
        == rows[0]["eval_return"]
    )


def test_checkpoint_round_trip_and_registry(tmp_path):
    trainer = Trainer(small_config(tmp_path))
    trainer.train()
    path = tmp_path / "policy.pt"
    trainer.save_policy(path, {"eval_collisions": 0}, "test")
    policy = load_policy(path)
    assert policy.metadata["agent"]["name"] == "bcm_dlrl"
    assert policy.metadata["observation"]["size"] == 7
    vectors = np.random.default_rng(0).normal(size=(4, 7))
    with torch.no_grad():
        expected = trainer.learner.actor(torch.as_tensor(vectors, dtype=torch.float32)).numpy()
    assert np.allclose(policy.act(vectors), expected, atol=1e-5)
    controller = make_controller("bcm_dlrl", {"checkpoint": str(path)})
    obs = Observation(
        speed=20.0,
        leader_gap=30.0,
        leader_relative_speed=-1.0,
        follower_gap=25.0,
        follower_relative_speed=0.5,
        target_speed=28.0,
        previous_accel=0.2,
        dt=0.1,
    )
    value = controller.command(obs)
    assert math.isfinite(value) and abs(value) <= 3.0
    with pytest.raises(ParameterError, match="is a bcm_dlrl policy, not bcm_clrl"):
        make_controller("bcm_clrl", {"checkpoint": str(path)})
    with pytest.warns(
        UserWarning, match="trained for target headway 1.26 s; this scenario's is 0.80 s"
    ):
        make_controller("bcm_dlrl", {"checkpoint": str(path)}, target_headway=0.8)


@pytest.mark.parametrize("agent, size", [("bcm_dlrl_eq16", 7), ("cfm_dlrl_eq17", 5)])
def test_an_ablation_cell_trains_and_drives_as_its_registered_controller(tmp_path, agent, size):
    """The 2 x 2 ablation's new cells train, save and drive like any learned agent; the
    reward-only cell's command ignores the follower (it has no follower input)."""
    trainer = Trainer(small_config(tmp_path, agent))
    trainer.train()
    path = tmp_path / "policy.pt"
    trainer.save_policy(path, {"eval_collisions": 0}, "test")
    policy = load_policy(path)
    assert policy.metadata["agent"]["name"] == agent
    assert policy.metadata["observation"]["size"] == size
    controller = make_controller(agent, {"checkpoint": str(path)})
    near, far = (
        Observation(
            speed=20.0,
            leader_gap=30.0,
            leader_relative_speed=-1.0,
            follower_gap=gap,
            follower_relative_speed=0.5,
            target_speed=28.0,
            previous_accel=0.2,
            dt=0.1,
        )
        for gap in (10.0, 120.0)
    )
    commands = controller.command(near), controller.command(far)
    assert all(math.isfinite(c) and abs(c) <= 3.0 for c in commands)
    assert (commands[0] == commands[1]) is (size == 5)


def test_every_committed_checkpoint_loads_and_says_how_it_was_made():
    """Each file in policies/checkpoints loads safely and records its command and commit;
    the registry's default for (agent, T) is <agent>_h<T>.pt, never another file."""
    from policies.models.rl import CHECKPOINT_DIR, LEARNED_MODELS, RLParameters, resolve_policy

    files = sorted(CHECKPOINT_DIR.rglob("*.pt"))  # the training seeds' (seeds/) included
    assert len(files) >= 6
    for path in files:
        metadata = load_policy(path).metadata
        assert metadata["agent"]["name"] in LEARNED_MODELS, path.name
        assert metadata["command"].startswith("scripts/train.py "), path.name
        assert len(metadata["git_commit"]) == 40, path.name
        assert f"--target-headway {metadata['target_headway']}" in metadata["command"], path.name
    # the paper's three agents have defaults; the cfm_dlrl ablation only training seeds
    assert not list(CHECKPOINT_DIR.glob("cfm_dlrl_h*.pt"))
    for agent in ("cfm_clrl", "bcm_clrl", "bcm_dlrl"):
        for headway in (0.8, 1.26):
            chosen = resolve_policy(agent, RLParameters(time_headway=headway))
            assert chosen.metadata["target_headway"] == headway
            # the default centralized agents are the paper's recipe, trained without a warm
            # start; the warm-started ones are opt-in (docs/LEARNING_LOG.md says why)
            assert "--imitate" not in chosen.metadata["command"] or agent == "bcm_dlrl"


def test_resume_continues_the_same_run(tmp_path):
    config = small_config(tmp_path, name="straight")
    straight = Trainer(TrainConfig(**{**config.__dict__, "episodes": 3})).train()
    resumed_config = TrainConfig(
        **{**config.__dict__, "episodes": 2, "out": str(tmp_path / "resumed")}
    )
    Trainer(resumed_config).train()
    continued = Trainer(TrainConfig(**{**resumed_config.__dict__, "episodes": 3}))
    assert continued.load_resume() and continued.episode == 2
    rows = continued.train()
    strip = lambda r: {k: v for k, v in r.items() if k != "wall_s"}  # noqa: E731
    assert strip(rows[-1]) == strip(straight[-1])


def test_smoothness_penalty_by_hand():
    actor = Actor(2, 1, (4,), 3.0)
    with torch.no_grad():
        for parameter in actor.parameters():
            parameter.zero_()
    s = torch.zeros((3, 2))
    off = LearnerConfig(max_action=3.0)
    assert smoothness_penalty(actor, s, s + 1.0, off).item() == 0.0
    on = LearnerConfig(max_action=3.0, temporal_smoothness=1.0, spatial_smoothness=0.0)
    assert smoothness_penalty(actor, s, s + 1.0, on).item() == 0.0  # a constant actor is smooth
    torch.manual_seed(0)
    varied = Actor(2, 1, (8,), 3.0)
    with torch.no_grad():
        expected = (varied(s) - varied(s + 1.0)).abs().mean().item() / 3.0
    penalty = smoothness_penalty(varied, s, s + 1.0, on)
    assert penalty.item() == pytest.approx(expected, rel=1e-6) and penalty.item() > 0
    penalty.backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in varied.parameters())


def test_jacobian_smoothness_is_the_squared_gain_by_finite_differences():
    torch.manual_seed(1)
    actor = Actor(3, 1, (8,), 3.0).double()
    s = torch.randn((4, 3), dtype=torch.float64)
    config = LearnerConfig(max_action=3.0, jacobian_smoothness=2.0)
    step = 1e-6
    with torch.no_grad():
        gains = torch.stack(
            [
                (
                    actor(s + step * torch.eye(3, dtype=torch.float64)[i])
                    - actor(s - step * torch.eye(3, dtype=torch.float64)[i])
                )[:, 0]
                / (2 * step)
                for i in range(3)
            ],
            dim=1,
        )
    expected = 2.0 * gains.pow(2).sum(dim=1).mean().item() / 9.0
    penalty = smoothness_penalty(actor, s, s, config)
    assert expected > 0 and penalty.item() == pytest.approx(expected, rel=1e-5)
    penalty.backward()  # differentiable in the weights: it can train the actor
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.parameters())


def test_a_run_initialised_from_another_starts_from_its_networks(tmp_path):
    first = Trainer(small_config(tmp_path, name="first"))
    first.train()
    selected = {k: v + 0.5 for k, v in first.learner.actor.state_dict().items()}
    torch.save(selected, tmp_path / "first" / "best_policy.pt")  # differs from the last actor
    config = TrainConfig(
        **{**small_config(tmp_path, name="second").__dict__, "init_from": str(tmp_path / "first")}
    )
    config = TrainConfig(
        **{
            **config.__dict__,
            "learner": LearnerConfig(**{**config.learner.__dict__, "actor_lr": 3e-5}),
            "init_replay": True,
        }
    )
    second = Trainer(config)
    second.initialise_from(tmp_path / "first")
    for name, tensor in second.learner.actor.state_dict().items():
        assert torch.equal(tensor, selected[name])  # the evaluation-selected actor
    for a, b in zip(
        first.learner.critic_1.parameters(), second.learner.critic_1.parameters(), strict=True
    ):
        assert torch.equal(a, b)
    assert [g["lr"] for g in second.learner.actor_optimizer.param_groups] == [3e-5]
    assert second.initialised_from["actor"] == "best_policy.pt"
    assert second.buffer.size == first.buffer.size > 0  # the critics' data came along
    assert np.array_equal(
        second.buffer.rewards[: first.buffer.size], first.buffer.rewards[: first.buffer.size]
    )
    assert second.episode == 0 and second.initialised_from["run"] == str(tmp_path / "first")
    assert second.metadata(None, "x")["initialised_from"]["env_steps"] == first.env_steps
    with pytest.raises(ValueError, match="cannot initialise from"):
        second.initialise_from(tmp_path / "missing")


def test_a_replay_taken_over_is_reshaped_to_this_runs_comfort_terms(tmp_path):
    first = Trainer(small_config(tmp_path, name="first"))
    first.train()
    config = TrainConfig(
        **{
            **small_config(tmp_path, name="second").__dict__,
            "init_from": str(tmp_path / "first"),
            "init_replay": True,
            "comfort_weight": 40.0,
            "jerk_penalty": 0.05,
        }
    )
    second = Trainer(config)
    second.initialise_from(tmp_path / "first")
    assert second.initialised_from["replay_comfort"] == {"comfort_weight": 1.0, "jerk_penalty": 0.0}
    # Replay the first run's stored actions through an environment with the new comfort terms:
    # its rewards are what the second run's buffer must now hold, row for row.
    values = {
        "steps": config.steps,
        "target_headway": config.target_headway,
        **config.scenario_values,
    }
    env = CarFollowingEnv("platoon", values, comfort=ComfortShaping(40.0, 0.05))
    n, row, expected = len(env.ids), 0, []
    for episode in range(first.episode):
        env.reset(seed=config.seed * 100_003 + episode)
        while row < first.buffer.size:
            action = first.buffer.actions[row : row + n, 0].astype(np.float64)
            _, _, terminated, truncated, info = env.step(action)
            expected.extend(info["agent_rewards"])
            row += n
            if terminated or truncated:
                break
    env.close()
    assert row == first.buffer.size
    expected = np.asarray(expected)
    stored = first.buffer.rewards[:row, 0].astype(np.float64)
    assert np.max(np.abs(expected - stored)) > 1e-3  # the weight changes the rewards ...
    np.testing.assert_allclose(second.buffer.rewards[:row, 0], expected, rtol=1e-5, atol=1e-5)


class Malicious:
    def __reduce__(self):
        return (print, ("code ran",))


@pytest.mark.parametrize("content", [b"not a checkpoint", "pickle", "tensor"])
def test_non_checkpoint_files_are_refused(tmp_path, content):
    path = tmp_path / "bad.pt"
    if content == "pickle":
        path.write_bytes(pickle.dumps({"body.0.weight": Malicious()}))
    elif content == "tensor":
        torch.save({"weights": torch.zeros(3)}, path)
    else:
        path.write_bytes(content)
    with pytest.raises(ParameterError, match="bad.pt"):
        make_controller("bcm_dlrl", {"checkpoint": str(path)})
    with pytest.raises(ParameterError, match="does not exist"):
        make_controller("bcm_dlrl", {"checkpoint": str(tmp_path / "missing.pt")})


class WritesAFile:
    """Unpickled, it would create ``path`` (what a hostile checkpoint could do)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_loading_a_hostile_checkpoint_runs_no_code(tmp_path):
    """A real torch file whose tensors hide a pickled call: refused, and the call never ran
    (without ``weights_only=True`` the loader would create the marker file)."""
    marker = tmp_path / "code_ran"
    path = tmp_path / "hostile.pt"
    torch.save({"body.0.weight": WritesAFile(marker), "action_scale": torch.tensor(3.0)}, path)
    (tmp_path / "hostile.json").write_text('{"format": "cf-stack-policy/1"}')
    with pytest.raises(ParameterError, match="cannot be loaded safely"):
        make_controller("bcm_dlrl", {"checkpoint": str(path)})
    assert not marker.exists()


def jerk_config(tmp_path, name, max_jerk=5.0, agent="bcm_dlrl"):
    config = small_config(tmp_path, agent=agent, name=name)
    return TrainConfig(
        **{
            **config.__dict__,
            "learner": LearnerConfig(**{**config.learner.__dict__, "max_jerk": max_jerk}),
        }
    )


def test_the_jerk_head_bounds_the_change_of_acceleration_in_training_and_deployment(tmp_path):
    trainer = Trainer(jerk_config(tmp_path, "jerk"))
    trainer.train()
    with torch.no_grad():  # saturate the tanh so the bound, not the network, decides
        trainer.learner.actor.body[-1].weight.mul_(1e3)
    path = tmp_path / "jerk.pt"
    trainer.save_policy(path, {}, "test")
    policy = load_policy(path)
    assert policy.metadata["action"]["kind"] == "jerk"
    vectors = np.random.default_rng(1).normal(size=(64, 7))
    vectors[:, 6] = np.random.default_rng(2).uniform(-0.8, 0.8, size=64)  # a_prev / 3
    actions = policy.act(vectors)[:, 0]
    previous = vectors[:, 6] * 3.0
    change = np.abs(actions - previous)
    assert change.max() <= 5.0 * 0.1 + 1e-12  # max_jerk x dt
    assert change.min() > 0.49  # saturated: the bound is reached
    with torch.no_grad():
        body = trainer.learner.actor.body(torch.as_tensor(vectors, dtype=torch.float32))
        torch_actions = trainer.learner.actor(torch.as_tensor(vectors, dtype=torch.float32))
    by_hand = np.clip(previous + 0.5 * np.tanh(body.numpy()[:, 0].astype(np.float64)), -3, 3)
    assert np.allclose(actions, by_hand, atol=1e-5)
    assert np.allclose(actions, torch_actions.numpy()[:, 0], atol=1e-5)
    near_bound = vectors.copy()
    near_bound[:, 6] = 0.95  # a_prev 2.85: a step up is clipped to 3
    assert np.all(np.abs(policy.act(near_bound)) <= 3.0)
    # exploration stays inside the bound too
    observation, _ = trainer.env.reset(seed=3)
    explored = trainer.act(observation, explore=True)
    assert np.all(np.abs(explored - observation[:, 6] * 3.0) <= 0.5 + 1e-12)
    # a centralized agent: each vehicle's share of the joint action from its own a_prev
    central = Trainer(jerk_config(tmp_path, "central", agent="bcm_clrl"))
    observation, _ = central.env.reset(seed=3)
    observation[:, 6] = [0.5, -0.5, 0.0]
    for explore in (False, True):
        joint = central.act(observation, explore=explore)
        assert joint.shape == (3,)
        assert np.all(np.abs(joint - observation[:, 6] * 3.0) <= 0.5 + 1e-12)
    central.env.close()


def test_a_checkpoint_without_an_action_head_record_is_the_papers_acceleration_output(tmp_path):
    import json
    import shutil

    shutil.copy("policies/checkpoints/bcm_dlrl_h1.26.pt", tmp_path / "old.pt")
    metadata = json.loads(Path("policies/checkpoints/bcm_dlrl_h1.26.json").read_text())
    metadata["action"] = {"low": -3.0, "high": 3.0, "unit": "m/s^2"}  # as before the heads
    (tmp_path / "old.json").write_text(json.dumps(metadata))
    policy = load_policy(tmp_path / "old.pt")
    assert policy.head.kind == "acceleration" and policy.head.max_action == 3.0
    state = torch.load(tmp_path / "old.pt", weights_only=True)
    actor = Actor(7, 1, [state["body.0.weight"].shape[0], state["body.3.weight"].shape[0]], 3.0)
    actor.load_state_dict(state)
    vectors = np.random.default_rng(4).normal(size=(8, 7))
    with torch.no_grad():
        scaled = 3.0 * torch.tanh(actor.body(torch.as_tensor(vectors, dtype=torch.float32)))
    assert np.allclose(policy.act(vectors), scaled.numpy(), atol=1e-5)


def test_a_run_is_not_initialised_from_an_actor_with_another_action_head(tmp_path):
    source = Trainer(jerk_config(tmp_path, "source"))
    source.train()
    source.save_policy(tmp_path / "source" / "policy.pt", {}, "test")
    target = Trainer(jerk_config(tmp_path, "target", max_jerk=0.0))
    with pytest.raises(ValueError, match="max_jerk is 5.0, this run's 0.0"):
        target.initialise_from(tmp_path / "source")


def test_a_run_is_not_initialised_from_an_actor_with_a_residual_head(tmp_path):
    config = small_config(tmp_path, name="source")
    residual = dataclasses.replace(config.learner, residual_bound=0.5, residual_gains=(0.2, 0.8))
    source = Trainer(dataclasses.replace(config, learner=residual, episodes=1))
    source.train()
    source.save_policy(tmp_path / "source" / "policy.pt", {}, "test")
    target = Trainer(small_config(tmp_path, name="target"))
    with pytest.raises(ValueError, match="residual_bound is 0.5, this run's 0.0"):
        target.initialise_from(tmp_path / "source")


def imitation_config(tmp_path, name, agent="bcm_dlrl"):
    from policies.learning.imitation import ImitationConfig

    config = small_config(tmp_path, agent=agent, name=name)
    return TrainConfig(
        **{
            **config.__dict__,
            "episodes": 4,
            "imitation": ImitationConfig(
                model="cfm",
                parameters={"gap_gain": "0.05", "speed_gain": "0.3"},
                episodes=2,
                epochs=60,
                critic_updates=20,
            ),
            "learner": LearnerConfig(**{**config.learner.__dict__, "imitation_weight": 0.4}),
        }
    )


def test_imitation_clones_the_demonstrator_and_seeds_the_replay(tmp_path):
    trainer = Trainer(imitation_config(tmp_path, "imitate"))
    record = trainer.imitate()
    vehicles = len(trainer.env.ids)
    assert record["demonstration_steps"] == trainer.env_steps == 2 * 120
    assert trainer.buffer.size == record["transitions"] == 2 * 120 * vehicles
    assert record["demonstrator_parameters"]["time_headway"] == 1.26  # the target headway
    assert "eval_return" in record["clone_evaluation"]
    assert trainer.metadata(None, "x")["imitation"]["model"] == "cfm"
    # on fresh states of another episode the clone commands what the demonstrator does
    demonstrator = make_controller(
        "cfm", {"gap_gain": "0.05", "speed_gain": "0.3"}, target_headway=1.26
    )
    policy = trainer.current_policy()
    observation, _ = trainer.env.reset(seed=11)
    errors = []
    for _ in range(60):
        wanted = np.clip([demonstrator.command(o) for o in trainer.env.observations()], -3, 3)
        action = policy.act(observation)[:, 0]
        errors.append(np.abs(action - wanted))
        observation, *_ = trainer.env.step(action)
    assert float(np.mean(errors)) < 0.05
    assert float(np.mean(errors)) > 0.0  # a fit, not a copy
    trainer.env.close()


@pytest.mark.parametrize("algo, critic_name", [("td3", "critic_1"), ("ddpg", "critic")])
def test_critic_only_updates_leave_the_actor_alone(tmp_path, algo, critic_name):
    trainer = Trainer(small_config(tmp_path, algo=algo))
    trainer.train()
    critic_module = getattr(trainer.learner, critic_name)
    actor = {k: v.clone() for k, v in trainer.learner.actor.state_dict().items()}
    critic = {k: v.clone() for k, v in critic_module.state_dict().items()}
    updates = trainer.learner.updates
    for _ in range(4):
        trainer.learner.update(trainer.buffer.sample(32, trainer.rng), train_actor=False)
    assert trainer.learner.updates == updates + 4
    assert all(torch.equal(v, trainer.learner.actor.state_dict()[k]) for k, v in actor.items())
    assert not all(torch.equal(v, critic_module.state_dict()[k]) for k, v in critic.items())


def test_a_seeded_imitation_run_is_reproducible(tmp_path):
    first = Trainer(imitation_config(tmp_path, "a"))
    rows_first = first.train()
    second = Trainer(imitation_config(tmp_path, "b"))
    rows_second = second.train()
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    assert len(rows_first) >= 2 and strip(rows_first) == strip(rows_second)
    assert first.imitation_record["clone_mse"] == second.imitation_record["clone_mse"]
    # imitation happens once: a resumed run does not imitate again
    resumed = Trainer(imitation_config(tmp_path, "a"))
    assert resumed.load_resume() and resumed.imitation_record == first.imitation_record
    # the imitation term keeps its demonstrations
    assert warm_start.anchor_batch(resumed) is not None
    assert np.array_equal(resumed.demonstrations[1], first.demonstrations[1])


def test_imitation_penalty_by_hand():
    actor = Actor(2, 1, (4,), 3.0)
    with torch.no_grad():  # a constant actor: 3 tanh(0.5)
        for parameter in actor.parameters():
            parameter.zero_()
        actor.body[-1].bias.fill_(0.5)
    states = np.zeros((2, 2), dtype=np.float32)
    commands = np.array([[0.0], [1.0]], dtype=np.float32)
    q_values = torch.tensor([[-2.0], [4.0]])
    config = LearnerConfig(max_action=3.0, imitation_weight=0.4)
    output = 3.0 * math.tanh(0.5)
    expected = 0.4 * 3.0 * (output**2 + (output - 1.0) ** 2) / 2 / 9.0  # mean |Q| = 3
    assert imitation_penalty(actor, q_values, (states, commands), config).item() == pytest.approx(
        expected, rel=1e-6
    )
    assert imitation_penalty(actor, q_values, None, config).item() == 0.0
    off = LearnerConfig(max_action=3.0)
    assert imitation_penalty(actor, q_values, (states, commands), off).item() == 0.0


def test_the_training_rewards_jerk_is_the_recorders_jerk():
    """A controller's episode reward with and without a jerk penalty differs by exactly the
    penalty times the |jerk| the recorder measures, plus the first step's (the recorder
    has no earlier command; the reward sees the vehicle's initial acceleration)."""
    from cf_harness.experiment import make_experiment, run_direct
    from cf_harness.rollout import episode_rewards

    values = {"steps": 300, "num_controlled": 3, "leader_profile": "bangbang"}
    ids, plain, steps, collisions = episode_rewards(
        "platoon", "cfm", values, True, ComfortShaping(1.0, 0.0)
    )
    _, penalised, _, _ = episode_rewards("platoon", "cfm", values, True, ComfortShaping(1.0, 0.05))
    assert (steps, collisions, len(ids)) == (300, 0, 3)
    experiment = make_experiment("platoon", "cfm", values)
    env = CarFollowingEnv("platoon", values)
    env.reset(seed=0)
    first = sum(
        abs(np.clip(experiment.controllers[v].command(obs), -3, 3) - env.world.states()[v].accel)
        / env.dt
        for v, obs in zip(env.ids, env.observations(), strict=True)
    )
    env.close()
    recorded = run_direct(experiment)["controlled"][JERK.key] * (steps - 1) * 3
    assert (plain - penalised).sum() / 0.05 == pytest.approx(recorded + first, rel=1e-9)


def test_selection_safer_than_a_reference_only_picks_eligible_evaluations(tmp_path):
    config = small_config(tmp_path, name="safer")
    config = TrainConfig(
        **{**config.__dict__, "episodes": 4, "eval_every": 1, "selection_reference": "idm"}
    )
    trainer = Trainer(config)
    rows = trainer.train()
    reference = trainer.reference
    assert reference["model"] == "idm" and 0.0 <= reference[UNSAFE_TTC.key] <= 1.0
    evaluated = [r for r in rows if "eval_return" in r]
    assert evaluated
    for row in evaluated:
        assert row["eval_eligible"] == (
            row[COLLISIONS.eval_key] == 0 and row[UNSAFE_TTC.eval_key] <= reference[UNSAFE_TTC.key]
        )
    eligible = [r for r in evaluated if r["eval_eligible"]]
    if eligible:
        best = max(eligible, key=lambda r: r["eval_return"])
        assert trainer.best_episode == best["episode"]
        assert (
            load_policy(tmp_path / "safer" / "best_policy.pt").metadata["selection_reference"]
            == reference
        )
    else:
        assert trainer.best_episode == 0 and not (tmp_path / "safer" / "best_policy.pt").exists()
    # a reference nothing can match: no evaluation is eligible, nothing is selected
    strict = Trainer(TrainConfig(**{**config.__dict__, "out": str(tmp_path / "strict")}))
    strict.reference = {"model": "idm", COLLISIONS.key: 0, UNSAFE_TTC.key: -1.0}
    strict_rows = strict.train()
    assert all(not r["eval_eligible"] for r in strict_rows if "eval_return" in r)
    assert strict.best_episode == 0 and not (tmp_path / "strict" / "best_policy.pt").exists()


def _worker_config(tmp_path, name: str, protocol: bool, **changes) -> TrainConfig:
    return TrainConfig(
        **{
            **TrainConfig(
                agent="bcm_dlrl",
                episodes=4,
                steps=40,
                seed=2,  # ring_ramps and platoon episodes, either way
                out=str(tmp_path / name),
                warmup_steps=40,
                train_every=2,
                batch_size=16,
                eval_every=0,
                save_every=0,
                protocol=protocol,
                platoon_share=0.5,
                learner=LearnerConfig(hidden=(16, 16)),
            ).__dict__,
            **changes,
        }
    )


@pytest.mark.parametrize("protocol", [True, False], ids=["protocol", "platoon_share"])
def test_an_env_worker_drives_the_same_episodes_as_the_run_itself(tmp_path, protocol):
    """With no update (warm-up longer than the run) the worker's run stores exactly the
    transitions the sequential run stores (protocol episodes, and the standing scenario
    and platoon envs); with updates it is as reproducible as the sequential run."""
    warm = 10_000
    here = Trainer(_worker_config(tmp_path, "here", protocol, warmup_steps=warm))
    there = Trainer(_worker_config(tmp_path, "there", protocol, warmup_steps=warm, env_worker=True))
    assert _strip(here.train()) == _strip(there.train())
    assert {row["scenario"] for row in there.history} == {"ring_ramps", "platoon"}
    size = here.buffer.size
    assert size == there.buffer.size > 0
    for name in ("observations", "actions", "rewards", "next_observations", "dones"):
        assert np.array_equal(getattr(here.buffer, name)[:size], getattr(there.buffer, name)[:size])
    first = Trainer(_worker_config(tmp_path, "a", protocol, env_worker=True)).train()
    second = Trainer(_worker_config(tmp_path, "b", protocol, env_worker=True)).train()
    assert _strip(first) == _strip(second) and first[-1]["updates"] > 0


def test_an_env_worker_process_imports_no_torch():
    """The worker steps SUMO and builds observations: its module and the run's config it
    unpickles stay clear of torch's import (about 2 s of CPU and 190 MB)."""
    program = (
        "import pickle, sys\n"
        "from cf_harness.training import env_worker\n"
        "from cf_harness.training.config import TrainConfig\n"
        "pickle.loads(pickle.dumps(TrainConfig()))\n"
        "print('torch' in sys.modules)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", program],
        cwd=Path(__file__).resolve().parent.parent,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.stdout.strip() == "False", result.stderr


def test_an_env_worker_that_fails_says_why():
    from cf_harness.training.env_worker import PLATOON, EnvWorker, EnvWorkerError
    from policies.learning.agents import AGENTS

    config = TrainConfig(scenario="platoon", steps=20, platoon_share=0.0)
    worker = EnvWorker(config, AGENTS["bcm_dlrl"], 1)
    try:
        with pytest.raises(EnvWorkerError, match="no platoon env in this run"):
            worker.reset(PLATOON, 0, None)
        with pytest.raises(EnvWorkerError, match="died"):  # it ends after a failure
            worker.reset(PLATOON, 0, None)
    finally:
        worker.close()
