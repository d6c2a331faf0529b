#!/usr/bin/env python3
"""Check the learned policy against the paper's goals, on the test tables, per training seed.

  scripts/quality_check.py [--results results/evaluation] [--agents bcm_dlrl,cfm_dlrl,bcm_clrl]
      [--recipe paper|learnable|dropout|residual|refined] [--out docs/QUALITY.md]

Reads the tables that ``scripts/evaluate.py`` wrote (``make reproduce``: every test suite
over its test seeds) and checks, for every training seed of each agent on its own (its mean
over the test seeds), the goals of the learning protocol (``bcm_dlrl``'s; its ablations are
held to the same):

- zero collisions on every test seed;
- time headway (eq. 5, front to front) within 10 % of the target (closed loop and platoon);
- mean abs jerk below every classical model's, the tuned ones included;
- worst pairwise string amplification below 1 (platoons), head-to-tail beside it;
- share of steps at TTC < 4 s no larger than tuned idm's (idm's where it is not tuned);
- on ``ring_waves`` (each case): zero collisions and a speed spread no larger than idm's.

``--recipe``: the recipe whose seed checkpoints and rows (``bcm_dlrl (learnable)``) are
judged; an agent whose runs are another recipe's (``cfm_dlrl`` under ``dropout`` is the
``learnable`` run) is left to that recipe's block. Each recipe's verdicts are one generated
block of ``--out``.

Nothing is run or tuned here; a goal missed is written as MISS with the figures.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from cf_core.parameters import parameter
from cf_harness.config_cli import parse_options
from cf_harness.protocol import TEST_SUITES
from cf_harness.recipes import PAPER_RECIPE, RECIPES, run_recipe
from cf_harness.reporting.documents import replace_generated
from cf_harness.reporting.tables import suite_records
from cf_harness.tuned import recipe_label, seed_checkpoints, tuned_label
from policies.figures import (
    COLLISIONS,
    HEAD_TO_TAIL,
    HEADWAY,
    JERK,
    SPEED_SPREAD,
    UNSAFE_TTC,
    WORST_PAIRWISE,
)
from policies.learning.agents import AGENTS
from policies.registry import CLASSICAL_MODELS

SUITES = ("closed_loop", "closed_loop_080", "perturbation", "perturbation_080", "ring_waves")
WAVE_CASES = ("1 AV", "4 AVs")  # ring_waves' cases, its rows' suffixes
HEADWAY_TOLERANCE = 0.10


def per_seed(cell: dict) -> list[float]:
    """The figure of each training seed (a classical model: its one mean)."""
    if cell["mean"] is None:
        return []
    return list(cell.get("training_means") or [cell["mean"]])


def wave_checks(table: dict, agent: str) -> list[tuple[str, list[bool], str]]:
    """ring_waves' goals per case: no collision, a speed spread no larger than idm's."""
    checks = []
    for case in WAVE_CASES:
        row, idm = table.get(f"{agent} ({case})"), table.get(f"idm ({case})")
        if row is None or idm is None:
            continue
        collisions = per_seed(row[COLLISIONS.key])
        checks.append(
            (
                f"{case}: zero collisions",
                [c == 0 for c in collisions],
                "mean collisions per test seed "
                + ", ".join(COLLISIONS.cell(c) for c in collisions),
            )
        )
        spreads = per_seed(row[SPEED_SPREAD.key])
        reference = idm[SPEED_SPREAD.key]["mean"]
        checks.append(
            (
                f"{case}: speed spread no larger than idm's ({reference:.3f} {SPEED_SPREAD.unit})",
                [s <= reference for s in spreads],
                "speed spread " + ", ".join(SPEED_SPREAD.cell(s) for s in spreads),
            )
        )
    return checks


def suite_checks(suite: str, table: dict, agent: str) -> list[tuple[str, list[bool], str]]:
    """(goal, pass per training seed, figures) for one suite's table."""
    if TEST_SUITES[suite].waves:
        return wave_checks(table, agent)
    target = TEST_SUITES[suite].target_headway
    row = table[agent]
    baselines = [m for m in (*CLASSICAL_MODELS, *map(tuned_label, CLASSICAL_MODELS)) if m in table]
    checks = []
    collisions = per_seed(row[COLLISIONS.key])
    checks.append(
        (
            "zero collisions",
            [c == 0 for c in collisions],
            "mean collisions per test seed " + ", ".join(COLLISIONS.cell(c) for c in collisions),
        )
    )
    headways = per_seed(row[HEADWAY.key])
    low, high = target * (1 - HEADWAY_TOLERANCE), target * (1 + HEADWAY_TOLERANCE)
    checks.append(
        (
            f"headway within 10 % of {target} s ({low:.3f}-{high:.3f})",
            [low <= h <= high for h in headways],
            "headway " + ", ".join(HEADWAY.cell(h) for h in headways),
        )
    )
    jerks = per_seed(row[JERK.key])
    best = min(baselines, key=lambda m: table[m][JERK.key]["mean"])
    best_jerk = table[best][JERK.key]["mean"]
    checks.append(
        (
            f"mean abs jerk below every classical model's (best: {best} {best_jerk:.3f})",
            [j < best_jerk for j in jerks],
            "jerk " + ", ".join(JERK.cell(j) for j in jerks),
        )
    )
    if TEST_SUITES[suite].platoon:
        pairwise = per_seed(row[WORST_PAIRWISE.key])
        tail = per_seed(row[HEAD_TO_TAIL.key])
        checks.append(
            (
                f"{WORST_PAIRWISE.label} amplification below 1",
                [p < 1.0 for p in pairwise],
                f"{WORST_PAIRWISE.label} "
                + ", ".join(WORST_PAIRWISE.cell(p) for p in pairwise)
                + f"; {HEAD_TO_TAIL.label} "
                + ", ".join(HEAD_TO_TAIL.cell(t) for t in tail),
            )
        )
    unsafe = per_seed(row[UNSAFE_TTC.key])
    reference = tuned_label("idm") if tuned_label("idm") in table else "idm"
    idm = table[reference][UNSAFE_TTC.key]["mean"]
    checks.append(
        (
            f"TTC < 4 s share no larger than {reference}'s ({UNSAFE_TTC.cell(idm)})",
            [u <= idm for u in unsafe],
            "share " + ", ".join(UNSAFE_TTC.cell(u) for u in unsafe),
        )
    )
    return checks


@dataclass(frozen=True)
class QualityOptions:
    """The command line."""

    results: str = parameter("results/evaluation", "the evaluation folder to judge")
    agents: str = parameter("bcm_dlrl,cfm_dlrl,bcm_clrl", "comma-separated learned agents")
    recipe: str = parameter(
        PAPER_RECIPE,
        "whose seed checkpoints and rows to judge (default paper)",
        choices=tuple(sorted(RECIPES)),
    )
    out: str | None = parameter(None, "also write the Markdown here")


def main(argv: list[str] | None = None) -> int:
    args = parse_options(QualityOptions, argv, "quality_check.py", __doc__)
    results = Path(args.results)
    agents = args.agents.split(",")
    lines = [
        f"Produced by `scripts/quality_check.py --results {args.results} --agents "
        f"{args.agents} --recipe {args.recipe}` from the test tables of "
        "`scripts/evaluate.py`. One verdict per "
        "training seed of the agent (its mean over the test seeds); PASS only when "
        "every training seed meets the goal. An agent is judged on the suites where it "
        "has training seeds of the learning protocol (a single checkpoint from before it "
        "is not).",
        "",
    ]
    found = False
    records = list(suite_records(results, SUITES))
    for agent in agents:
        if agent in AGENTS and run_recipe(args.recipe, AGENTS[agent]) != args.recipe:
            continue  # another recipe's run (cfm_dlrl under dropout): judged in its block
        label = recipe_label(agent, args.recipe)
        for suite, record in records:
            table = record["table"]
            rows = (
                [label]
                if not TEST_SUITES[suite].waves
                else [f"{label} ({case})" for case in WAVE_CASES]
            )
            if not any(row in table for row in rows) or not seed_checkpoints(
                agent, TEST_SUITES[suite].target_headway, args.recipe
            ):
                continue  # judged only where it has training seeds of the protocol
            found = True
            lines += [
                f"### {label}, {suite}: {TEST_SUITES[suite].description}",
                "",
                f"Test seeds {record['seeds']}, {record['mode']}, commit {record['commit']}.",
                "",
                "| goal | verdict | per training seed | figures |",
                "|---|---|---|---|",
            ]
            for goal, passed, figures in suite_checks(suite, table, label):
                verdict = "PASS" if passed and all(passed) else "MISS"
                seeds = " ".join("✓" if ok else "✗" for ok in passed)
                lines.append(f"| {goal} | {verdict} | {seeds} | {figures} |")
            lines.append("")
    if not found:
        print(
            f"quality_check.py: error: no test table under {results} has {' or '.join(agents)}",
            file=sys.stderr,
        )
        return 2
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        replace_generated(
            Path(args.out),
            text,
            "The learned policies against the paper's goals",
            name=f"quality-{args.recipe}",
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
