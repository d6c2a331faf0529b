"""A fixed-size replay buffer of transitions in numpy arrays."""

from __future__ import annotations

import numpy as np


class ReplayBuffer:
    """Ring buffer of (observation, action, reward, next observation, done)."""

    def __init__(self, capacity: int, observation_size: int, action_size: int) -> None:
        self.capacity = capacity
        self.observations = np.zeros((capacity, observation_size), dtype=np.float32)
        self.actions = np.zeros((capacity, action_size), dtype=np.float32)
        self.rewards = np.zeros((capacity, 1), dtype=np.float32)
        self.next_observations = np.zeros((capacity, observation_size), dtype=np.float32)
        self.dones = np.zeros((capacity, 1), dtype=np.float32)
        self.size = 0
        self.position = 0

    def add_batch(
        self,
        observations: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_observations: np.ndarray,
        dones: np.ndarray,
    ) -> None:
        """Add rows (one per transition)."""
        for row in range(len(observations)):
            i = self.position
            self.observations[i] = observations[row]
            self.actions[i] = actions[row]
            self.rewards[i] = rewards[row]
            self.next_observations[i] = next_observations[row]
            self.dones[i] = dones[row]
            self.position = (i + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        index = rng.integers(0, self.size, size=batch_size)
        return (
            self.observations[index],
            self.actions[index],
            self.rewards[index],
            self.next_observations[index],
            self.dones[index],
        )

    def state(self) -> dict[str, np.ndarray]:
        """The filled part, for resumable checkpoints."""
        n = self.size
        return {
            "observations": self.observations[:n],
            "actions": self.actions[:n],
            "rewards": self.rewards[:n],
            "next_observations": self.next_observations[:n],
            "dones": self.dones[:n],
            "position": np.asarray(self.position),
        }

    def load(self, state: dict[str, np.ndarray]) -> None:
        n = len(state["observations"])
        for name in ("observations", "actions", "rewards", "next_observations", "dones"):
            getattr(self, name)[:n] = state[name]
        self.size = n
        self.position = int(state["position"])
