"""Actor and critic networks (the authors' shape: MLP with LayerNorm; actor output scale*tanh).

The actor's tanh output becomes an acceleration through its ``ActionHead``: directly (the
paper's) or as a bounded jerk from the previous acceleration in the observation.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from policies.inference.action_head import ActionHead


def mlp(inputs: int, outputs: int, hidden: Sequence[int]) -> nn.Sequential:
    """Linear -> LayerNorm -> ReLU per hidden layer, then a linear output."""
    layers: list[nn.Module] = []
    width = inputs
    for size in hidden:
        layers += [nn.Linear(width, size), nn.LayerNorm(size), nn.ReLU()]
        width = size
    last = nn.Linear(width, outputs)
    nn.init.uniform_(last.weight, -3e-3, 3e-3)  # DDPG's small final layer: near-zero start
    nn.init.uniform_(last.bias, -3e-3, 3e-3)
    layers.append(last)
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Deterministic policy: observation -> acceleration in [-max_action, max_action]."""

    def __init__(
        self,
        observation_size: int,
        action_size: int,
        hidden: Sequence[int],
        max_action: float,
        head: ActionHead | None = None,
    ) -> None:
        super().__init__()
        self.body = mlp(observation_size, action_size, hidden)
        self.register_buffer("action_scale", torch.tensor(float(max_action)))
        self.head = head or ActionHead(max_action=float(max_action))

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        accelerations: torch.Tensor = self.head.accelerations(
            torch.tanh(self.body(observation)), observation, torch.clamp, torch.where
        )
        return accelerations


class Critic(nn.Module):
    """Q(observation, action)."""

    def __init__(self, observation_size: int, action_size: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.body = mlp(observation_size + action_size, 1, hidden)

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        q_value: torch.Tensor = self.body(torch.cat([observation, action], dim=-1))
        return q_value
