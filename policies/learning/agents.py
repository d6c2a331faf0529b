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

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


AGENTS = {
    "cfm_clrl": AgentKind("cfm_clrl", UNILATERAL, False, True),
    "bcm_clrl": AgentKind("bcm_clrl", BILATERAL, True, True),
    "bcm_dlrl": AgentKind("bcm_dlrl", BILATERAL, True, False),
    # the bilateral ablation: bcm_dlrl's recipe without the follower's inputs and terms
    "cfm_dlrl": AgentKind("cfm_dlrl", UNILATERAL, False, False),
}
