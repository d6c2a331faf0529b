#!/usr/bin/env python3
"""How much each controller's command changes with its follower (policies/sensitivity.py).

  scripts/follower_sensitivity.py [--target-headway 1.26] [--checkpoint FILE ...]
      [--doc docs/RESULTS.md]

Rows: bcm and cfm (their laws, for scale), every learned agent's checkpoint per training
seed (policies/checkpoints/seeds/) and its shipped default (when that is not one of them),
and any --checkpoint given. Columns:
the median change of the command when the follower is 50 m instead of 15 m behind, and
when it closes in at 2 m/s instead of falling back at 2 m/s, at steady following at the
target headway (10-25 m/s); the median absolute change in brackets.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cf_core.parameters import ParameterError, parameter
from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S
from cf_harness.config_cli import parse_options
from cf_harness.reporting.documents import replace_generated
from cf_harness.tuned import earlier_default, seed_checkpoints
from policies.inference.observation_vector import vectorize
from policies.inference.policy import LoadedPolicy, load_policy
from policies.models.rl import LEARNED_MODELS, decentralized_accel, default_checkpoint_path
from policies.registry import make_controller
from policies.sensitivity import follower_sensitivity, member_command, operating_points

CLASSICAL = ("bcm", "cfm")


def policy_command(policy: LoadedPolicy):
    """The policy as a function of one vehicle's observation (a centralized one: the middle
    member of its group, the others steady)."""
    if not policy.centralized:
        return lambda obs: decentralized_accel(policy, obs)

    def joint(group):
        rows = np.concatenate([vectorize(obs, policy.spec) for obs in group])[None, :]
        return policy.act(rows)[0]

    return member_command(joint, policy.agents, policy.agents // 2)


def checkpoints(headway: float, extra: list[str]) -> list[tuple[str, Path]]:
    out = []
    for agent in LEARNED_MODELS:
        seeds = seed_checkpoints(agent, headway)
        out += [(f"{agent} (training seed {seed})", path) for seed, path in seeds.items()]
        default = default_checkpoint_path(agent, headway)
        if default.exists() and (not seeds or earlier_default(agent, headway) is not None):
            out.append((f"{agent} (shipped default)", default))
    return out + [(path, Path(path)) for path in extra]


@dataclass(frozen=True)
class SensitivityOptions:
    """The command line."""

    target_headway: float = parameter(HUMAN_TIME_HEADWAY_S, "the target time headway (s)")
    checkpoint: list[str] = parameter([], "a checkpoint to probe (repeatable)")
    doc: str | None = parameter(
        None, "also write the table into this document's generated block sensitivity_h<T>"
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_options(SensitivityOptions, argv, "follower_sensitivity.py", __doc__)
    points = operating_points(args.target_headway)
    rows = []
    try:
        for model in CLASSICAL:
            controller = make_controller(model, None, target_headway=args.target_headway)
            rows.append((model, follower_sensitivity(controller.command, points)))
        for label, path in checkpoints(args.target_headway, args.checkpoint):
            rows.append((label, follower_sensitivity(policy_command(load_policy(path)), points)))
    except (ParameterError, ValueError) as error:
        print(f"follower_sensitivity.py: error: {error}", file=sys.stderr)
        return 2
    lines = [
        f"Follower sensitivity at target headway {args.target_headway} s (produced by "
        f"`scripts/follower_sensitivity.py --target-headway {args.target_headway}`): "
        "median change of the command (m/s², before the actuator limits), median "
        "absolute change in brackets.",
        "",
        "| controller | follower 50 m instead of 15 m | follower closing at 2 m/s "
        "instead of falling back |",
        "|---|---|---|",
    ]
    for label, figures in rows:
        lines.append(
            f"| {label} | {figures['gap_effect']:+.3f} "
            f"[{figures['gap_effect_abs']:.3f}] | {figures['closing_effect']:+.3f} "
            f"[{figures['closing_effect_abs']:.3f}] |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.doc:
        replace_generated(
            Path(args.doc), text, "Results", f"sensitivity_h{args.target_headway:.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
