#!/usr/bin/env python3
"""Draw the validation learning curves of training runs, and say whether each flattened.

  scripts/learning_curves.py runs/learnable/bcm_dlrl_h1.26_s0 runs/learnable/cfm_dlrl_h1.26_s0 \\
      [--out docs/figures/learning/curves.png] [--target-headway 1.26]

Reads each run folder's log.csv (the rows with a validation evaluation) and its
best_policy.json (the selected episode), writes the figure (also
``<run>/learning_curve.png`` for each run alone) and prints, per run: evaluations, gradient
updates, the selected evaluation, and the change of the validation score over the last
third of the run against its spread there (``flat`` when the mean of the last third's
scores is within one standard deviation of the middle third's:
``cf_harness.training.curves``, the rule ``train_protocol.py --until-flat`` follows).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from cf_core.parameters import parameter
from cf_harness.config_cli import parse_options
from cf_harness.reporting import figures
from cf_harness.training.curves import evaluations, flattened


@dataclass(frozen=True)
class CurveOptions:
    """The command line."""

    runs: list[str] = parameter([], "run folders (with log.csv)", flag="runs")
    out: str | None = parameter(None, "the figure of all runs")
    target_headway: float | None = parameter(None, "the target time headway (s) drawn")


def main(argv: list[str] | None = None) -> int:
    args = parse_options(CurveOptions, argv, "learning_curves.py", __doc__)
    runs = {}
    for folder in map(Path, args.runs):
        if not (folder / "log.csv").is_file():
            print(f"learning_curves.py: error: {folder} has no log.csv", file=sys.stderr)
            return 2
        runs[folder.name] = evaluations(folder)
        figures.learning_curves(
            {folder.name: runs[folder.name]}, folder / "learning_curve.png", args.target_headway
        )
    for name, rows in runs.items():
        if not rows:
            print(f"{name}: no evaluation yet")
            continue
        flat, change, spread = flattened(rows)
        chosen = next((r for r in rows if r["selected"]), None)
        selected = (
            f"episode {chosen['episode']} at {chosen['env_steps']} steps" if chosen else "none"
        )
        print(
            f"{name}: {len(rows)} evaluations, {rows[-1]['updates']} updates, "
            f"{rows[-1]['env_steps']} env steps; selected {selected}; "
            f"last third {change:+.3f} against spread {spread:.3f}: "
            f"{'flat' if flat else 'not flat'}"
        )
    if args.out:
        print(figures.learning_curves(runs, Path(args.out), args.target_headway))
    return 0


if __name__ == "__main__":
    sys.exit(main())
