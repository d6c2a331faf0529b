#!/usr/bin/env python3
"""Choose the demonstrator of ``train.py --imitate cfm``: scan the linear CFM's gains.

  scripts/demonstrator_scan.py --target-headway 1.26 [--out docs/DEMONSTRATOR_h1.26.md]

For each (gap gain k_d, speed gain k_v) of a grid, the CFM (eq. 11, desired gap v T with T
the target headway) drives the training scenario ``ring_ramps`` and the platoon behind the
fixed sine leader of checkpoint selection (period 12 s, amplitude 3 m/s, from 10 s), seed 0.
The rule, fixed before any test figure is looked at: among the gains with no collision and
a TTC < 4 s share no worse than idm's on ring_ramps, the smoothest (mean of the two
scenarios' mean |jerk|). The bang-bang test platoon is never driven here.
"""
from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from policies.experiment import make_experiment, run_direct
from policies.run_options import OneLineParser
from sumo_bridge.parameters import ParameterError

GAP_GAINS = (0.05, 0.08, 0.1, 0.15, 0.2)
SPEED_GAINS = (0.3, 0.4, 0.5, 0.6, 0.8)
SINE = {"leader_profile": "sine", "leader_period": 12.0, "leader_amplitude": 3.0,
        "leader_start_time": 10.0}


def figures(scenario: str, model: str, values: dict) -> dict:
    summary = run_direct(make_experiment(scenario, model, values))
    controlled = summary["controlled"]
    return {"collisions": summary["collisions"], "jerk": controlled["jerk_abs_mean"],
            "unsafe": controlled["unsafe_ttc_share"], "headway": controlled["headway_mean_s"]}


def main() -> int:
    parser = OneLineParser(prog="demonstrator_scan.py", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--target-headway", type=float, default=1.26)
    parser.add_argument("--steps", type=int, default=3600)
    parser.add_argument("--out", default=None, help="also write the Markdown here")
    args = parser.parse_args()
    base = {"steps": args.steps, "target_headway": args.target_headway}
    try:
        idm = figures("ring_ramps", "idm", base)
    except ParameterError as error:
        print(f"demonstrator_scan.py: error: {error}", file=sys.stderr)
        return 2
    rows, eligible = [], []
    for gap_gain, speed_gain in itertools.product(GAP_GAINS, SPEED_GAINS):
        gains = {"cfm.gap_gain": gap_gain, "cfm.speed_gain": speed_gain}
        road = figures("ring_ramps", "cfm", {**base, **gains})
        sine = figures("platoon", "cfm", {**base, **SINE, **gains})
        smoothness = (road["jerk"] + sine["jerk"]) / 2.0
        ok = road["collisions"] == 0 and road["unsafe"] <= idm["unsafe"]
        rows.append((gap_gain, speed_gain, road, sine, smoothness, ok))
        if ok:
            eligible.append((smoothness, gap_gain, speed_gain))
    command = (f"scripts/demonstrator_scan.py --target-headway {args.target_headway} "
               f"--steps {args.steps}")
    lines = [f"Produced by `{command}` (in-process, seed 0). idm on ring_ramps: TTC<4 share "
             f"{idm['unsafe']:.4f}.", "",
             "| k_d | k_v | ring_ramps collisions | ring_ramps TTC<4 share | ring_ramps jerk | "
             "ring_ramps headway s | sine platoon jerk | mean jerk | eligible |",
             "|---|---|---|---|---|---|---|---|---|"]
    for gap_gain, speed_gain, road, sine, smoothness, ok in rows:
        lines.append(f"| {gap_gain} | {speed_gain} | {road['collisions']} | "
                     f"{road['unsafe']:.4f} | {road['jerk']:.3f} | {road['headway']:.3f} | "
                     f"{sine['jerk']:.3f} | {smoothness:.3f} | {'yes' if ok else 'no'} |")
    if eligible:
        _, gap_gain, speed_gain = min(eligible)
        lines += ["", f"Chosen: k_d = {gap_gain}, k_v = {speed_gain} (`--imitate cfm "
                  f"--imitate-param gap_gain:={gap_gain} --imitate-param "
                  f"speed_gain:={speed_gain}`)."]
    else:
        lines += ["", "No gains are eligible."]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out:
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
