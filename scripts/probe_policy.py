#!/usr/bin/env python3
"""Probe a learned policy's command input by input, around steady following.

  scripts/probe_policy.py --checkpoint runs/learnable/bcm_dlrl_h1.26_s0/best_policy.pt \\
      [--checkpoint ...] [--speed 20] [--target-headway 1.26] [--leader-gap M]

The reference state: SPEED m/s, the leader at the target headway (gap = headway x speed,
less its 5 m length; or --leader-gap M), at equal speed, a previous acceleration of 0, a
28 m/s speed limit. Printed per checkpoint: the command there with the follower 25, 75 and
150 m back (equal speed) and with no follower sensed; then with the leader's gap at 0.5x,
2x and 4x the reference gap, the leader 2 m/s faster and slower, and no leader. A command
that moves with a placeholder distance, or saturates on one input alone, shows here before
it shows in a table.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass
from pathlib import Path

from cf_core.parameters import ParameterError, parameter
from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S, IDM_DEFAULTS
from cf_harness.config_cli import parse_options
from policies.inference.observation_vector import vectorize
from policies.inference.policy import load_policy
from policies.observation import Observation

FOLLOWER_GAPS_M = (25.0, 75.0, 150.0)


LEADER_LENGTH_M = IDM_DEFAULTS.vehicle_length


def target_gap(speed: float, headway: float) -> float:
    """The bumper-to-bumper gap of the target headway, which is front to front (eq. 5): at
    4 m/s a 1.26 s headway leaves 0.04 m behind the leader, so slow probes name their gap."""
    return headway * speed - LEADER_LENGTH_M


def probes(speed: float, headway: float, leader_gap: float | None = None) -> dict[str, Observation]:
    """The probed states by name: the reference state (the leader ``leader_gap`` ahead,
    default on the target headway) and each input changed alone from it."""
    gap = target_gap(speed, headway) if leader_gap is None else leader_gap
    base = Observation(
        speed=speed,
        leader_gap=gap,
        leader_relative_speed=0.0,
        follower_gap=gap,
        follower_relative_speed=0.0,
        target_speed=28.0,
        previous_accel=0.0,
        dt=0.1,
        leader_length=LEADER_LENGTH_M,
    )
    out = {
        f"follower {g:.0f} m": dataclasses.replace(base, follower_gap=g) for g in FOLLOWER_GAPS_M
    }
    out["no follower"] = dataclasses.replace(base, has_follower=False, follower_gap=0.0)
    for factor in (0.5, 2.0, 4.0):
        out[f"leader gap x{factor:g}"] = dataclasses.replace(base, leader_gap=gap * factor)
    out["leader +2 m/s"] = dataclasses.replace(base, leader_relative_speed=2.0)
    out["leader -2 m/s"] = dataclasses.replace(base, leader_relative_speed=-2.0)
    out["no leader"] = dataclasses.replace(
        base, has_leader=False, leader_gap=0.0, leader_length=0.0
    )
    return out


@dataclass(frozen=True)
class ProbeOptions:
    """The command line."""

    checkpoint: list[str] = parameter([], "a checkpoint to probe (repeatable)")
    speed: float = parameter(20.0, "the probed vehicle's speed (m/s)")
    target_headway: float = parameter(HUMAN_TIME_HEADWAY_S, "the target time headway (s)")
    leader_gap: float | None = parameter(
        None,
        "the reference state's leader gap, bumper to bumper (m); default the target "
        "headway's (front to front, so nearly 0 at a slow speed)",
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_options(
        ProbeOptions, argv, "probe_policy.py", __doc__, {"checkpoint": {"required": True}}
    )
    reference_gap = target_gap(args.speed, args.target_headway)
    if args.leader_gap is not None and args.leader_gap <= 0.0:
        print(
            f"probe_policy.py: error: --leader-gap must be positive, got {args.leader_gap:g}",
            file=sys.stderr,
        )
        return 2
    if args.leader_gap is None and reference_gap < IDM_DEFAULTS.min_gap:
        print(
            f"probe_policy.py: error: at {args.speed:g} m/s the target headway leaves "
            f"{reference_gap:.2f} m, less than the jam distance {IDM_DEFAULTS.min_gap:g} m; "
            "give --leader-gap",
            file=sys.stderr,
        )
        return 2
    cases = probes(args.speed, args.target_headway, args.leader_gap)
    names = [
        Path(c).parent.name if Path(c).stem in ("best_policy", "policy") else Path(c).stem
        for c in args.checkpoint
    ]
    print("probe".ljust(18) + "".join(n[-22:].rjust(24) for n in names))
    try:
        policies = [load_policy(c) for c in args.checkpoint]
    except ParameterError as error:
        print(f"probe_policy.py: error: {error}", file=sys.stderr)
        return 2
    for name, obs in cases.items():
        commands = [float(p.act(vectorize(obs, p.spec)[None, :])[0, 0]) for p in policies]
        print(name.ljust(18) + "".join(f"{c:+24.2f}" for c in commands))
    return 0


if __name__ == "__main__":
    sys.exit(main())
