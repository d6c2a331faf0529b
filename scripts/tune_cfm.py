#!/usr/bin/env python3
"""Tune the linear CFM baseline on the validation set, by checkpoint selection's rule.

  scripts/tune_cfm.py --target-headway 1.26 [--gap-gains 0.05,0.1,...] [--speed-gains ...]

Every (gap gain k_d, speed gain k_v) of the grid drives the validation cases of the
learning protocol (cf_harness/protocol.py; never a test suite) with the CFM of eq. 11
(desired gap v T, T the target headway), scored exactly as a learned checkpoint is selected
(cf_harness/validation.py): the highest mean reward per vehicle and step (eq. 17, unit
weights) among the gains with no collision and a TTC < 4 s share no larger than idm's on the
same cases (if there are none, among the collision-free ones). Writes the chosen gains, the rule and the whole grid to
policies/tuned/cfm_h<T>.json, which scripts/evaluate.py drives as the row "cfm (tuned)".
"""
from __future__ import annotations

import argparse
import itertools
import json
import shlex
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cf_core.parameters import ParameterError
from cf_harness.protocol import TrainingDistribution
from cf_harness.run_options import OneLineParser
from cf_harness.tuned import tuned_cfm_path
from cf_harness.validation import (RewardSettings, classical_actor, eligible, selection_key,
                                   validation_score)
from policies.inference.observation_vector import BILATERAL

GAP_GAINS = "0.05,0.1,0.2,0.3,0.5"
SPEED_GAINS = "0.2,0.4,0.6,0.8,1.2"
REFERENCE = "idm"


def number_list(text: str) -> list[float]:
    """'0.05,0.1' -> [0.05, 0.1], for argparse."""
    try:
        values = [float(item) for item in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got '{text}'")
    if not values or any(value < 0.0 or value > 10.0 for value in values):
        raise argparse.ArgumentTypeError(f"gains must be in [0, 10], got '{text}'")
    return values


def main() -> int:
    parser = OneLineParser(prog="tune_cfm.py", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--target-headway", type=float, required=True, choices=(1.26, 0.8))
    parser.add_argument("--gap-gains", type=number_list, default=number_list(GAP_GAINS))
    parser.add_argument("--speed-gains", type=number_list, default=number_list(SPEED_GAINS))
    parser.add_argument("--out", default=None, help="default policies/tuned/cfm_h<T>.json")
    args = parser.parse_args()
    headway = args.target_headway
    cases = TrainingDistribution(headway).validation_cases()
    reward = RewardSettings(BILATERAL)
    try:
        reference = validation_score(cases, classical_actor(REFERENCE), reward)
        grid = []
        for gap_gain, speed_gain in itertools.product(args.gap_gains, args.speed_gains):
            gains = {"gap_gain": gap_gain, "speed_gain": speed_gain}
            result = validation_score(cases, classical_actor("cfm", gains), reward)
            row = {**gains, "tier": selection_key(result, reference)[0],
                   "score": result["score"], "collisions": result["collisions"],
                   "unsafe_ttc_share": result["unsafe_ttc_share"],
                   "headway_mean_s": result["headway_mean_s"],
                   "jerk_abs_mean": result["jerk_abs_mean"],
                   "eligible": eligible(result, reference)}
            grid.append(row)
            print(f"k_d {gap_gain:g} k_v {speed_gain:g}: score {row['score']:.4f}, collisions "
                  f"{row['collisions']}, TTC<4 share {row['unsafe_ttc_share']:.4f}, "
                  f"eligible {row['eligible']}", file=sys.stderr, flush=True)
    except ParameterError as error:
        print(f"tune_cfm.py: error: {error}", file=sys.stderr)
        return 2
    best = max(grid, key=lambda row: (row["tier"], row["score"]))
    if best["tier"] == 0:
        print("tune_cfm.py: error: every gain of the grid collides on the validation set",
              file=sys.stderr)
        return 1
    command = "scripts/tune_cfm.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    record = {
        "model": "cfm", "target_headway": headway, "command": command,
        "parameters": {"gap_gain": best["gap_gain"], "speed_gain": best["speed_gain"]},
        "rule": (f"highest validation score (mean reward per vehicle and step, eq. 17, unit "
                 f"weights) among the gains with no collision and a TTC < 4 s share no larger "
                 f"than {REFERENCE}'s on the same validation cases (if none: among the "
                 f"collision-free ones; 'tier' 2 and 1)"),
        "validation_cases": [{"scenario": c.scenario, "values": c.values} for c in cases],
        "reference": {"model": REFERENCE, "score": reference["score"],
                      "collisions": reference["collisions"],
                      "unsafe_ttc_share": reference["unsafe_ttc_share"]},
        "chosen": best, "grid": grid}
    out = Path(args.out) if args.out else tuned_cfm_path(headway)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2) + "\n")
    print(f"cfm (tuned) at {headway} s: k_d {best['gap_gain']:g}, k_v {best['speed_gain']:g} "
          f"(validation score {best['score']:.4f}; {REFERENCE} {reference['score']:.4f}); "
          f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
