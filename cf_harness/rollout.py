"""Drive the learning environment with a registry controller: the reward it would train on.

Answers whether the reward itself prefers one way of driving over another (e.g. a learned
policy's or a smooth linear model's), with exactly the terms the learners see.
"""

from __future__ import annotations

import numpy as np

from cf_core.parameters import ParameterError
from cf_harness.env import CarFollowingEnv
from cf_harness.experiment import make_experiment, split_values
from policies.learning.reward import ComfortShaping


def episode_rewards(
    scenario: str, controller: str, values: dict, bilateral: bool, comfort: ComfortShaping
) -> tuple[list[str], np.ndarray, int, int]:
    """(vehicle ids, each vehicle's summed reward, steps, collisions) of one episode."""
    experiment = make_experiment(scenario, controller, values)
    controllers = experiment.controllers
    if any(c.drives_itself or c.joint for c in controllers.values()):
        raise ParameterError(
            f"{controller}: needs a model that commands each vehicle on "
            "its own observation (not sumo, not a centralized policy)"
        )
    scenario_values, _ = split_values(values)
    env = CarFollowingEnv(scenario, scenario_values, bilateral_reward=bilateral, comfort=comfort)
    try:
        env.reset(seed=experiment.scenario.seed)
        totals, steps, collisions = np.zeros(len(env.ids)), 0, 0
        while True:
            commands = [
                controllers[v].command(obs)
                for v, obs in zip(env.ids, env.observations(), strict=True)
            ]
            _, _, terminated, truncated, info = env.step(np.asarray(commands))
            totals += info["agent_rewards"]
            collisions += len(info["collisions"])
            steps += 1
            if terminated or truncated:
                return list(env.ids), totals, steps, collisions
    finally:
        env.close()
