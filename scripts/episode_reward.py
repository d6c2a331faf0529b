#!/usr/bin/env python3
"""The training reward a controller earns: mean per-vehicle reward per step of one episode.

  scripts/episode_reward.py --scenario platoon --controller cfm -p leader_profile:=bangbang \\
      [-p cfm.gap_gain:=0.1] [--jerk-penalty 0.05] [--unilateral]

Drives the learning environment (cf_harness/env.py) with any classical model or
decentralized learned policy and sums the reward it trains on: eq. 17 with unit weights
(``--unilateral``: eq. 16), optionally with a ``--jerk-penalty``. It answers whether the
reward itself prefers one way of driving over another, e.g. whether a learned policy or a
smooth linear model earns more of it. Seed and scenario values as in scripts/run.py.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

from cf_core.parameters import ParameterError, parameter
from cf_harness.config_cli import parse_options
from cf_harness.rollout import episode_rewards
from cf_harness.run_options import parse_assignments
from policies.learning.reward import ComfortShaping
from sumo_bridge.scenarios import SCENARIOS


@dataclass(frozen=True)
class RewardOptions:
    """The command line."""

    scenario: str = parameter("ring_ramps", "the scenario", choices=tuple(sorted(SCENARIOS)))
    controller: str = parameter("", "a registry model name")
    params: list[str] = parameter(
        [], "scenario or MODEL.NAME parameter", flag="-p", metavar="NAME:=VALUE"
    )
    jerk_penalty: float = parameter(
        0.0, "also subtract this times |jerk| per step (0: the paper's)"
    )
    unilateral: bool = parameter(False, "eq. 16 (front view only) instead of eq. 17")


def main(argv: list[str] | None = None) -> int:
    overrides = {"controller": {"required": True}}
    args = parse_options(RewardOptions, argv, "episode_reward.py", __doc__, overrides)
    try:
        if not 0.0 <= args.jerk_penalty <= 10.0:
            raise ParameterError("--jerk-penalty must be in [0, 10]")
        values = parse_assignments(args.params)
        ids, totals, steps, collisions = episode_rewards(
            args.scenario,
            args.controller,
            values,
            not args.unilateral,
            ComfortShaping(1.0, args.jerk_penalty),
        )
    except ParameterError as error:
        print(f"episode_reward.py: error: {error}", file=sys.stderr)
        return 2
    per_step = totals / steps
    print(
        f"{args.scenario} | {args.controller} | {steps} steps | collisions {collisions} | "
        f"reward {'eq. 16' if args.unilateral else 'eq. 17'}, jerk penalty "
        f"{args.jerk_penalty}"
    )
    print(f"mean reward per vehicle per step: {per_step.mean():.4f}")
    print("  ".join(f"{v} {r:.4f}" for v, r in zip(ids, per_step, strict=True)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
