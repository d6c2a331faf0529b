"""The learned controllers of the paper (Table I): what each observes, optimises, shares."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from policies.inference.observation_vector import BILATERAL, UNILATERAL


@dataclass(frozen=True)
class AgentKind:
    """One learned controller family."""

    name: str
    observation: str  # unilateral (5-dim) or bilateral (7-dim, eq. 12)
    bilateral_reward: bool  # eq. 17 instead of eq. 16
    centralized: bool  # CL: one agent over the joint observation and action

    @property
    def follower_in_task(self) -> bool:
        """Whether the follower enters the agent's task, by its inputs or its reward: what
        follower dropout can hide."""
        return self.observation == BILATERAL or self.bilateral_reward

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


AGENTS = {
    "cfm_clrl": AgentKind("cfm_clrl", UNILATERAL, False, True),
    "bcm_clrl": AgentKind("bcm_clrl", BILATERAL, True, True),
    "bcm_dlrl": AgentKind("bcm_dlrl", BILATERAL, True, False),
    # the bilateral ablation: bcm_dlrl's recipe without the follower's inputs and terms
    "cfm_dlrl": AgentKind("cfm_dlrl", UNILATERAL, False, False),
    # the 2 x 2 ablation's other cells (issue #24): the follower in the inputs only, and in
    # the reward only; the name says the observation (bcm: bilateral, cfm: unilateral) and
    # the reward (eq. 16: the leader's terms alone, eq. 17: the follower's terms too)
    "bcm_dlrl_eq16": AgentKind("bcm_dlrl_eq16", BILATERAL, False, False),
    "cfm_dlrl_eq17": AgentKind("cfm_dlrl_eq17", UNILATERAL, True, False),
}
# the 2 x 2 ablation at one target headway: (follower inputs, follower reward) -> agent
ABLATION_FACTORS = ("follower inputs", "follower reward")
ABLATION_CELLS = {
    (True, True): "bcm_dlrl",
    (True, False): "bcm_dlrl_eq16",
    (False, True): "cfm_dlrl_eq17",
    (False, False): "cfm_dlrl",
}
