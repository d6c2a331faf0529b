"""Warm starts: a run begins from a cloned classical controller, or from another run.

Imitation (``config.imitation``): demonstration episodes driven by the classical model
(plus exploration noise) fill the replay buffer; its clean commands are cloned into the
actor, then the critics are fitted to the clone on those transitions. Every step counts
toward the budget; the clone is evaluated (recorded, never selected).

From another run (``init_from``): its evaluation-selected actor, last critics and
optimisers (with this run's learning rates), and with ``init_replay`` its replay buffer,
whose rewards are reshaped to this run's comfort terms (``reshape_replay_comfort``).
Episodes, budget and selection stay this run's own.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from cf_harness.training.checkpoints import load_modules, load_replay
from cf_harness.training.envs import platoon_episode
from cf_harness.training.evaluation import evaluate
from policies.learning.imitation import (
    Demonstrations,
    clone,
    demonstrator_commands,
    make_demonstrator,
)
from policies.learning.learner_config import LearnerConfig
from policies.learning.replay import ReplayBuffer
from policies.learning.reward import PAPER_COMFORT, ComfortShaping, comfort_change

# the learner settings that make its actor's action head (an actor taken over keeps them)
HEAD_SETTINGS = ("max_jerk", "residual_bound", "residual_gains", "residual_time_headway")


if TYPE_CHECKING:
    from cf_harness.training.trainer import Trainer


def imitate(trainer: Trainer) -> dict:
    """The imitation warm start; returns (and keeps as ``imitation_record``) its record."""
    config = trainer.config
    imitation, bound = config.imitation, config.learner.max_action
    demonstrator = make_demonstrator(imitation.model, imitation.parameters, config.target_headway)
    started, steps = time.perf_counter(), 0
    demonstrations = Demonstrations()
    for index in range(imitation.episodes):
        env, options = trainer.env, None
        if trainer.platoon is not None and index % 2 == 1:
            env, options = platoon_episode(trainer.platoon, trainer.rng)
        observation, _ = env.reset(seed=config.seed * 100_003 + 50_000 + index, options=options)
        while True:
            command = demonstrator_commands(demonstrator, env.observations(), bound)
            if trainer.kind.centralized:
                demonstrations.add(observation.reshape(1, -1), command.reshape(1, -1))
            else:
                demonstrations.add(observation, command.reshape(-1, 1))
            applied = np.clip(
                command + imitation.noise * bound * trainer.rng.standard_normal(len(command)),
                -bound,
                bound,
            )
            next_observation, _, terminated, truncated, info = env.step(applied)
            trainer.store(observation, applied, info["agent_rewards"], next_observation, terminated)
            steps += 1
            observation = next_observation
            if terminated or truncated:
                break
    trainer.env_steps += steps
    observations, commands = demonstrations.arrays()
    trainer.demonstrations = (observations, commands)
    loss = clone(trainer.learner.actor, observations, commands, imitation.epochs, trainer.rng)
    trainer.learner.actor_target.load_state_dict(trainer.learner.actor.state_dict())
    for _ in range(imitation.critic_updates):
        trainer.learner.update(
            trainer.buffer.sample(config.batch_size, trainer.rng), train_actor=False
        )
    trainer.train_seconds += time.perf_counter() - started
    trainer.imitation_record = {
        **dataclasses.asdict(imitation),
        "demonstrator_parameters": dataclasses.asdict(demonstrator.parameters),
        "demonstration_steps": steps,
        "transitions": int(len(observations)),
        "clone_mse": loss,
        "clone_evaluation": evaluate(trainer),
    }
    return trainer.imitation_record


def anchor_batch(trainer: Trainer) -> tuple[np.ndarray, np.ndarray] | None:
    """A batch of demonstration states and commands for the imitation term, if any."""
    if trainer.demonstrations is None or trainer.config.learner.imitation_weight == 0.0:
        return None
    observations, commands = trainer.demonstrations
    index = trainer.rng.integers(0, len(observations), size=trainer.config.batch_size)
    return observations[index], commands[index]


def initialise_from(trainer: Trainer, path: str | Path) -> None:
    """Start this (new) run from another run's networks and optimisers, not from scratch.

    The actor is the run's evaluation-selected one (``best_policy.pt``, what ``--ship``
    ships) when it has one; critics and optimisers are its last state, with this run's
    learning rates. With ``init_replay`` its replay buffer comes too, so the critics
    keep the data they were fitted on. Used to fine-tune a trained policy under a changed
    learner (e.g. the smoothness terms).
    """
    config, learner = trainer.config, trainer.learner
    path = Path(path)
    if path.is_dir():
        path = path / "resume.pt"
    best = path.parent / "best_policy.pt"
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        load_modules(trainer, state)
        if best.exists():  # the run's selected actor, not its last one
            actor = torch.load(best, map_location="cpu", weights_only=True)
            learner.actor.load_state_dict(actor)
            learner.actor_target.load_state_dict(actor)
    except (OSError, RuntimeError, KeyError, TypeError) as error:
        raise ValueError(f"cannot initialise from {path}: {error}") from None
    # a loaded optimiser state carries the source run's rates; this run's config wins
    for group in learner.actor_optimizer.param_groups:
        group["lr"] = config.learner.actor_lr
    for group in learner.critic_optimizer.param_groups:
        group["lr"] = config.learner.critic_lr
    if config.init_replay:
        try:
            load_replay(trainer, path.parent / "replay.npz")
        except (OSError, ValueError, KeyError) as error:
            raise ValueError(f"cannot take the replay of {path.parent}: {error}") from None
    # the source's record: its final one, else (a run still going) its selected one's
    records = [path.parent / "policy.json", path.parent / "best_policy.json"]
    earlier = next((p for p in records if p.exists()), None)
    record = json.loads(earlier.read_text()) if earlier is not None else {}
    training = record.get("training", {})
    # the action head's settings: an actor is only taken over by a run with the same head
    source, mine = training.get("learner", {}), config.learner.to_dict()
    defaults = LearnerConfig().to_dict()
    for name in HEAD_SETTINGS:
        # LearnerConfig.to_dict holds them as the JSON record does (tuples as lists)
        theirs, ours = source.get(name, defaults[name]), mine[name]
        if theirs != ours:
            raise ValueError(
                f"cannot initialise from {path.parent}: its actor's {name} is "
                f"{theirs}, this run's {ours}"
            )
    replay_comfort = ComfortShaping(
        training.get("comfort_weight", PAPER_COMFORT.comfort_weight),
        training.get("jerk_penalty", PAPER_COMFORT.jerk_penalty),
    )
    if config.init_replay:
        reshape_replay_comfort(
            trainer.buffer, trainer.env, trainer.blocks, replay_comfort, config.comfort
        )
    trainer.initialised_from = {
        "run": str(path.parent),
        "env_steps": int(state.get("env_steps", 0)),
        "actor": best.name if best.exists() else "resume.pt",
        "replay_transitions": trainer.buffer.size if config.init_replay else 0,
        "replay_comfort": dataclasses.asdict(replay_comfort),
        "command": record.get("command", ""),
        "initialised_from": record.get("initialised_from"),
    }


def reshape_replay_comfort(
    buffer: ReplayBuffer, env, blocks: int, replay_comfort: ComfortShaping, comfort: ComfortShaping
) -> None:
    """Make the buffer's rewards ``comfort``'s when it was filled under ``replay_comfort``:
    each transition's jerk is read from the previous_accel entries of its observation (the
    acceleration before the step) and next observation (the one applied); each row holds
    ``blocks`` vehicles' observations (a CL row: all, its reward their mean, so its change
    is too)."""
    n = buffer.size
    if replay_comfort == comfort or n == 0:
        return
    spec = env.spec_
    column = spec.names.index("previous_accel")

    def accels(rows: np.ndarray) -> np.ndarray:
        return rows[:n].reshape(n, blocks, spec.size)[:, :, column] * spec.accel_scale

    change = comfort_change(
        accels(buffer.observations),
        accels(buffer.next_observations),
        env.dt,
        replay_comfort,
        comfort,
    )
    buffer.rewards[:n] += change.mean(axis=1, keepdims=True).astype(np.float32)
