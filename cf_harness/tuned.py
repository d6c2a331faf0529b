"""What the protocol's tuning and training leave for the evaluation to read.

- The tuned CFM baseline: ``scripts/tune_cfm.py`` writes the linear CFM's gains chosen on
  the validation set to ``policies/tuned/cfm_h<T>.json``; the test suites drive it as the
  row ``cfm (tuned)``.
- One checkpoint per training seed: ``policies/checkpoints/seeds/<agent>_h<T>_s<k>.pt``
  (``scripts/train_protocol.py``); the test tables show their mean and spread.
"""
from __future__ import annotations

import json
from pathlib import Path

from policies.models.rl import CHECKPOINT_DIR, default_checkpoint_path

TUNED_CFM = "cfm (tuned)"
TUNED_DIR = CHECKPOINT_DIR.parent / "tuned"
SEED_DIR = CHECKPOINT_DIR / "seeds"


def tuned_cfm_path(headway: float) -> Path:
    return TUNED_DIR / f"cfm_h{headway:.2f}.json"


def tuned_cfm_values(headway: float) -> dict | None:
    """The tuned CFM's parameters for ``headway`` (None: not tuned yet)."""
    path = tuned_cfm_path(headway)
    if not path.exists():
        return None
    return json.loads(path.read_text())["parameters"]


def earlier_default(agent: str, headway: float) -> Path | None:
    """The agent's default checkpoint for ``headway`` when it was not trained under the
    protocol (``train.py --protocol``), else None (no default, or a protocol one)."""
    path = default_checkpoint_path(agent, headway)
    if not path.exists():
        return None
    training = json.loads(path.with_suffix(".json").read_text()).get("training", {})
    return None if training.get("protocol") else path


PAPER_RECIPE = "paper"  # scripts/train_protocol.py's recipes: paper, learnable


def seed_dir(recipe: str = PAPER_RECIPE) -> Path:
    """Where a recipe's seed checkpoints live: ``seeds/`` for the paper recipe (the shipped
    ones), ``seeds/<recipe>/`` for another."""
    return SEED_DIR if recipe == PAPER_RECIPE else SEED_DIR / recipe


def seed_checkpoint(agent: str, headway: float, seed: int, recipe: str = PAPER_RECIPE) -> Path:
    return seed_dir(recipe) / f"{agent}_h{headway:.2f}_s{seed}.pt"


def seed_checkpoints(agent: str, headway: float,
                     recipe: str = PAPER_RECIPE) -> dict[int, Path]:
    """Training seed -> its checkpoint, for every seed trained for ``headway``."""
    out = {}
    for path in seed_dir(recipe).glob(f"{agent}_h{headway:.2f}_s*.pt"):
        seed = path.stem.rsplit("_s", 1)[1]
        if seed.isdigit():
            out[int(seed)] = path
    return dict(sorted(out.items()))
