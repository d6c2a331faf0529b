"""The training loop: decentralized shared policy (DL) or one centralized agent (CL).

DL: every controllable vehicle acts with the same actor on its own observation and every
vehicle's transition trains it. CL: one agent maps the joint observation (vehicles in id
order) to the joint action; its reward is the mean of the vehicles' rewards.

Compute budget (2 CPU cores, no GPU): one gradient update every ``train_every`` environment
steps, batch ``batch_size``, networks ``hidden`` wide; see docs/LEARNING.md for the choice.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import random
import subprocess
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from policies.inference.action_head import ACCELERATION, JERK, ActionHead
from policies.learning.agents import AGENTS
from policies.learning.algorithms import LEARNERS, LearnerConfig
from cf_harness.env import CarFollowingEnv
from policies.learning.imitation import (Demonstrations, ImitationConfig, clone,
                                         demonstrator_commands, make_demonstrator)
from policies.learning.noise import OrnsteinUhlenbeck
from policies.inference.policy import CHECKPOINT_FORMAT, LoadedPolicy, policy_from_state
from policies.learning.replay import ReplayBuffer
from policies.learning.reward import PAPER_COMFORT, ComfortShaping, comfort_change
from cf_core.leader_profiles import LeaderProfile

ROOT = Path(__file__).resolve().parents[2]


# scenario values a --platoon-share platoon takes over from the training scenario's: the
# vehicles' and the step's physics, not the road's layout or traffic
PLATOON_SHARES = ("dt", "accel_min", "accel_max", "sensing_range", "emergency_decel",
                  "safety_shield", "backend")


@dataclass(frozen=True)
class TrainConfig:
    """One training run."""

    agent: str = "bcm_dlrl"
    algo: str = "td3"
    scenario: str = "ring_ramps"
    target_headway: float = 1.26
    episodes: int = 120            # the budget is episodes x steps environment steps
    steps: int = 3600               # episode length; a collision ends an episode early
    seed: int = 0
    out: str = "runs/train"
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    batch_size: int = 128
    train_every: int = 4            # environment steps per gradient update
    warmup_steps: int = 1000        # environment steps before the first update
    replay_capacity: int = 1_000_000
    exploration: str = "gaussian"   # "gaussian" (TD3's) or "ou" (Ornstein-Uhlenbeck, DDPG's)
    exploration_sigma: float = 0.1  # noise scale as a fraction of the action bound
    collision_penalty: float = -100.0
    eval_every: int = 10            # episodes between deterministic evaluations
    save_every: int = 10            # episodes between resumable checkpoints
    scenario_values: dict = field(default_factory=dict)
    init_from: str = ""             # start from another run's networks (its resume.pt)
    init_replay: bool = False       # ... and its replay buffer (the critics' data)
    platoon_share: float = 0.0      # share of episodes on a platoon, random sine leader (CL:
                                    # with as many followers as the training scenario controls)
    comfort_weight: float = 1.0     # reward: weight of eq. 15's comfort term (1: paper's)
    jerk_penalty: float = 0.0       # reward: minus this per m/s^3 of |jerk| (0: paper's)
    imitation: ImitationConfig = field(default_factory=ImitationConfig)  # warm start (off)
    selection_reference: str = ""   # a classical model: select only evaluations as safe

    @property
    def comfort(self) -> ComfortShaping:
        return ComfortShaping(self.comfort_weight, self.jerk_penalty)

    def to_dict(self) -> dict:
        out = asdict(self)
        out["learner"] = self.learner.to_dict()
        return out


def random_sine_leader(base: LeaderProfile, rng: np.random.Generator) -> LeaderProfile:
    """A sinusoidal leader for one training episode: period 5–30 s, amplitude 1–5 m/s,
    starting after 5–30 s. Training never sees the bang-bang test profile."""
    return dataclasses.replace(base, kind="sine", period=float(rng.uniform(5.0, 30.0)),
                               amplitude=float(rng.uniform(1.0, 5.0)),
                               start_time=float(rng.uniform(5.0, 30.0)))


def evaluation_sine_leader(base: LeaderProfile) -> LeaderProfile:
    """The fixed sinusoidal leader of the platoon evaluation (period 12 s, amplitude 3 m/s,
    from 10 s): one member of the training family, never the bang-bang test profile."""
    return dataclasses.replace(base, kind="sine", period=12.0, amplitude=3.0, start_time=10.0)


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def tensorboard_writer(folder: Path):
    """A TensorBoard writer when the tensorboard package is installed, else None (CSV only)."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(folder / "tensorboard"))


def seed_everything(seed: int) -> np.random.Generator:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


class Trainer:
    """Runs episodes, fills the replay buffer, updates the learner, evaluates, saves."""

    def __init__(self, config: TrainConfig) -> None:
        torch.set_num_threads(1)
        self.config = config
        self.kind = AGENTS[config.agent]
        self.rng = seed_everything(config.seed)
        values = {"steps": config.steps, "target_headway": config.target_headway,
                  **config.scenario_values}
        self.env = CarFollowingEnv(config.scenario, values, observation=self.kind.observation,
                                   bilateral_reward=self.kind.bilateral_reward,
                                   collision_penalty=config.collision_penalty,
                                   comfort=config.comfort)
        self.agents = len(self.env.ids)
        size = self.env.spec_.size
        self.observation_size = size * self.agents if self.kind.centralized else size
        self.action_size = self.agents if self.kind.centralized else 1
        self.head = self.action_head()
        self.learner = LEARNERS[config.algo](self.observation_size, self.action_size,
                                             config.learner, self.head)
        self.buffer = ReplayBuffer(config.replay_capacity, self.observation_size,
                                   self.action_size)
        self.platoon: CarFollowingEnv | None = None
        if config.platoon_share > 0.0:
            shared = {k: v for k, v in config.scenario_values.items()
                      if k in PLATOON_SHARES}
            if self.kind.centralized:  # its joint observation is sized to the training scenario
                shared["num_controlled"] = self.agents
            self.platoon = CarFollowingEnv(
                "platoon", {**shared, "steps": config.steps,
                            "target_headway": config.target_headway, "leader_profile": "sine"},
                observation=self.kind.observation, bilateral_reward=self.kind.bilateral_reward,
                collision_penalty=config.collision_penalty,
                comfort=config.comfort)
        most = max(self.agents, len(self.platoon.ids) if self.platoon else 0)
        self.noise = OrnsteinUhlenbeck(most, config.exploration_sigma
                                       * config.learner.max_action)
        self.episode = 0
        self.env_steps = 0
        self.train_seconds = 0.0
        self.history: list[dict] = []
        self.out = Path(config.out)
        self.best_return = -float("inf")
        self.best_episode = 0
        self.command = ""
        self.initialised_from: dict | None = None  # the run this one started from
        self.imitation_record: dict | None = None  # the warm start by imitation, if any
        self.demonstrations: tuple[np.ndarray, np.ndarray] | None = None  # states, commands
        self.reference: dict | None = None  # the selection reference's evaluation figures

    # ------------------------------------------------------------------ acting
    def action_head(self) -> ActionHead:
        """The paper's acceleration output, or (``learner.max_jerk`` > 0) the jerk head."""
        learner, spec = self.config.learner, self.env.spec_
        if learner.max_jerk <= 0.0:
            return ActionHead(ACCELERATION, learner.max_action)
        return ActionHead(JERK, learner.max_action, learner.max_jerk, self.env.dt, spec.size,
                          spec.names.index("previous_accel"), spec.accel_scale)

    def act(self, observation: np.ndarray, explore: bool) -> np.ndarray:
        x = observation.reshape(1, -1) if self.kind.centralized else observation
        with torch.no_grad():
            action = self.learner.actor(torch.as_tensor(x, dtype=torch.float32)).numpy()
        n = self.agents if self.kind.centralized else len(observation)
        action = action.reshape(n).astype(np.float64)
        if explore:
            if self.config.exploration == "ou":
                action = action + self.noise.sample(self.rng)[:n]
            else:
                action = action + self.config.exploration_sigma * \
                    self.config.learner.max_action * self.rng.standard_normal(n)
        bound = self.config.learner.max_action
        if explore and self.head.kind == JERK:  # exploration stays within the jerk bound
            previous = self.head.previous_accels(x).reshape(n)
            action = np.clip(action, previous - self.head.step_change,
                             previous + self.head.step_change)
        return np.clip(action, -bound, bound)

    def _store(self, observation, action, rewards, next_observation, done) -> None:
        if self.kind.centralized:
            self.buffer.add_batch(observation.reshape(1, -1), action.reshape(1, -1),
                                  np.array([[rewards.mean()]]), next_observation.reshape(1, -1),
                                  np.array([[float(done)]]))
        else:
            n = len(observation)
            self.buffer.add_batch(observation, action.reshape(n, 1), rewards.reshape(n, 1),
                                  next_observation, np.full((n, 1), float(done)))

    # --------------------------------------------------------------- imitation
    def imitate(self) -> dict:
        """Warm start (``config.imitation``): drive demonstration episodes with the classical
        controller (plus exploration noise), store them in the replay buffer, clone the
        controller's clean commands into the actor, then fit the critics to the clone on
        those transitions. Every step counts toward the run's budget. The clone is
        evaluated (recorded, never selected: the shipped policy is RL-trained)."""
        imitation, bound = self.config.imitation, self.config.learner.max_action
        demonstrator = make_demonstrator(imitation.model, imitation.parameters,
                                         self.config.target_headway)
        started, steps = time.perf_counter(), 0
        demonstrations = Demonstrations()
        for index in range(imitation.episodes):
            env, options = self.env, None
            if self.platoon is not None and index % 2 == 1:
                env, options = self.platoon, {"leader_profile": random_sine_leader(
                    self.platoon.built.leader_profile, self.rng)}
            observation, _ = env.reset(seed=self.config.seed * 100_003 + 50_000 + index,
                                       options=options)
            while True:
                command = demonstrator_commands(demonstrator, env.observations(), bound)
                if self.kind.centralized:
                    demonstrations.add(observation.reshape(1, -1), command.reshape(1, -1))
                else:
                    demonstrations.add(observation, command.reshape(-1, 1))
                applied = np.clip(command + imitation.noise * bound
                                  * self.rng.standard_normal(len(command)), -bound, bound)
                next_observation, _, terminated, truncated, info = env.step(applied)
                self._store(observation, applied, info["agent_rewards"], next_observation,
                            terminated)
                steps += 1
                observation = next_observation
                if terminated or truncated:
                    break
        self.env_steps += steps
        observations, commands = demonstrations.arrays()
        self.demonstrations = (observations, commands)
        loss = clone(self.learner.actor, observations, commands, imitation.epochs, self.rng)
        self.learner.actor_target.load_state_dict(self.learner.actor.state_dict())
        for _ in range(imitation.critic_updates):
            self.learner.update(self.buffer.sample(self.config.batch_size, self.rng),
                                train_actor=False)
        self.train_seconds += time.perf_counter() - started
        self.imitation_record = {
            **dataclasses.asdict(imitation),
            "demonstrator_parameters": dataclasses.asdict(demonstrator.parameters),
            "demonstration_steps": steps,
            "transitions": int(len(observations)), "clone_mse": loss,
            "clone_evaluation": self.evaluate()}
        return self.imitation_record

    def anchor_batch(self) -> tuple[np.ndarray, np.ndarray] | None:
        """A batch of demonstration states and commands for the imitation term, if any."""
        if self.demonstrations is None or self.config.learner.imitation_weight == 0.0:
            return None
        observations, commands = self.demonstrations
        index = self.rng.integers(0, len(observations), size=self.config.batch_size)
        return observations[index], commands[index]

    # ---------------------------------------------------------------- episodes
    def run_episode(self) -> dict[str, Any]:
        config = self.config
        env, options = self.env, None
        if self.platoon is not None and self.rng.random() < config.platoon_share:
            env, options = self.platoon, {"leader_profile": random_sine_leader(
                self.platoon.built.leader_profile, self.rng)}
        observation, _ = env.reset(seed=config.seed * 100_003 + self.episode, options=options)
        self.noise.reset()
        episode_return, losses, collisions, steps = 0.0, {}, 0, 0
        while True:
            action = self.act(observation, explore=True)
            next_observation, _, terminated, truncated, info = env.step(action)
            rewards = info["agent_rewards"]
            self._store(observation, action, rewards, next_observation, terminated)
            episode_return += float(rewards.mean())
            collisions += len(info["collisions"])
            self.env_steps += 1
            steps += 1
            if self.env_steps > config.warmup_steps and self.env_steps % config.train_every == 0:
                losses = self.learner.update(self.buffer.sample(config.batch_size, self.rng),
                                             anchor=self.anchor_batch())
            observation = next_observation
            if terminated or truncated:
                break
        self.episode += 1
        return {"episode": self.episode, "steps": steps, "env_steps": self.env_steps,
                "updates": self.learner.updates, "return": episode_return,
                "collisions": collisions, "scenario": env.built.name, **losses}

    def evaluation_return(self, policy: LoadedPolicy, env: CarFollowingEnv | None = None,
                          options: dict | None = None) -> float:
        """Mean per-vehicle reward per step of one deterministic episode (collision ends it,
        penalty included) on the evaluation seed, on the training scenario unless ``env``.

        ``policy`` is the deployed form of the actor (``current_policy``, float64 NumPy), as
        the controllers and the recorded figures use it; the Torch actor (float32) differs
        from it by up to ~1e-6 m/s^2, so scoring that would score a different controller.
        """
        env = env or self.env
        observation, _ = env.reset(seed=self.config.seed, options=options)
        total = 0.0
        while True:
            if self.kind.centralized:
                action = policy.act(observation.reshape(1, -1))[0]
            else:
                action = policy.act(observation)[:, 0]
            observation, _, terminated, truncated, info = env.step(action)
            total += float(info["agent_rewards"].mean())
            if terminated or truncated:
                return total / self.config.steps

    def evaluate(self) -> dict[str, Any]:
        """Deterministic episodes with the current actor: the score and the recorder's figures.

        The score (checkpoint selection) is the training scenario's evaluation return; a run
        that also trains on platoons scores the mean of it and a platoon's behind the fixed
        ``evaluation_sine_leader``, so selection sees both kinds of driving it trains for.
        """
        from cf_harness.experiment import make_experiment, run_direct
        from policies.registry import rl_controller
        policy = self.current_policy()
        score = self.evaluation_return(policy)
        parts = {}
        if self.platoon is not None:
            platoon = self.evaluation_return(policy, self.platoon, {
                "leader_profile": evaluation_sine_leader(self.platoon.built.leader_profile)})
            parts = {"eval_road_return": score, "eval_platoon_return": platoon}
            score = (score + platoon) / 2.0
        self.env.close()
        values = {"steps": self.config.steps, "target_headway": self.config.target_headway,
                  "seed": self.config.seed, **self.config.scenario_values}
        experiment = make_experiment(self.config.scenario, "idm", values)
        controller = rl_controller(self.config.agent, policy)
        experiment = dataclasses.replace(
            experiment, controllers={v: controller for v in experiment.controllers},
            controller_label=self.config.agent)
        summary = run_direct(experiment)
        figures = summary["controlled"]
        row = {"eval_return": score, "eval_collisions": summary["collisions"],
               "eval_headway_mean_s": figures["headway_mean_s"],
               "eval_jerk_abs_mean": figures["jerk_abs_mean"],
               "eval_unsafe_ttc_share": figures["unsafe_ttc_share"],
               "eval_safety_mean": figures["safety_mean"],
               "eval_speed_mean": figures["speed_mean"], **parts}
        if self.config.selection_reference:
            reference = self.reference_figures(values)
            row["eval_eligible"] = (row["eval_collisions"] == 0 and row["eval_unsafe_ttc_share"]
                                    <= reference["unsafe_ttc_share"])
        return row

    def reference_figures(self, values: dict) -> dict:
        """The selection reference model's figures on the evaluation episode (computed once):
        with ``selection_reference``, only a collision-free evaluation whose TTC < 4 s share
        is no worse than the reference's can become the selected checkpoint."""
        if self.reference is None:
            from cf_harness.experiment import make_experiment, run_direct
            summary = run_direct(make_experiment(self.config.scenario,
                                                 self.config.selection_reference, values))
            self.reference = {"model": self.config.selection_reference,
                              "collisions": summary["collisions"],
                              "unsafe_ttc_share": summary["controlled"]["unsafe_ttc_share"]}
        return self.reference

    # ------------------------------------------------------------- checkpoints
    def metadata(self, evaluation: dict | None, command: str) -> dict:
        return {
            "format": CHECKPOINT_FORMAT,
            "agent": self.kind.to_dict(),
            "algorithm": self.config.algo,
            "agents": self.agents if self.kind.centralized else 1,
            "vehicle_ids": list(self.env.ids),
            "observation": self.env.spec_.to_dict(),
            "action": {"low": -self.config.learner.max_action,
                       "high": self.config.learner.max_action, "unit": "m/s^2",
                       **self.head.to_dict()},
            "target_headway": self.config.target_headway,
            "training": self.config.to_dict(),
            "seed": self.config.seed,
            "episodes_trained": self.episode,
            "selected_at_episode": self.best_episode or self.episode,
            "env_steps": self.env_steps,
            "gradient_updates": self.learner.updates,
            "training_wall_s": self.train_seconds,
            "git_commit": git_commit(),
            "command": command,
            "initialised_from": self.initialised_from,
            "imitation": self.imitation_record,
            "selection_reference": self.reference,
            "evaluation": evaluation or {},
        }

    def current_policy(self):
        return policy_from_state(self.learner.actor.state_dict(), self.metadata(None, ""))

    def save_policy(self, path: Path, evaluation: dict | None, command: str) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().clone() for k, v in self.learner.actor.state_dict().items()}
        torch.save(state, path)
        path.with_suffix(".json").write_text(
            json.dumps(self.metadata(evaluation, command), indent=2) + "\n")

    def save_resume(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        state = {f"{name}": module.state_dict() for name, module in self.learner.modules().items()}
        torch.save({"modules": state, "episode": self.episode, "env_steps": self.env_steps,
                    "updates": self.learner.updates, "train_seconds": self.train_seconds,
                    "noise": torch.as_tensor(self.noise.state),
                    "best_return": self.best_return, "best_episode": self.best_episode,
                    "rng": json.dumps(self.rng.bit_generator.state),
                    "torch_rng": torch.get_rng_state(),
                    "imitation": json.dumps(self.imitation_record)}, self.out / "resume.pt")
        np.savez(self.out / "replay.npz", **self.buffer.state())
        kept = self.out / "demonstrations.npz"
        if self.demonstrations is not None and not kept.exists():  # they never change
            np.savez(kept, observations=self.demonstrations[0],
                     commands=self.demonstrations[1])
        (self.out / "history.json").write_text(json.dumps(self.history))

    def initialise_from(self, path: str | Path) -> None:
        """Start this (new) run from another run's networks and optimisers, not from scratch.

        The actor is the run's evaluation-selected one (``best_policy.pt``, what ``--ship``
        ships) when it has one; critics and optimisers are its last state, with this run's
        learning rates. With ``init_replay`` its replay buffer comes too, so the critics
        keep the data they were fitted on. Episodes, budget and best-checkpoint selection
        are this run's own: used to fine-tune a trained policy under a changed learner (e.g.
        the smoothness terms).
        """
        path = Path(path)
        if path.is_dir():
            path = path / "resume.pt"
        best = path.parent / "best_policy.pt"
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
            for name, module in self.learner.modules().items():
                module.load_state_dict(state["modules"][name])
            if best.exists():  # the run's selected actor, not its last one
                actor = torch.load(best, map_location="cpu", weights_only=True)
                self.learner.actor.load_state_dict(actor)
                self.learner.actor_target.load_state_dict(actor)
        except (OSError, RuntimeError, KeyError, TypeError) as error:
            raise ValueError(f"cannot initialise from {path}: {error}") from None
        self._use_configured_learning_rates()
        if self.config.init_replay:
            try:
                with np.load(path.parent / "replay.npz") as replay:
                    self.buffer.load({k: replay[k] for k in replay.files})
            except (OSError, ValueError, KeyError) as error:
                raise ValueError(f"cannot take the replay of {path.parent}: {error}") from None
        # the source's record: its final one, else (a run still going) its selected one's
        records = [path.parent / "policy.json", path.parent / "best_policy.json"]
        earlier = next((p for p in records if p.exists()), None)
        record = json.loads(earlier.read_text()) if earlier is not None else {}
        training = record.get("training", {})
        source_jerk = float(training.get("learner", {}).get("max_jerk", 0.0))
        if source_jerk != self.config.learner.max_jerk:
            raise ValueError(f"cannot initialise from {path.parent}: its actor's max_jerk is "
                             f"{source_jerk}, this run's {self.config.learner.max_jerk}")
        replay_comfort = ComfortShaping(
            training.get("comfort_weight", PAPER_COMFORT.comfort_weight),
            training.get("jerk_penalty", PAPER_COMFORT.jerk_penalty))
        if self.config.init_replay:
            self.reshape_replay_comfort(replay_comfort)
        self.initialised_from = {
            "run": str(path.parent), "env_steps": int(state.get("env_steps", 0)),
            "actor": best.name if best.exists() else "resume.pt",
            "replay_transitions": self.buffer.size if self.config.init_replay else 0,
            "replay_comfort": dataclasses.asdict(replay_comfort),
            "command": record.get("command", ""),
            "initialised_from": record.get("initialised_from")}

    def reshape_replay_comfort(self, replay_comfort: ComfortShaping) -> None:
        """Make the buffer's rewards this run's when it was filled under ``replay_comfort``:
        each transition's jerk is read from the previous_accel entries of its observation
        (the acceleration before the step) and next observation (the one applied). A CL
        row's reward is the vehicles' mean, so its change is too."""
        n = self.buffer.size
        if replay_comfort == self.config.comfort or n == 0:
            return
        spec = self.env.spec_
        column = spec.names.index("previous_accel")
        blocks = self.agents if self.kind.centralized else 1

        def accels(rows: np.ndarray) -> np.ndarray:
            return rows[:n].reshape(n, blocks, spec.size)[:, :, column] * spec.accel_scale

        change = comfort_change(accels(self.buffer.observations),
                                accels(self.buffer.next_observations), self.env.dt,
                                replay_comfort, self.config.comfort)
        self.buffer.rewards[:n] += change.mean(axis=1, keepdims=True).astype(np.float32)

    def _use_configured_learning_rates(self) -> None:
        """A loaded optimiser state carries the source run's rates; this run's config wins."""
        rates = {"actor_optimizer": self.config.learner.actor_lr,
                 "critic_optimizer": self.config.learner.critic_lr}
        for name, module in self.learner.modules().items():
            if name in rates:
                for group in module.param_groups:
                    group["lr"] = rates[name]

    def load_resume(self) -> bool:
        path = self.out / "resume.pt"
        if not path.exists():
            return False
        state = torch.load(path, map_location="cpu", weights_only=True)
        for name, module in self.learner.modules().items():
            module.load_state_dict(state["modules"][name])
        self.episode = int(state["episode"])
        self.env_steps = int(state["env_steps"])
        self.learner.updates = int(state["updates"])
        self.train_seconds = float(state["train_seconds"])
        self.best_return = float(state.get("best_return", -float("inf")))
        self.best_episode = int(state.get("best_episode", 0))
        self.noise.state = state["noise"].numpy()
        self.rng.bit_generator.state = json.loads(state["rng"])
        torch.set_rng_state(state["torch_rng"])
        self.imitation_record = json.loads(state.get("imitation", "null"))
        with np.load(self.out / "replay.npz") as replay:
            self.buffer.load({k: replay[k] for k in replay.files})
        self.history = json.loads((self.out / "history.json").read_text())
        if (self.out / "demonstrations.npz").exists():
            with np.load(self.out / "demonstrations.npz") as kept:
                self.demonstrations = (kept["observations"], kept["commands"])
        return True

    # -------------------------------------------------------------------- run
    def train(self, on_episode: Callable[[dict], None] | None = None) -> list[dict]:
        config = self.config
        self.out.mkdir(parents=True, exist_ok=True)
        log_path = self.out / "log.csv"
        board = tensorboard_writer(self.out)
        budget = config.episodes * config.steps
        if config.imitation.enabled and self.env_steps == 0 and self.initialised_from is None:
            self.imitate()
        while self.env_steps < budget:
            started = time.perf_counter()
            row = self.run_episode()
            self.train_seconds += time.perf_counter() - started
            last = self.env_steps >= budget
            if config.eval_every and (self.episode % config.eval_every == 0 or last):
                row.update(self.evaluate())
                evaluation = {k: v for k, v in row.items() if k.startswith("eval_")}
                # every evaluated actor is kept (small), to study a run after the fact
                self.save_policy(self.out / "evaluated" / f"episode_{self.episode}.pt",
                                 evaluation, self.command)
                if row["eval_return"] > self.best_return and row.get("eval_eligible", True):
                    self.best_return = row["eval_return"]
                    self.best_episode = self.episode
                    self.save_policy(self.out / "best_policy.pt", evaluation, self.command)
            row["wall_s"] = self.train_seconds
            self.history.append(row)
            self._write_log(log_path)
            if board is not None:
                for key, value in row.items():
                    if isinstance(value, (int, float)) and key != "episode":
                        board.add_scalar(key, value, self.env_steps)
            if config.save_every and self.episode % config.save_every == 0:
                self.save_resume()
            if on_episode is not None:
                on_episode(row)
        self.env.close()
        if self.platoon is not None:
            self.platoon.close()
        if board is not None:
            board.close()
        return self.history

    def _write_log(self, path: Path) -> None:
        columns: list[str] = []
        for row in self.history:
            columns += [k for k in row if k not in columns]
        with path.open("w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=columns)
            writer.writeheader()
            writer.writerows(self.history)
