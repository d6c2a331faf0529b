"""Trained deep-RL controllers (``cfm_clrl``, ``bcm_clrl``, ``bcm_dlrl``, ``cfm_dlrl`` and the
ablation's ``bcm_dlrl_eq16``, ``cfm_dlrl_eq17``) for the registry.

The checkpoint is chosen by the ``checkpoint`` parameter or, when that is empty, the
shipped one of this agent whose target headway matches ``time_headway`` (the scenario's
``target_headway``). A centralized (CL) policy acts on the joint observation of a group of
vehicles and each vehicle takes its share of the joint action. The groups are fixed by
index, ``av_0 … av_{n-1}`` in blocks of the policy's training size (``group_members``),
the same in-process and in the graph; a member that is not in the network (it has left,
or the last block is short) is an empty row.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cf_core.parameters import ParameterError, parameter
from cf_core.vehicle_state import VehicleState
from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S
from policies.inference.observation_vector import vectorize
from policies.inference.policy import LoadedPolicy, load_policy
from policies.observation import Observation

CHECKPOINT_DIR = Path(__file__).resolve().parent.parent / "checkpoints"
# the agents of policies.learning.agents.AGENTS (a test keeps the two the same)
LEARNED_MODELS = ("cfm_clrl", "bcm_clrl", "bcm_dlrl", "cfm_dlrl", "bcm_dlrl_eq16", "cfm_dlrl_eq17")


@dataclass(frozen=True)
class RLParameters:
    """Which trained policy drives."""

    checkpoint: str = parameter(
        "", "policy checkpoint (.pt with its .json); empty: the shipped one for time_headway"
    )
    time_headway: float = parameter(
        HUMAN_TIME_HEADWAY_S,
        "target headway the policy was trained for (s); selects the shipped checkpoint",
        minimum=0.1,
        maximum=5.0,
    )


def default_checkpoint_path(agent: str, time_headway: float) -> Path:
    """Where the agent's default checkpoint for a target headway lives (it may not exist):
    ``policies/checkpoints/<agent>_h<T>.pt``."""
    return CHECKPOINT_DIR / f"{agent}_h{time_headway:.2f}.pt"


def shipped_checkpoint(agent: str, time_headway: float) -> Path:
    """``policies/checkpoints/<agent>_h<T>.pt``; ParameterError naming what exists."""
    path = default_checkpoint_path(agent, time_headway)
    if not path.exists():
        have = sorted(p.name for p in CHECKPOINT_DIR.glob(f"{agent}_h*.pt"))
        raise ParameterError(
            f"no shipped {agent} checkpoint for target headway "
            f"{time_headway:.2f} s (have: {', '.join(have) or 'none'})"
        )
    return path


def shipped_models(time_headway: float) -> list[str]:
    """The learned models that have a shipped checkpoint for ``time_headway``."""
    return [
        name
        for name in LEARNED_MODELS
        if (CHECKPOINT_DIR / f"{name}_h{time_headway:.2f}.pt").exists()
    ]


def resolve_policy(agent: str, parameters: RLParameters) -> LoadedPolicy:
    """Load the policy the parameters name, checking it is of the right agent; warn when a
    named checkpoint was trained for another target headway than ``time_headway`` (allowed:
    the physics are the same, only the target differs, but it is easy to do by mistake)."""
    path = (
        Path(parameters.checkpoint)
        if parameters.checkpoint
        else shipped_checkpoint(agent, parameters.time_headway)
    )
    policy = load_policy(path)
    trained_as = policy.metadata["agent"]["name"]
    if trained_as != agent:
        raise ParameterError(f"checkpoint {path.name} is a {trained_as} policy, not {agent}")
    trained_for = policy.metadata.get("target_headway")
    if trained_for is not None and abs(trained_for - parameters.time_headway) > 1e-6:
        warnings.warn(
            f"checkpoint {path.name} was trained for target headway "
            f"{trained_for:.2f} s; this scenario's is {parameters.time_headway:.2f} s",
            stacklevel=2,
        )
    return policy


def group_members(vehicle_id: str, size: int, num_controlled: int) -> list[str]:
    """The block of ``size`` consecutive ``av_<j>`` (of ``num_controlled``) holding
    ``vehicle_id``."""
    suffix = vehicle_id.rsplit("_", 1)[-1]
    index = int(suffix) if suffix.isdigit() else 0
    start = (index // size) * size
    return [f"av_{j}" for j in range(start, min(start + size, num_controlled))]


def empty_vector(policy: LoadedPolicy) -> np.ndarray:
    """A padding row for an absent group member."""
    return np.zeros(policy.spec.size)


def decentralized_accel(policy: LoadedPolicy, obs: Observation) -> float:
    """DL: the shared actor on the vehicle's own observation."""
    return float(policy.act(vectorize(obs, policy.spec)[None, :])[0, 0])


def centralized_accels(
    policy: LoadedPolicy, members: Sequence[str], states: Mapping[str, VehicleState], dt: float
) -> dict[str, float]:
    """CL: joint action for ``members`` in groups of the policy's training size."""
    out: dict[str, float] = {}
    size = policy.agents
    for start in range(0, len(members), size):
        group = list(members[start : start + size])
        rows = [
            vectorize(Observation.from_state(states[v], dt), policy.spec)
            if v in states
            else empty_vector(policy)
            for v in group
        ]
        rows += [empty_vector(policy)] * (size - len(rows))
        actions = policy.act(np.concatenate(rows)[None, :])[0]
        for index, vehicle_id in enumerate(group):
            if vehicle_id in states:
                out[vehicle_id] = float(actions[index])
    return out
