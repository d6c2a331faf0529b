"""Actor and critic networks (the authors' shape: MLP with LayerNorm; actor output scale*tanh)."""
from __future__ import annotations

from typing import Sequence

import torch
from torch import nn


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
    """Deterministic policy: observation -> action in [-max_action, max_action]."""

    def __init__(self, observation_size: int, action_size: int, hidden: Sequence[int],
                 max_action: float) -> None:
        super().__init__()
        self.body = mlp(observation_size, action_size, hidden)
        self.register_buffer("action_scale", torch.tensor(float(max_action)))

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.action_scale * torch.tanh(self.body(observation))


class Critic(nn.Module):
    """Q(observation, action)."""

    def __init__(self, observation_size: int, action_size: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.body = mlp(observation_size + action_size, 1, hidden)

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.body(torch.cat([observation, action], dim=-1))
