"""Imitation warm start (beyond the paper): clone a classical controller into the actor.

A deep-RL actor trained from scratch on the paper's reward ends up tracking its leader
tightly: in the bang-bang platoon its first follower passes on most of the leader's jerk,
although a low-gain linear CFM earns more of that same reward there (docs/LEARNING_LOG.md).
Starting the actor from such a smooth demonstrator, and the critic from the
demonstrator's own driving, lets reinforcement learning begin at a smooth policy and
learn what the demonstrator lacks (braking for merges) instead of rediscovering
smoothness. The demonstrations are driven with exploration noise so the clone also sees
states off the demonstrator's path; the targets are the demonstrator's clean commands.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from cf_core.parameters import ParameterError, parameter
from policies.observation import Observation

if TYPE_CHECKING:
    from torch import nn


@dataclass(frozen=True)
class ImitationConfig:
    """Which controller to clone, and how much (its ``parameter`` fields are train.py options)."""

    model: str = parameter(
        "",
        "beyond the paper: before RL, clone "
        "this classical model (e.g. cfm) into the actor from demonstration episodes, which "
        "also seed the replay buffer and fit the critics (off: from scratch)",
        flag="--imitate",
        metavar="MODEL",
    )  # "" = no imitation (the paper's)
    parameters: dict[str, Any] = parameter(
        {},
        "a parameter of the --imitate model (e.g. "
        "gap_gain:=0.05); its time_headway defaults to the target",
        flag="--imitate-param",
    )
    episodes: int = parameter(
        4,
        "demonstration episodes (each --steps long; they count toward the budget)",
        flag="--imitate-episodes",
    )
    noise: float = 0.1  # Gaussian noise on the applied command, x action bound
    epochs: int = parameter(
        30,
        "passes of the behaviour-cloning "
        "fit over the demonstrations (a centralized agent has one joint sample per step, so "
        "it gets fewer gradient steps per pass)",
        flag="--clone-epochs",
        metavar="N",
    )
    critic_updates: int = parameter(
        5000,
        "critic-only updates on the demonstrations after cloning",
        flag="--critic-warmup",
        metavar="N",
    )

    @property
    def enabled(self) -> bool:
        return bool(self.model)


@dataclass
class Demonstrations:
    """States the demonstrator drove through and its clean commands there."""

    observations: list[np.ndarray] = field(default_factory=list)
    commands: list[np.ndarray] = field(default_factory=list)

    def add(self, observation: np.ndarray, command: np.ndarray) -> None:
        self.observations.append(np.asarray(observation, dtype=np.float32))
        self.commands.append(np.asarray(command, dtype=np.float32))

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate(self.observations), np.concatenate(self.commands)


def make_demonstrator(model: str, parameters: dict[str, Any], target_headway: float) -> Any:
    """The registry controller to imitate; ParameterError (one line) unless it is a classical
    model that commands accelerations (not ``sumo``, not a learned policy)."""
    from policies.registry import make_controller

    controller = make_controller(model, parameters, target_headway)
    if controller.policy is not None or controller.drives_itself:
        raise ParameterError(
            f"cannot imitate {model}: imitation needs a classical model that commands accelerations"
        )
    return controller


def demonstrator_commands(
    controller: Any, observations: list[Observation], bound: float
) -> np.ndarray:
    """The demonstrator's command for each vehicle, within the action bound."""
    commands: np.ndarray = np.clip([controller.command(obs) for obs in observations], -bound, bound)
    return commands


def clone(
    actor: nn.Module,
    observations: np.ndarray,
    commands: np.ndarray,
    epochs: int,
    rng: np.random.Generator,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
) -> float:
    """Fit ``actor`` to the commands by mean squared error; returns the last epoch's loss."""
    import torch  # here: ImitationConfig is read by processes that never clone (env workers)
    from torch import nn

    optimizer = torch.optim.Adam(actor.parameters(), lr=learning_rate)
    x = torch.from_numpy(np.ascontiguousarray(observations, dtype=np.float32))
    y = torch.from_numpy(np.ascontiguousarray(commands, dtype=np.float32))
    loss_value = float("nan")
    for _ in range(epochs):
        order = torch.from_numpy(rng.permutation(len(x)))
        total, count = 0.0, 0
        for start in range(0, len(x), batch_size):
            index = order[start : start + batch_size]
            loss = nn.functional.mse_loss(actor(x[index]), y[index])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item() * len(index)
            count += len(index)
        loss_value = total / count
    return loss_value
