"""Deterministic evaluation of the actor, and checkpoint selection by it.

A protocol run (``--protocol``) is scored on the validation set instead
(``cf_harness.validation``: the same rule for the tuned baselines). Otherwise: an
evaluation drives the deployed form of the actor (float64 NumPy, as the
controllers do) without noise on the evaluation seed. Its score is the mean per-vehicle
reward per step on the training scenario (with platoon training: the mean of that and a
platoon's behind the fixed ``evaluation_sine_leader``); the recorder's figures come from
one in-process experiment. ``select`` keeps every evaluated actor and makes the highest
score the selected ``best_policy.pt``, with ``selection_reference`` only a collision-free
evaluation whose TTC < 4 s share is no worse than the reference model's (a protocol run:
``cf_harness.validation.selection_key``, which falls back to collision-free ones).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

from cf_harness.env import CarFollowingEnv
from cf_harness.training.checkpoints import current_policy, save_policy
from cf_harness.training.config import TrainConfig
from cf_harness.training.envs import evaluation_sine_leader
from cf_harness.validation import (
    FIGURES,
    RewardSettings,
    classical_actor,
    eligible,
    policy_actor,
    selection_key,
    validation_score,
)
from policies.figures import COLLISIONS, HEADWAY, JERK, SAFETY, SPEED, UNSAFE_TTC, figure
from policies.inference.policy import LoadedPolicy
from policies.learning.agents import AgentKind

if TYPE_CHECKING:
    from cf_harness.training.trainer import Trainer


def evaluation_return(
    trainer: Trainer,
    policy: LoadedPolicy,
    env: CarFollowingEnv | None = None,
    options: dict | None = None,
) -> float:
    """Mean per-vehicle reward per step of one deterministic episode (collision ends it,
    penalty included) on the evaluation seed, on the training scenario unless ``env``,
    every follower sensed (no ``follower_dropout``).

    ``policy`` is the deployed form of the actor (``current_policy``, float64 NumPy), as
    the controllers and the recorded figures use it; the Torch actor (float32) differs
    from it by up to ~1e-6 m/s^2, so scoring that would score a different controller.
    """
    env = env or trainer.env
    act = policy_actor(policy)
    observation, _ = env.reset(
        seed=trainer.config.seed, options={**(options or {}), "follower_dropout": 0.0}
    )
    total = 0.0
    while True:
        observation, _, terminated, truncated, info = env.step(act(env, observation))
        total += float(info["agent_rewards"].mean())
        if terminated or truncated:
            return total / trainer.config.steps


def validation_reward(trainer: Trainer) -> RewardSettings:
    """The reward the run trains on, in which its validation score is measured."""
    return training_reward(trainer.kind, trainer.config)


def training_reward(kind: AgentKind, config: TrainConfig) -> RewardSettings:
    """The reward a run of ``kind`` with ``config`` trains and is validated in."""
    return RewardSettings(
        kind.observation,
        kind.bilateral_reward,
        config.comfort,
        config.collision_penalty,
        config.reward_form,
        config.neighbour_flags,
    )


def checkpoint_reward(metadata: dict) -> RewardSettings:
    """The reward the run that made a checkpoint trained in, from its metadata (``agent``,
    ``training``); options a record predates take their defaults."""
    fields = set(TrainConfig.__dataclass_fields__)
    recorded = {
        k: v
        for k, v in metadata["training"].items()
        if k in fields and k not in ("learner", "imitation")
    }
    return training_reward(AgentKind(**metadata["agent"]), TrainConfig(**recorded))


def evaluate_on_validation(trainer: Trainer, policy: LoadedPolicy) -> dict[str, Any]:
    """A protocol run's evaluation: the validation score and figures (and eligibility
    against the selection reference's on the same cases)."""
    config = trainer.config
    if trainer.validation_cases is None:
        assert trainer.distribution is not None, "validation needs the protocol's distribution"
        trainer.validation_cases = trainer.distribution.validation_cases(
            config.validation_road, config.validation_platoons, steps=config.validation_steps
        )
    result = validation_score(
        trainer.validation_cases, policy_actor(policy), validation_reward(trainer)
    )
    row = {
        "eval_return": result["score"],
        COLLISIONS.eval_key: result[COLLISIONS.key],
        **{figure(name).eval_key: result[name] for name in FIGURES},
    }
    if config.selection_reference:
        if trainer.reference is None:
            trainer.reference = {
                "model": config.selection_reference,
                **validation_score(
                    trainer.validation_cases,
                    classical_actor(config.selection_reference),
                    validation_reward(trainer),
                ),
            }
        row["eval_eligible"] = eligible(result, trainer.reference)
    row["eval_tier"] = selection_key(
        result, trainer.reference, config.selection_rule, config.target_headway
    )[0]
    return row


def evaluate(trainer: Trainer) -> dict[str, Any]:
    """Deterministic episodes with the current actor: the score and the recorder's figures."""
    from cf_harness.experiment import make_experiment, run_direct
    from policies.registry import rl_controller

    config = trainer.config
    policy = current_policy(trainer)
    if trainer.distribution is not None:
        return evaluate_on_validation(trainer, policy)
    score = evaluation_return(trainer, policy)
    parts = {}
    if trainer.platoon is not None:
        profile = trainer.platoon.built.leader_profile
        assert profile is not None, "a platoon without a leader profile"
        platoon = evaluation_return(
            trainer, policy, trainer.platoon, {"leader_profile": evaluation_sine_leader(profile)}
        )
        parts = {"eval_road_return": score, "eval_platoon_return": platoon}
        score = (score + platoon) / 2.0
    trainer.env.close()
    values = {
        "steps": config.steps,
        "target_headway": config.target_headway,
        "seed": config.seed,
        **config.scenario_values,
    }
    experiment = make_experiment(config.scenario, "idm", values)
    controller = rl_controller(config.agent, policy)
    experiment = dataclasses.replace(
        experiment,
        controllers={v: controller for v in experiment.controllers},
        controller_label=config.agent,
    )
    summary = run_direct(experiment)
    figures = summary["controlled"]
    row = {
        "eval_return": score,
        COLLISIONS.eval_key: summary[COLLISIONS.key],
        **{f.eval_key: figures[f.key] for f in (HEADWAY, JERK, UNSAFE_TTC, SAFETY, SPEED)},
        **parts,
    }
    if config.selection_reference:
        reference = reference_figures(trainer, values)
        row["eval_eligible"] = (
            row[COLLISIONS.eval_key] == 0 and row[UNSAFE_TTC.eval_key] <= reference[UNSAFE_TTC.key]
        )
    return row


def reference_figures(trainer: Trainer, values: dict) -> dict:
    """The selection reference model's figures on the evaluation episode (computed once,
    kept as ``trainer.reference``)."""
    if trainer.reference is None:
        from cf_harness.experiment import make_experiment, run_direct

        model = trainer.config.selection_reference
        summary = run_direct(make_experiment(trainer.config.scenario, model, values))
        trainer.reference = {
            "model": model,
            COLLISIONS.key: summary[COLLISIONS.key],
            UNSAFE_TTC.key: summary["controlled"][UNSAFE_TTC.key],
        }
    return trainer.reference


def select(trainer: Trainer, row: dict) -> None:
    """Evaluate into the episode's ``row``, keep the evaluated actor, select the best."""
    row.update(evaluate(trainer))
    evaluation = {k: v for k, v in row.items() if k.startswith("eval_")}
    # every evaluated actor is kept (small), to study a run after the fact
    save_policy(
        trainer,
        trainer.out / "evaluated" / f"episode_{trainer.episode}.pt",
        evaluation,
        trainer.command,
    )
    if "eval_tier" in row:  # a protocol run: the validation rule (selection_key)
        better = (row["eval_tier"], row["eval_return"]) > (trainer.best_tier, trainer.best_return)
    else:
        better = row["eval_return"] > trainer.best_return and row.get("eval_eligible", True)
    if better:
        trainer.best_tier = row.get("eval_tier", 0)
        trainer.best_return = row["eval_return"]
        trainer.best_episode = trainer.episode
        save_policy(trainer, trainer.out / "best_policy.pt", evaluation, trainer.command)
