"""The training loop: decentralized shared policy (DL) or one centralized agent (CL).

DL: every controllable vehicle acts with the same actor on its own observation and every
vehicle's transition trains it. CL: one agent maps the joint observation (vehicles in id
order) to the joint action; its reward is the mean of the vehicles' rewards.

Compute budget (2 CPU cores, no GPU): one gradient update every ``train_every`` environment
steps, batch ``batch_size``, networks ``hidden`` wide; see docs/LEARNING_LOG.md for the choice.
The parts beside this loop: ``config`` (TrainConfig), ``envs``, ``exploration``,
``warm_start`` (imitation, another run), ``evaluation`` (and selection), ``checkpoints``
(policy records, resume), ``run_log`` (CSV, TensorBoard).
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cf_harness.env import CarFollowingEnv
from cf_harness.protocol import Case, TrainingDistribution
from cf_harness.training import checkpoints, evaluation, warm_start
from cf_harness.training.config import TrainConfig
from cf_harness.training.env_worker import MAIN, PLATOON, EnvWorker, step_result
from cf_harness.training.envs import (
    PLATOON_SHARES,
    episode_env,
    make_env,
    make_platoon,
    platoon_episode,
)
from cf_harness.training.exploration import Exploration, action_head
from cf_harness.training.run_log import RunLog
from policies.inference.policy import LoadedPolicy, forward, layers_from_state
from policies.learning.agents import AGENTS
from policies.learning.algorithms import LEARNERS
from policies.learning.replay import ReplayBuffer

__all__ = ["TrainConfig", "Trainer", "seed_everything"]


def seed_everything(seed: int) -> np.random.Generator:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


class Trainer:
    """Runs episodes, fills the replay buffer, updates the learner, evaluates, saves.

    ``env`` (and ``platoon``) default to the config's (``envs.make_env``, ``make_platoon``).
    """

    def __init__(
        self,
        config: TrainConfig,
        env: CarFollowingEnv | None = None,
        platoon: CarFollowingEnv | None = None,
    ) -> None:
        torch.set_num_threads(1)
        self.config = config
        self.kind = AGENTS[config.agent]
        self.rng = seed_everything(config.seed)
        self.env = env if env is not None else make_env(config, self.kind)
        self.agents = len(self.env.ids)
        self.blocks = self.agents if self.kind.centralized else 1  # vehicles per transition
        size = self.env.spec_.size
        self.observation_size = size * self.blocks
        self.action_size = self.blocks
        self.head = action_head(config.learner, self.env)
        self.learner = LEARNERS[config.algo](
            self.observation_size, self.action_size, config.learner, self.head
        )
        self.buffer = ReplayBuffer(config.replay_capacity, self.observation_size, self.action_size)
        # the protocol's randomized episodes, or one scenario (and a sine platoon)
        self.distribution: TrainingDistribution | None = None
        if config.protocol:
            self.distribution = TrainingDistribution(
                config.target_headway,
                config.platoon_share,
                config.steps,
                fixed_vehicles=self.agents if self.kind.centralized else 0,
                extra={k: v for k, v in config.scenario_values.items() if k in PLATOON_SHARES},
                platoon_speed_min=config.platoon_speed_min,
            )
            self.platoon = None
            most = max(self.agents, TrainingDistribution.MOST_VEHICLES)
        else:
            self.platoon = (
                platoon if platoon is not None else make_platoon(config, self.kind, self.agents)
            )
            most = max(self.agents, len(self.platoon.ids) if self.platoon else 0)
        self.exploration = Exploration(config, self.head, most)
        self.worker = EnvWorker(config, self.kind, self.agents) if config.env_worker else None
        self.episode = 0
        self.env_steps = 0
        self.train_seconds = 0.0
        self.history: list[dict] = []
        self.out = Path(config.out)
        self.best_return = -float("inf")
        self.best_tier = -1  # a protocol run's selection tier (validation.selection_key)
        self.best_episode = 0
        self.command = ""
        self.initialised_from: dict | None = None  # the run this one started from
        self.imitation_record: dict | None = None  # the warm start by imitation, if any
        self.demonstrations: tuple[np.ndarray, np.ndarray] | None = None  # states, commands
        self.reference: dict | None = None  # the selection reference's evaluation figures
        self.validation_cases: tuple | None = None  # a protocol run's, drawn at first use
        self.acting_layers: list | None = None  # numpy views of the actor (act), per episode

    def act(self, observation: np.ndarray, explore: bool) -> np.ndarray:
        """The actor's actions (explored or not), computed in numpy as a deployed policy does,
        on views of the live weights: half a Torch call's time for a few rows, and training
        drives exactly as the checkpoint will."""
        x = observation.reshape(1, -1) if self.kind.centralized else observation
        if self.acting_layers is None:
            self.acting_layers = layers_from_state(self.learner.actor.state_dict(), copy=False)
        action = forward(self.acting_layers, self.learner.actor.head, x)
        n = self.agents if self.kind.centralized else len(observation)
        action = action.reshape(n).astype(np.float64)
        if explore:
            action = self.exploration.perturb(action, x, self.rng)
        bound = self.config.learner.max_action
        return np.clip(action, -bound, bound)

    def store(
        self,
        observation: np.ndarray,
        action: np.ndarray,
        rewards: np.ndarray,
        next_observation: np.ndarray,
        done: bool,
        agent_terminated: np.ndarray | None = None,
    ) -> None:
        """One step's transitions: a CL agent's one joint row, a DL agent's one per vehicle.

        ``done``: the episode terminated. With ``per_vehicle_termination`` a DL agent's
        row is terminal only for the vehicles ``agent_terminated`` names (those in the
        collision); the others bootstrap from their next observation."""
        if self.kind.centralized:
            self.buffer.add_batch(
                observation.reshape(1, -1),
                action.reshape(1, -1),
                np.array([[rewards.mean()]]),
                next_observation.reshape(1, -1),
                np.array([[float(done)]]),
            )
        else:
            n = len(observation)
            if self.config.per_vehicle_termination and agent_terminated is not None:
                dones = np.asarray(agent_terminated, dtype=np.float64).reshape(n, 1)
            else:
                dones = np.full((n, 1), float(done))
            self.buffer.add_batch(
                observation, action.reshape(n, 1), rewards.reshape(n, 1), next_observation, dones
            )

    def _update(self) -> dict[str, float]:
        """One gradient update on a batch of the buffer."""
        return self.learner.update(
            self.buffer.sample(self.config.batch_size, self.rng),
            anchor=warm_start.anchor_batch(self),
        )

    def run_episode(self) -> dict[str, Any]:
        config = self.config
        self.acting_layers = None  # views again: a load may have replaced the tensors
        env, options, seed = self.env, None, config.seed * 100_003 + self.episode
        which: str | Case = MAIN
        if self.distribution is not None:
            case = self.distribution.training_case(config.seed, self.episode, self.rng)
            which, seed = case, case.values["seed"]
            if self.worker is None:
                env = episode_env(config, self.kind, case)
        elif self.platoon is not None and self.rng.random() < config.platoon_share:
            env, options = platoon_episode(self.platoon, self.rng)
            which = PLATOON
        if self.worker is not None:
            observation, scenario = self.worker.reset(which, seed, options)
        else:
            observation, _ = env.reset(seed=seed, options=options)
            scenario = env.built.name
        self.exploration.reset()
        episode_return, losses, collisions, steps = 0.0, {}, 0, 0
        while True:
            action = self.act(observation, explore=True)
            due = (
                self.env_steps + 1 > config.warmup_steps
                and (self.env_steps + 1) % config.train_every == 0
            )
            if self.worker is not None:  # the update runs while the worker steps
                self.worker.begin(action)
                if due:
                    losses = self._update()
                result = self.worker.finish()
            else:
                result = step_result(env, action)
            self.store(
                observation,
                action,
                result.agent_rewards,
                result.observation,
                result.terminated,
                result.agent_terminated,
            )
            episode_return += float(result.agent_rewards.mean())
            collisions += len(result.collisions)
            self.env_steps += 1
            steps += 1
            if due and self.worker is None:
                losses = self._update()
            observation = result.observation
            if result.terminated or result.truncated:
                break
        if env is not self.env and env is not self.platoon:
            env.close()  # an episode's own env (the protocol's)
        self.episode += 1
        return {
            "episode": self.episode,
            "steps": steps,
            "env_steps": self.env_steps,
            "updates": self.learner.updates,
            "return": episode_return,
            "collisions": collisions,
            "scenario": scenario,
            **losses,
        }

    def train(self, on_episode: Callable[[dict], None] | None = None) -> list[dict]:
        config = self.config
        self.out.mkdir(parents=True, exist_ok=True)
        log = RunLog(self.out)
        budget = config.episodes * config.steps
        if config.imitation.enabled and self.env_steps == 0 and self.initialised_from is None:
            warm_start.imitate(self)
        unsaved = False  # episodes run since the last resumable checkpoint
        while self.env_steps < budget:
            started = time.perf_counter()
            row = self.run_episode()
            self.train_seconds += time.perf_counter() - started
            last = self.env_steps >= budget
            if config.eval_every and (self.episode % config.eval_every == 0 or last):
                evaluation.select(self, row)
            row["wall_s"] = self.train_seconds
            self.history.append(row)
            log.write(self.history, self.env_steps)
            unsaved = True
            if config.save_every and self.episode % config.save_every == 0:
                checkpoints.save_resume(self)
                unsaved = False
            if on_episode is not None:
                on_episode(row)
        if config.save_every and unsaved:
            # the end of the run too, so a larger budget continues it from here
            # (train_protocol.py --until-flat), not from its last periodic checkpoint
            checkpoints.save_resume(self)
        self.env.close()
        if self.platoon is not None:
            self.platoon.close()
        if self.worker is not None:
            self.worker.close()
        log.close()
        return self.history

    # the parts, as methods of the run they act on
    def imitate(self) -> dict:
        return warm_start.imitate(self)

    def initialise_from(self, path: str | Path) -> None:
        warm_start.initialise_from(self, path)

    def evaluate(self) -> dict[str, Any]:
        return evaluation.evaluate(self)

    def current_policy(self) -> LoadedPolicy:
        return checkpoints.current_policy(self)

    def metadata(self, evaluation: dict | None, command: str) -> dict:
        return checkpoints.metadata(self, evaluation, command)

    def save_policy(self, path: Path, evaluation: dict | None, command: str) -> None:
        checkpoints.save_policy(self, path, evaluation, command)

    def load_resume(self) -> bool:
        return checkpoints.load_resume(self)
