"""Scoring a controller on the validation set, one rule for every choice made on it.

A controller is scored by driving the learning environment (``cf_harness.env``) on each
validation case (``cf_harness.protocol``) with its deterministic commands: the score is the
mean per-vehicle reward per step (eq. 17 for a bilateral reward, eq. 16 otherwise, unit
weights; a collision ends the case with its penalty), averaged over the cases; the
recorder's figures come from the same steps. A candidate is *eligible* when it has no
collision and its share of steps at TTC < 4 s is no larger than the reference model's on
the same cases. Checkpoint selection (``cf_harness.training.evaluation``) and the tuned
classical baselines (``scripts/tune.py``, ``cf_harness.tuning``) both take the highest
score among the eligible ones,
or, when there is none, among the collision-free ones (``selection_key``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cf_harness.env import CarFollowingEnv
from cf_harness.experiment import new_metrics, split_values
from cf_harness.protocol import Case
from policies.figures import COLLISIONS, HEADWAY, JERK, SPEED, UNSAFE_TTC
from policies.inference.policy import LoadedPolicy
from policies.learning.reward import PAPER_COMFORT, PAPER_FORM, ComfortShaping, RewardForm
from policies.registry import make_controller

# actions of every controllable vehicle of ``env`` from its observation array
Actor = Callable[[CarFollowingEnv, np.ndarray], np.ndarray]
# the recorder's figures a validation score carries (policies.figures)
FIGURES = tuple(f.key for f in (HEADWAY, JERK, UNSAFE_TTC, SPEED))


@dataclass(frozen=True)
class RewardSettings:
    """The reward the score is in: eq. 17 (bilateral) or 16, its comfort shaping, penalty."""

    observation: str
    bilateral_reward: bool = True
    comfort: ComfortShaping = PAPER_COMFORT
    collision_penalty: float = -100.0
    reward_form: RewardForm = PAPER_FORM
    neighbour_flags: bool = False


def case_score(case: Case, actor: Actor, reward: RewardSettings) -> dict[str, Any]:
    """One validation case: its score, collisions and the recorder's figures."""
    scenario_values, _ = split_values(case.values)
    env = CarFollowingEnv(
        case.scenario,
        scenario_values,
        observation=reward.observation,
        bilateral_reward=reward.bilateral_reward,
        collision_penalty=reward.collision_penalty,
        comfort=reward.comfort,
        reward_form=reward.reward_form,
        neighbour_flags=reward.neighbour_flags,
    )
    metrics = new_metrics(env.built)
    try:
        observation, _ = env.reset(seed=env.parameters.seed)
        total, collisions = 0.0, 0
        while True:
            step, states = env.world.step_index, env.states
            observation, _, terminated, truncated, info = env.step(actor(env, observation))
            metrics.add_step(step, states, info["applied"])
            total += float(info["agent_rewards"].mean())
            collisions += len(info["collisions"])
            if terminated or truncated:
                break
    finally:
        env.close()
    figures: Mapping[str, Any] = metrics.summary()["controlled"]
    return {
        "label": case.label,
        "score": total / env.parameters.steps,
        COLLISIONS.key: collisions,
        **{name: figures[name] for name in FIGURES},
    }


def validation_score(
    cases: Sequence[Case],
    actor: Actor,
    reward: RewardSettings,
    after_case: Callable[[int, list[dict[str, Any]]], None] | None = None,
) -> dict[str, Any]:
    """The mean score over ``cases``, total collisions, mean figures, and each case's
    (``after_case`` sees the index and the cases' results so far, and may raise to stop)."""
    parts: list[dict[str, Any]] = []
    for index, case in enumerate(cases):
        parts.append(case_score(case, actor, reward))
        if after_case is not None:
            after_case(index, parts)
    out: dict[str, Any] = {
        "score": float(np.mean([p["score"] for p in parts])),
        COLLISIONS.key: sum(p[COLLISIONS.key] for p in parts),
    }
    for name in FIGURES:
        values = [p[name] for p in parts if p[name] is not None]
        out[name] = float(np.mean(values)) if values else None
    out["cases"] = parts
    return out


def eligible(candidate: dict[str, Any], reference: dict[str, Any]) -> bool:
    """No collision, and no larger a TTC < 4 s share than the reference on the same cases."""
    return candidate[COLLISIONS.key] == 0 and (candidate[UNSAFE_TTC.key] or 0.0) <= (
        reference[UNSAFE_TTC.key] or 0.0
    )


# the "sane" rule's absolute thresholds: no single vehicle-step can decide them
SANE_UNSAFE_TTC_SHARE = 0.005  # at most 0.5 % of the vehicle-steps at TTC < 4 s
SANE_HEADWAY_TOLERANCE = 0.5  # mean headway within 50 % of the target
SANE_SPEED_SHARE = 0.9  # mean speed at least 90 % of the reference model's

REFERENCE_RULE = "reference"
SANE_RULE = "sane"
SELECTION_RULES = (REFERENCE_RULE, SANE_RULE)


def sane(
    candidate: dict[str, Any], reference: dict[str, Any] | None, target_headway: float
) -> bool:
    """The "sane" rule's eligibility: no collision, a TTC < 4 s share at most
    ``SANE_UNSAFE_TTC_SHARE``, a mean headway within ``SANE_HEADWAY_TOLERANCE`` of the
    target (neither timid nor tailgating) and a mean speed at least ``SANE_SPEED_SHARE`` of
    the reference model's on the same cases (no reference: no speed check)."""
    headway = candidate[HEADWAY.key]
    speed_ok = (
        reference is None
        or reference.get(SPEED.key) is None
        or ((candidate[SPEED.key] or 0.0) >= SANE_SPEED_SHARE * reference[SPEED.key])
    )
    return (
        candidate[COLLISIONS.key] == 0
        and (candidate[UNSAFE_TTC.key] or 0.0) <= SANE_UNSAFE_TTC_SHARE
        and headway is not None
        and abs(headway - target_headway) <= SANE_HEADWAY_TOLERANCE * target_headway
        and speed_ok
    )


def selection_key(
    candidate: dict[str, Any],
    reference: dict[str, Any] | None,
    rule: str = REFERENCE_RULE,
    target_headway: float | None = None,
) -> tuple[int, float]:
    """What selection maximises: first the tier (2 eligible, 1 collision-free, 0 neither;
    without a reference collision-free counts as eligible), then the score. So the best
    eligible candidate wins, and when none is eligible the best collision-free one (its
    record says which tier it reached). ``rule`` "sane" makes eligibility ``sane`` (absolute
    thresholds at ``target_headway``) instead of ``eligible`` against the reference."""
    if candidate[COLLISIONS.key] > 0:
        tier = 0
    elif rule == SANE_RULE:
        if target_headway is None:
            raise ValueError("the sane selection rule needs the target headway")
        tier = 2 if sane(candidate, reference, target_headway) else 1
    else:
        tier = 2 if reference is None or eligible(candidate, reference) else 1
    return tier, candidate["score"]


def classical_actor(model: str, values: dict[str, Any] | None = None) -> Actor:
    """An actor that drives every vehicle with the classical ``model`` (``values``: its
    parameters), bound to each case's target headway."""
    bound: dict[str, Any] = {}

    def act(env: CarFollowingEnv, observation: np.ndarray) -> np.ndarray:
        if bound.get("env") is not env:
            bound["env"] = env
            bound["controller"] = make_controller(model, values, target_headway=env.target_headway)
        controller = bound["controller"]
        return np.array([controller.command(obs) for obs in env.observations()])

    return act


def policy_actor(policy: LoadedPolicy) -> Actor:
    """An actor that drives with a learned policy: a decentralized one row by row, a
    centralized one on the joint observation (the case must have as many vehicles as it)."""

    def act(env: CarFollowingEnv, observation: np.ndarray) -> np.ndarray:
        if policy.centralized:
            return policy.act(observation.reshape(1, -1))[0]
        return policy.act(observation)[:, 0]

    return act
