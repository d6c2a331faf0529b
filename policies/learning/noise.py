"""Ornstein-Uhlenbeck exploration noise (the authors' DDPG setup), one process per action."""

from __future__ import annotations

import numpy as np


class OrnsteinUhlenbeck:
    """dx = theta (mu - x) dt + sigma sqrt(dt) dW, in units of the action."""

    def __init__(self, size: int, sigma: float, theta: float = 0.15, dt: float = 1.0) -> None:
        self.size, self.sigma, self.theta, self.dt = size, sigma, theta, dt
        self.state = np.zeros(size)

    def reset(self) -> None:
        self.state = np.zeros(self.size)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        self.state = (
            self.state
            - self.theta * self.state * self.dt
            + self.sigma * np.sqrt(self.dt) * rng.standard_normal(self.size)
        )
        return self.state.copy()
