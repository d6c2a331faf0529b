"""The training environments: the training scenario's, and optionally a platoon's.

A run with ``platoon_share`` > 0 also drives episodes on a platoon behind a random sine
leader; that platoon takes over the training scenario's vehicle and step physics
(``PLATOON_SHARES``), not its road, and a centralized agent's platoon has as many followers
as the agent's joint observation is sized for. Training never sees the bang-bang test
profile; evaluation uses one fixed member of the sine family.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cf_core.leader_profiles import LeaderProfile
from cf_harness.env import CarFollowingEnv
from cf_harness.protocol import Case
from cf_harness.training.config import TrainConfig
from policies.learning.agents import AgentKind

# scenario values a --platoon-share platoon takes over from the training scenario's: the
# vehicles' and the step's physics, not the road's layout or traffic
PLATOON_SHARES = (
    "dt",
    "accel_min",
    "accel_max",
    "sensing_range",
    "emergency_decel",
    "safety_shield",
    "backend",
)


def _env(config: TrainConfig, kind: AgentKind, scenario: str, values: dict) -> CarFollowingEnv:
    return CarFollowingEnv(
        scenario,
        values,
        observation=kind.observation,
        bilateral_reward=kind.bilateral_reward,
        collision_penalty=config.collision_penalty,
        comfort=config.comfort,
        reward_form=config.reward_form,
        neighbour_flags=config.neighbour_flags,
        follower_dropout=config.follower_dropout,
    )


def episode_env(config: TrainConfig, kind: AgentKind, case: Case) -> CarFollowingEnv:
    """The env of one protocol training episode (``cf_harness.protocol``)."""
    return _env(config, kind, case.scenario, case.values)


def make_env(config: TrainConfig, kind: AgentKind) -> CarFollowingEnv:
    """The training scenario's env, with the run's steps, target headway and values."""
    return _env(
        config,
        kind,
        config.scenario,
        {"steps": config.steps, "target_headway": config.target_headway, **config.scenario_values},
    )


def make_platoon(config: TrainConfig, kind: AgentKind, agents: int) -> CarFollowingEnv | None:
    """The platoon env of a run with ``platoon_share`` > 0 (else None); ``agents``: how many
    vehicles the training scenario controls."""
    if config.platoon_share <= 0.0:
        return None
    shared = {k: v for k, v in config.scenario_values.items() if k in PLATOON_SHARES}
    if kind.centralized:  # its joint observation is sized to the training scenario
        shared["num_controlled"] = agents
    return _env(
        config,
        kind,
        "platoon",
        {
            **shared,
            "steps": config.steps,
            "target_headway": config.target_headway,
            "leader_profile": "sine",
        },
    )


def random_sine_leader(base: LeaderProfile, rng: np.random.Generator) -> LeaderProfile:
    """A sinusoidal leader for one training episode: period 5–30 s, amplitude 1–5 m/s,
    starting after 5–30 s. Training never sees the bang-bang test profile."""
    return dataclasses.replace(
        base,
        kind="sine",
        period=float(rng.uniform(5.0, 30.0)),
        amplitude=float(rng.uniform(1.0, 5.0)),
        start_time=float(rng.uniform(5.0, 30.0)),
    )


def evaluation_sine_leader(base: LeaderProfile) -> LeaderProfile:
    """The fixed sinusoidal leader of the platoon evaluation (period 12 s, amplitude 3 m/s,
    from 10 s): one member of the training family, never the bang-bang test profile."""
    return dataclasses.replace(base, kind="sine", period=12.0, amplitude=3.0, start_time=10.0)


def platoon_episode(
    platoon: CarFollowingEnv, rng: np.random.Generator
) -> tuple[CarFollowingEnv, dict]:
    """The platoon and the reset options of one training episode on it."""
    profile = platoon.built.leader_profile
    assert profile is not None, "a platoon without a leader profile"
    return platoon, {"leader_profile": random_sine_leader(profile, rng)}
