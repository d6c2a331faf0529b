"""A run's validation learning curve, read from its folder, and whether it has flattened.

One rule for ``scripts/learning_curves.py`` (which draws and reports it) and for
``train_protocol.py --until-flat`` (which continues a run until it holds): a curve is flat
when the mean validation score of its last third of evaluations is within one standard
deviation of its middle third's.
"""

from __future__ import annotations

import csv
import json
import statistics
from dataclasses import dataclass
from pathlib import Path


def evaluations(run: Path) -> list[dict]:
    """The run's evaluated rows of log.csv, the selected one flagged ``selected``."""
    with open(run / "log.csv") as handle:
        rows = [r for r in csv.DictReader(handle) if r.get("eval_return")]
    best = run / "best_policy.json"
    selected = json.loads(best.read_text())["selected_at_episode"] if best.exists() else None
    for row in rows:
        row["selected"] = selected is not None and int(row["episode"]) == selected
    return rows


def flattened(rows: list[dict]) -> tuple[bool, float, float]:
    """(flat, last third's mean score minus the middle third's, the middle third's spread)."""
    scores = [float(r["eval_return"]) for r in rows]
    third = max(1, len(scores) // 3)
    middle, last = scores[-2 * third : -third] or scores[:third], scores[-third:]
    spread = statistics.pstdev(middle) if len(middle) > 1 else 0.0
    change = statistics.fmean(last) - statistics.fmean(middle)
    return abs(change) <= spread, change, spread


@dataclass(frozen=True)
class Flatness:
    """A run's verdict: flat or not, the change and spread it rests on, and how far the
    run has got (environment steps and gradient updates of its last evaluated row)."""

    flat: bool
    change: float
    spread: float
    env_steps: int
    updates: int


def run_flatness(run: Path) -> Flatness | None:
    """The verdict on the run in folder ``run`` (None: it has no evaluation yet)."""
    rows = evaluations(run) if (run / "log.csv").is_file() else []
    if not rows:
        return None
    flat, change, spread = flattened(rows)
    last = rows[-1]
    return Flatness(flat, change, spread, int(last["env_steps"]), int(last["updates"]))
