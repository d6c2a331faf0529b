"""DDPG (Lillicrap et al. 2016, the paper's learner) and TD3 (Fujimoto et al. 2018).

Each is a small class: networks, optimisers and one ``update`` on a sampled batch. TD3 is
written out on its own (twin critics, target policy smoothing, delayed actor updates),
not as DDPG with switches.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn

from policies.inference.action_head import ActionHead
from policies.learning.learner_config import LearnerConfig
from policies.learning.networks import Actor, Critic

if TYPE_CHECKING:
    from torch.optim.optimizer import ParamsT


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target <- tau * source + (1 - tau) * target, every parameter in one multi-tensor op."""
    with torch.no_grad():
        torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), tau)


def adam(parameters: ParamsT, **settings: Any) -> torch.optim.Adam:
    """Adam with PyTorch's fused kernel: one native call per tensor for the whole step, with
    the bias corrections computed inside it (the default CPU path runs a dozen small ops per
    tensor from Python; its multi-tensor path still spends half its time on Python-side
    step counts and casts: 13 % of an update, measured in docs/PERFORMANCE.md)."""
    return torch.optim.Adam(parameters, fused=True, **settings)


def _tensors(batch: Sequence[np.ndarray]) -> list[torch.Tensor]:
    return [torch.from_numpy(np.ascontiguousarray(x)) for x in batch]


def actor_and_smoothness(
    actor: nn.Module,
    observation: torch.Tensor,
    next_observation: torch.Tensor,
    config: LearnerConfig,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The actor's actions on ``observation`` and its action-smoothness penalty (CAPS,
    Mysore et al. 2021, and a gain term), from one forward pass over the stacked batches.

    The rewards' comfort term (eq. 15, jerk²/3600) is too small to stop a policy from
    alternating its action step by step; this term penalises, in units of the action
    bound, how much the action changes from one state to the next (temporal), under a
    small perturbation of the state (spatial), and the squared gradient of the action with
    respect to the (normalised) state: the policy's feedback gains. Squaring makes the
    gain term bite where the policy is steepest, at the switching surfaces where it
    chatters. It shapes the learner, not the reward. The actor's rows are independent
    (LayerNorm normalises each row), so one pass over [states; next states; perturbed
    states] gives the same actions as three, for a third of the Python calls.
    """
    if config.jacobian_smoothness != 0.0:
        observation = observation.detach().requires_grad_(True)
    batches = [observation]
    if config.temporal_smoothness != 0.0:
        batches.append(next_observation)
    if config.spatial_smoothness != 0.0:
        batches.append(observation + torch.randn_like(observation) * config.smoothness_sigma)
    outputs = actor(torch.cat(batches)) if len(batches) > 1 else actor(observation)
    action, *others = outputs.split(len(observation))
    penalty = torch.zeros(())
    if config.temporal_smoothness != 0.0:
        temporal = (action - others.pop(0)).abs().mean()
        penalty = penalty + config.temporal_smoothness * temporal / config.max_action
    if config.spatial_smoothness != 0.0:
        spatial = (action - others.pop(0)).abs().mean()
        penalty = penalty + config.spatial_smoothness * spatial / config.max_action
    if config.jacobian_smoothness != 0.0:
        (gradient,) = torch.autograd.grad(action.sum(), observation, create_graph=True)
        gains = gradient.pow(2).sum(dim=-1).mean()
        penalty = penalty + config.jacobian_smoothness * gains / config.max_action**2
    return action, penalty


def smoothness_penalty(
    actor: nn.Module,
    observation: torch.Tensor,
    next_observation: torch.Tensor,
    config: LearnerConfig,
) -> torch.Tensor:
    """The actor's action-smoothness penalty alone (see ``actor_and_smoothness``)."""
    return actor_and_smoothness(actor, observation, next_observation, config)[1]


def actor_objective(
    q_values: torch.Tensor,
    smoothness: torch.Tensor,
    actor: nn.Module,
    anchor: Sequence[np.ndarray] | None,
    config: LearnerConfig,
) -> torch.Tensor:
    """The actor's loss: -Q (with ``normalise_q``: -Q / mean |Q|), the smoothness penalty
    and the imitation term. Normalised, the penalties' weights are relative to a
    unit-scale value, so eq. 17 (about twice eq. 16's values) is not restrained half as
    much by the same weights."""
    if config.normalise_q:
        scale = q_values.abs().mean().detach().clamp_min(1e-6)
        return (
            -q_values.mean() / scale
            + smoothness
            + imitation_penalty(actor, torch.ones_like(q_values), anchor, config)
        )
    return -q_values.mean() + smoothness + imitation_penalty(actor, q_values, anchor, config)


def imitation_penalty(
    actor: nn.Module,
    q_values: torch.Tensor,
    anchor: Sequence[np.ndarray] | None,
    config: LearnerConfig,
) -> torch.Tensor:
    """Behaviour-cloning term of TD3+BC (Fujimoto and Gu 2021): the squared distance, in units
    of the action bound, between the actor's and the demonstrator's commands on a batch of
    demonstration states (``anchor``), times the batch's mean |Q| (not differentiated) so
    ``imitation_weight`` is relative to the critic's scale. It keeps a cloned actor from
    chasing the errors of a young critic while RL changes it where the value is clear."""
    if anchor is None or config.imitation_weight == 0.0:
        return torch.zeros(())
    observation, command = _tensors(anchor)
    distance = (actor(observation) - command).pow(2).mean() / config.max_action**2
    penalty: torch.Tensor = config.imitation_weight * q_values.abs().mean().detach() * distance
    return penalty


class DDPG:
    """Deep deterministic policy gradient."""

    name = "ddpg"

    def __init__(
        self,
        observation_size: int,
        action_size: int,
        config: LearnerConfig,
        head: ActionHead | None = None,
    ) -> None:
        self.config = config
        self.actor = Actor(observation_size, action_size, config.hidden, config.max_action, head)
        self.critic = Critic(observation_size, action_size, config.hidden)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_target = copy.deepcopy(self.critic)
        self.actor_optimizer = adam(self.actor.parameters(), lr=config.actor_lr)
        self.critic_optimizer = adam(
            self.critic.parameters(), lr=config.critic_lr, weight_decay=config.critic_weight_decay
        )
        self.updates = 0

    def update(
        self,
        batch: Sequence[np.ndarray],
        train_actor: bool = True,
        anchor: Sequence[np.ndarray] | None = None,
    ) -> dict[str, float]:
        """One update; ``train_actor`` False fits the critic to the current actor only;
        ``anchor`` (demonstration states, commands) feeds the imitation term."""
        observation, action, reward, next_observation, done = _tensors(batch)
        with torch.no_grad():
            next_q = self.critic_target(next_observation, self.actor_target(next_observation))
            target = reward + self.config.gamma * (1.0 - done) * next_q
        critic_loss = nn.functional.mse_loss(self.critic(observation, action), target)
        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        self.critic_optimizer.step()
        if not train_actor:
            soft_update(self.critic_target, self.critic, self.config.tau)
            self.updates += 1
            return {"critic_loss": critic_loss.item()}
        action, smoothness = actor_and_smoothness(
            self.actor, observation, next_observation, self.config
        )
        q_values = self.critic(observation, action)
        actor_loss = actor_objective(q_values, smoothness, self.actor, anchor, self.config)
        self.actor_optimizer.zero_grad()
        actor_loss.backward()
        self.actor_optimizer.step()
        soft_update(self.actor_target, self.actor, self.config.tau)
        soft_update(self.critic_target, self.critic, self.config.tau)
        self.updates += 1
        return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item()}

    def modules(self) -> dict[str, nn.Module | torch.optim.Optimizer]:
        return {
            "actor": self.actor,
            "critic": self.critic,
            "actor_target": self.actor_target,
            "critic_target": self.critic_target,
            "actor_optimizer": self.actor_optimizer,
            "critic_optimizer": self.critic_optimizer,
        }


class TD3:
    """Twin delayed DDPG."""

    name = "td3"

    def __init__(
        self,
        observation_size: int,
        action_size: int,
        config: LearnerConfig,
        head: ActionHead | None = None,
    ) -> None:
        self.config = config
        self.actor = Actor(observation_size, action_size, config.hidden, config.max_action, head)
        self.critic_1 = Critic(observation_size, action_size, config.hidden)
        self.critic_2 = Critic(observation_size, action_size, config.hidden)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_1_target = copy.deepcopy(self.critic_1)
        self.critic_2_target = copy.deepcopy(self.critic_2)
        self.actor_optimizer = adam(self.actor.parameters(), lr=config.actor_lr)
        self.critic_optimizer = adam(
            [*self.critic_1.parameters(), *self.critic_2.parameters()], lr=config.critic_lr
        )
        self.updates = 0
        self._last_actor_loss = 0.0
        self._last_q_abs = 0.0

    def update(
        self,
        batch: Sequence[np.ndarray],
        train_actor: bool = True,
        anchor: Sequence[np.ndarray] | None = None,
    ) -> dict[str, float]:
        """One update; ``train_actor`` False fits the critics to the current actor only;
        ``anchor`` (demonstration states, commands) feeds the imitation term."""
        observation, action, reward, next_observation, done = _tensors(batch)
        max_action = self.config.max_action
        with torch.no_grad():
            noise = (torch.randn_like(action) * self.config.policy_noise * max_action).clamp(
                -self.config.noise_clip * max_action, self.config.noise_clip * max_action
            )
            next_action = (self.actor_target(next_observation) + noise).clamp(
                -max_action, max_action
            )
            next_q = torch.min(
                self.critic_1_target(next_observation, next_action),
                self.critic_2_target(next_observation, next_action),
            )
            target = reward + self.config.gamma * (1.0 - done) * next_q
        critic_loss = nn.functional.mse_loss(
            self.critic_1(observation, action), target
        ) + nn.functional.mse_loss(self.critic_2(observation, action), target)
        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        self.critic_optimizer.step()
        self.updates += 1
        if not train_actor:
            soft_update(self.critic_1_target, self.critic_1, self.config.tau)
            soft_update(self.critic_2_target, self.critic_2, self.config.tau)
            return {"critic_loss": critic_loss.item()}
        if self.updates % self.config.policy_delay == 0:
            action, smoothness = actor_and_smoothness(
                self.actor, observation, next_observation, self.config
            )
            q_values = self.critic_1(observation, action)
            actor_loss = actor_objective(q_values, smoothness, self.actor, anchor, self.config)
            self._last_q_abs = q_values.abs().mean().item()
            self.actor_optimizer.zero_grad()
            actor_loss.backward()
            self.actor_optimizer.step()
            self._last_actor_loss = actor_loss.item()
            soft_update(self.actor_target, self.actor, self.config.tau)
            soft_update(self.critic_1_target, self.critic_1, self.config.tau)
            soft_update(self.critic_2_target, self.critic_2, self.config.tau)
        return {
            "critic_loss": critic_loss.item(),
            "actor_loss": self._last_actor_loss,
            "q_abs_mean": self._last_q_abs,
        }

    def modules(self) -> dict[str, nn.Module | torch.optim.Optimizer]:
        return {
            "actor": self.actor,
            "critic_1": self.critic_1,
            "critic_2": self.critic_2,
            "actor_target": self.actor_target,
            "critic_1_target": self.critic_1_target,
            "critic_2_target": self.critic_2_target,
            "actor_optimizer": self.actor_optimizer,
            "critic_optimizer": self.critic_optimizer,
        }


LEARNERS: dict[str, type[DDPG] | type[TD3]] = {"ddpg": DDPG, "td3": TD3}
