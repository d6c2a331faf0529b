#!/usr/bin/env python3
"""Does the validation score rank a run's checkpoints as the test would? (issue #24)

  scripts/selection_check.py runs/learnable/bcm_dlrl_h1.26_s0 [--seeds 2] [--out FILE.json]

Every checkpoint a run evaluated (``RUN/evaluated/episode_*.pt``, each with its validation
score in its metadata) is scored again, by the same rule and in the run's own reward
(``cf_harness.validation``), on the test cases of its target headway: the closed loop over
the first ``--seeds`` test seeds and the bang-bang platoon. Printed: each checkpoint's
validation and test score and figures, the Spearman rank correlation between the two over
every checkpoint, and where the selected checkpoint ranks on the test. This reads the test
set only to report how well selection works; nothing is selected or tuned on it.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from cf_core.parameters import parameter
from cf_harness.config_cli import parse_options
from cf_harness.protocol import TEST_SUITES, evaluation_seeds
from cf_harness.training.evaluation import checkpoint_reward
from cf_harness.validation import policy_actor, validation_score
from policies.figures import COLLISIONS, HEADWAY, JERK
from policies.inference.policy import load_policy


def ranks(values: list[float]) -> np.ndarray:
    """Ranks from 1, ties given their mean rank."""
    array = np.asarray(values, dtype=float)
    order = array.argsort(kind="stable")
    out = np.empty(len(array))
    out[order] = np.arange(1, len(array) + 1)
    for value in np.unique(array):
        tied = array == value
        out[tied] = out[tied].mean()
    return out


def spearman(a: list[float], b: list[float]) -> float:
    """Spearman's rank correlation (Pearson's on the ranks)."""
    ra, rb = ranks(a), ranks(b)
    return float(np.corrcoef(ra, rb)[0, 1])


def test_cases(headway: float, seeds: int) -> list:
    closed = next(
        name
        for name, suite in TEST_SUITES.items()
        if not (suite.platoon or suite.waves) and suite.target_headway == headway
    )
    platoon = "perturbation" if closed == "closed_loop" else "perturbation_080"
    cases = [
        replace(c, values={**c.values, "seed": s})
        for c in TEST_SUITES[closed].cases
        for s in evaluation_seeds(seeds)
    ]
    return cases + list(TEST_SUITES[platoon].cases)


@dataclass(frozen=True)
class CheckOptions:
    """The command line."""

    run: str = parameter("", "a run folder with evaluated/", flag="run")
    seeds: int = parameter(2, "closed-loop test seeds", minimum=1)
    out: str | None = parameter(None, "also write the rows as JSON here")


def main(argv: list[str] | None = None) -> int:
    args = parse_options(CheckOptions, argv, "selection_check.py", __doc__)
    run = Path(args.run)
    paths = sorted(
        (run / "evaluated").glob("episode_*.pt"), key=lambda p: int(p.stem.split("_")[1])
    )
    if len(paths) < 3:
        print(
            f"selection_check.py: error: {run} has {len(paths)} evaluated checkpoints (need 3)",
            file=sys.stderr,
        )
        return 2
    best = json.loads((run / "best_policy.json").read_text())["selected_at_episode"]
    rows = []
    for path in paths:
        policy = load_policy(path)
        metadata = policy.metadata
        cases = test_cases(metadata["target_headway"], args.seeds)
        result = validation_score(cases, policy_actor(policy), checkpoint_reward(metadata))
        episode = int(path.stem.split("_")[1])
        row = {
            "episode": episode,
            "env_steps": metadata["env_steps"],
            "validation": metadata["evaluation"]["eval_return"],
            "validation_tier": metadata["evaluation"].get("eval_tier"),
            "test": result["score"],
            **{f"test_{f.key}": result[f.key] for f in (COLLISIONS, HEADWAY, JERK)},
            "selected": episode == best,
        }
        rows.append(row)
        print(
            f"episode {episode:4d} ({row['env_steps']:7d} steps): validation "
            f"{row['validation']:.3f} (tier {row['validation_tier']}), test {row['test']:.3f}, "
            f"{result[COLLISIONS.key]} collisions, headway {result[HEADWAY.key]:.2f} s, "
            f"jerk {result[JERK.key]:.3f}" + ("  <- selected" if row["selected"] else ""),
            flush=True,
        )
    rho = spearman([r["validation"] for r in rows], [r["test"] for r in rows])
    test_rank = {
        r["episode"]: rank for rank, r in enumerate(sorted(rows, key=lambda r: -r["test"]), start=1)
    }
    print(
        f"Spearman rank correlation, validation vs test score, over {len(rows)} "
        f"checkpoints: {rho:+.2f}; the selected checkpoint (episode {best}) ranks "
        f"{test_rank.get(best, '-')} of {len(rows)} on the test score"
    )
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(
            json.dumps({"run": str(run), "spearman": rho, "selected": best, "rows": rows}, indent=2)
            + "\n"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
