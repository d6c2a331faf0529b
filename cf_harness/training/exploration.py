"""Acting while training: the actor's output head and the exploration noise added to it.

Rule: the explored action is the actor's plus Gaussian noise (TD3's, ``exploration_sigma``
x the action bound per vehicle and step) or Ornstein-Uhlenbeck noise (DDPG's, one process
per vehicle, reset every episode); a jerk head's exploration stays within its jerk bound
around the previous acceleration, a residual head's within its bound around its linear
law; every action is clipped to the action bound.
"""

from __future__ import annotations

import numpy as np

from cf_harness.env import CarFollowingEnv
from cf_harness.training.config import TrainConfig
from policies.inference.action_head import ACCELERATION, JERK, RESIDUAL, ActionHead
from policies.learning.learner_config import LearnerConfig
from policies.learning.noise import OrnsteinUhlenbeck


def action_head(learner: LearnerConfig, env: CarFollowingEnv) -> ActionHead:
    """The paper's acceleration output, or the jerk head (``learner.max_jerk`` > 0), or the
    residual head (``learner.residual_bound`` > 0) on the run's target headway."""
    spec = env.spec_
    kind = (
        JERK
        if learner.max_jerk > 0.0
        else RESIDUAL
        if learner.residual_bound > 0.0
        else ACCELERATION
    )
    return ActionHead(
        kind,
        learner.max_action,
        learner.max_jerk,
        env.dt,
        spec.size,
        spec.names.index("previous_accel"),
        spec.accel_scale,
        free_road_gain=learner.free_road_gain,
        speed_scale=spec.speed_scale,
        no_leader_gap=spec.sensing_range / spec.gap_scale,
        leader_gap_column=spec.names.index("leader_gap"),
        target_speed_column=spec.names.index("target_speed"),
        leader_flag_column=(spec.names.index("has_leader") if spec.neighbour_flags else -1),
        residual_bound=learner.residual_bound,
        residual_gap_gain=learner.residual_gains[0],
        residual_speed_gain=learner.residual_gains[1],
        residual_time_headway=(
            (learner.residual_time_headway or env.target_headway) if kind == RESIDUAL else 0.0
        ),
        gap_scale=spec.gap_scale,
        relative_speed_scale=spec.relative_speed_scale,
        leader_speed_column=spec.names.index("leader_relative_speed"),
    )


class Exploration:
    """The noise of one run: ``perturb`` an action of ``n`` vehicles, ``reset`` per episode."""

    def __init__(self, config: TrainConfig, head: ActionHead, vehicles: int) -> None:
        self.kind, self.head = config.exploration, head
        self.scale = config.exploration_sigma * config.learner.max_action
        self.noise = OrnsteinUhlenbeck(vehicles, self.scale)

    def reset(self) -> None:
        self.noise.reset()

    def perturb(
        self, action: np.ndarray, observation: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """``action`` plus noise; ``observation`` (the actor's input) bounds a jerk head's."""
        n = len(action)
        if self.kind == "ou":
            action = action + self.noise.sample(rng)[:n]
        else:
            action = action + self.scale * rng.standard_normal(n)
        if self.head.kind == JERK:  # exploration stays within the jerk bound
            previous = self.head.previous_accels(observation).reshape(n)
            action = np.clip(
                action, previous - self.head.step_change, previous + self.head.step_change
            )
        elif self.head.kind == RESIDUAL:  # and a residual head's within its bound
            base = self.head.base_accels(observation, np.clip, np.where).reshape(n)
            bound = self.head.residual_bound
            action = np.clip(action, base - bound, base + bound)
        return action
