"""Multi-agent car-following environment over the ``World`` (Gymnasium API).

Every controllable vehicle is an agent: the observation is an (agents x state) array, the
action an (agents,) array of accelerations in m/s^2. ``step`` returns the team reward
(the sum) as the Gymnasium reward and each agent's own reward in ``info["agent_rewards"]``.
A collision ends the episode (``terminated``) with ``collision_penalty`` for the vehicles
involved; ``info["agent_terminated"]`` says which those are (for the others the episode
was cut short, not ended: a learner may bootstrap their values). The scenario's step
budget truncates it. ``comfort`` shapes the reward's comfort term (default: the paper's
unit weight), ``reward_form`` its efficiency terms (default: eq. 16/17 as written), and
``neighbour_flags`` adds the sensed-neighbour flags to the observation, and
``follower_dropout`` (beyond the paper, for training) hides the follower from a random
share of the vehicles for a whole episode: they observe and are rewarded as if none were
sensed, so the policy learns what to do without one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np

from cf_core.vehicle_state import VehicleState
from cf_harness.settings import run_settings
from policies.inference.observation_vector import BILATERAL, ObservationSpec, vectorize
from policies.learning.reward import PAPER_COMFORT, PAPER_FORM, ComfortShaping, RewardForm, reward
from policies.observation import Observation
from sumo_bridge.scenarios import build_scenario


class CarFollowingEnv(gymnasium.Env):
    """Controllable vehicles of one scenario as agents."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        scenario: str = "ring_ramps",
        scenario_values: Mapping[str, Any] | None = None,
        observation: str = BILATERAL,
        bilateral_reward: bool = True,
        collision_penalty: float = -100.0,
        comfort: ComfortShaping = PAPER_COMFORT,
        reward_form: RewardForm = PAPER_FORM,
        neighbour_flags: bool = False,
        follower_dropout: float = 0.0,
    ) -> None:
        if not 0.0 <= follower_dropout <= 1.0:
            raise ValueError(f"follower_dropout must be within [0, 1], got {follower_dropout}")
        from sumo_bridge.world import World

        self.settings = run_settings(scenario, scenario_values or {})
        self.parameters = self.settings.scenario
        self.built = build_scenario(scenario, self.parameters, self.settings.control)
        self.world = World(self.built, self.settings.runtime)
        self.ids = self.built.controllable_ids
        self.spec_ = ObservationSpec(
            kind=observation,
            sensing_range=self.parameters.sensing_range,
            neighbour_flags=neighbour_flags,
        )
        self.bilateral_reward = bilateral_reward
        self.collision_penalty = collision_penalty
        self.comfort = comfort
        self.reward_form = reward_form
        self.target_headway = self.settings.control.target_headway
        self.dt = self.parameters.dt
        limit = max(-self.parameters.accel_min, self.parameters.accel_max)
        self.action_space: gymnasium.spaces.Box = gymnasium.spaces.Box(
            -limit, limit, shape=(len(self.ids),), dtype=np.float64
        )
        self.observation_space = gymnasium.spaces.Box(
            -np.inf, np.inf, shape=(len(self.ids), self.spec_.size), dtype=np.float64
        )
        self.follower_dropout = follower_dropout
        self._hidden: frozenset[str] = frozenset()
        self._states: dict = {}

    @property
    def states(self) -> dict:
        """Every vehicle's state now (``VehicleState`` by id)."""
        return self._states

    @property
    def hidden_followers(self) -> frozenset[str]:
        """The vehicles whose follower ``follower_dropout`` hides this episode."""
        return self._hidden

    def sensed(self, vehicle: str) -> VehicleState:
        """``vehicle``'s state as its agent senses it: its follower removed if hidden."""
        state = self._states[vehicle]
        if vehicle in self._hidden and state.has_follower:
            return dataclasses.replace(
                state, has_follower=False, follower_id="", follower_gap=0.0, follower_speed=0.0
            )
        return state

    def observations(self) -> list[Observation]:
        """Each controllable vehicle's observation now (what a classical controller reads)."""
        return [Observation.from_state(self.sensed(v), self.dt) for v in self.ids]

    def _observe(self) -> np.ndarray:
        return np.stack([vectorize(obs, self.spec_) for obs in self.observations()])

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict]:
        """Start an episode; ``options["leader_profile"]`` (a ``LeaderProfile``) replaces the
        scripted leader's speed profile for this episode (scenarios with a leader only), and
        ``options["follower_dropout"]`` the env's share of hidden followers."""
        super().reset(seed=seed)
        profile = (options or {}).get("leader_profile")
        if profile is not None and self.built.leader_id is None:
            raise ValueError(f"scenario {self.built.name} has no scripted leader")
        self.world.scenario = (
            self.built
            if profile is None
            else dataclasses.replace(self.built, leader_profile=profile)
        )
        self._states = self.world.reset(seed if seed is not None else self.parameters.seed)
        dropout = float((options or {}).get("follower_dropout", self.follower_dropout))
        self._hidden = (
            frozenset()
            if dropout <= 0.0
            else frozenset(
                v
                for v, u in zip(self.ids, self.np_random.random(len(self.ids)), strict=True)
                if u < dropout
            )
        )
        return self._observe(), {"step": 0}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        action = np.clip(
            np.asarray(action, dtype=np.float64).reshape(len(self.ids)),
            self.action_space.low,
            self.action_space.high,
        )
        previous = {v: self._states[v].accel for v in self.ids}
        outcome = self.world.step({v: float(a) for v, a in zip(self.ids, action, strict=True)})
        self._states = self.world.states()
        rewards = np.array(
            [
                reward(
                    self.sensed(v),
                    outcome.applied[v],
                    previous[v],
                    self.dt,
                    self.target_headway,
                    self.bilateral_reward,
                    self.comfort,
                    self.reward_form,
                )
                for v in self.ids
            ]
        )
        involved = {name for pair in outcome.collisions for name in pair}
        agent_terminated = np.array([v in involved for v in self.ids])
        rewards[agent_terminated] += self.collision_penalty
        terminated = bool(outcome.collisions)
        truncated = self.world.done and not terminated
        info = {
            "agent_rewards": rewards,
            "agent_terminated": agent_terminated,
            "collisions": outcome.collisions,
            "step": self.world.step_index,
            "applied": outcome.applied,
        }
        return self._observe(), float(rewards.sum()), terminated, truncated, info

    def close(self) -> None:
        self.world.close()
