"""What the protocol's tuning and training leave for the evaluation to read.

- The tuned classical baselines: ``scripts/tune.py`` writes a model's parameters chosen on
  the validation set to ``policies/tuned/[<recipe>/]<model>_h<T>.json``; the test suites
  drive it as the row ``<model> (tuned)``.
- One checkpoint per training seed: ``policies/checkpoints/seeds/<agent>_h<T>_s<k>.pt``
  (``scripts/train_protocol.py``); the test tables show their mean and spread.
"""

from __future__ import annotations

import json
from pathlib import Path

from cf_harness.recipes import PAPER_RECIPE, run_recipe, validation_recipe
from policies.learning.agents import AGENTS
from policies.models.rl import CHECKPOINT_DIR, default_checkpoint_path

TUNED_DIR = CHECKPOINT_DIR.parent / "tuned"
SEED_DIR = CHECKPOINT_DIR / "seeds"
TUNED = "(tuned)"


def tuned_label(model: str) -> str:
    """A tuned classical model's row label: 'cfm (tuned)'."""
    return f"{model} {TUNED}"


TUNED_CFM = tuned_label("cfm")


def tuned_path(model: str, headway: float, recipe: str = PAPER_RECIPE) -> Path:
    """Where ``scripts/tune.py`` writes a model's parameters tuned for ``headway`` by
    ``recipe``'s rule: ``policies/tuned/`` for the paper recipe, ``tuned/<recipe>/``
    otherwise (a recipe that only trains differently reads its validation recipe's)."""
    recipe = validation_recipe(recipe)
    folder = TUNED_DIR if recipe == PAPER_RECIPE else TUNED_DIR / recipe
    return folder / f"{model}_h{headway:.2f}.json"


def tuned_values(model: str, headway: float, recipe: str = PAPER_RECIPE) -> dict | None:
    """The tuned model's parameters for ``headway`` (None: not tuned yet)."""
    path = tuned_path(model, headway, recipe)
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


def recipe_label(agent: str, recipe: str = PAPER_RECIPE) -> str:
    """A learned agent's row label under ``recipe``: 'bcm_dlrl (learnable)' (the paper
    recipe's rows carry the agent's name alone; a run another recipe shares is labelled
    with that one's name, ``cf_harness.recipes.run_recipe``)."""
    recipe = run_recipe(recipe, AGENTS[agent]) if agent in AGENTS else recipe
    return agent if recipe == PAPER_RECIPE else f"{agent} ({recipe})"


def seed_dir(recipe: str = PAPER_RECIPE) -> Path:
    """Where a recipe's seed checkpoints live: ``seeds/`` for the paper recipe (the shipped
    ones), ``seeds/<recipe>/`` for another."""
    return SEED_DIR if recipe == PAPER_RECIPE else SEED_DIR / recipe


def seed_checkpoint(agent: str, headway: float, seed: int, recipe: str = PAPER_RECIPE) -> Path:
    """Where training seed ``seed`` of ``agent`` under ``recipe`` is stored (a run another
    recipe shares, ``cf_harness.recipes.run_recipe``, under that one's folder)."""
    return seed_dir(run_recipe(recipe, AGENTS[agent])) / f"{agent}_h{headway:.2f}_s{seed}.pt"


def seed_checkpoints(agent: str, headway: float, recipe: str = PAPER_RECIPE) -> dict[int, Path]:
    """Training seed -> its checkpoint, for every seed trained for ``headway``."""
    out = {}
    folder = seed_dir(run_recipe(recipe, AGENTS[agent]))
    for path in folder.glob(f"{agent}_h{headway:.2f}_s*.pt"):
        seed = path.stem.rsplit("_s", 1)[1]
        if seed.isdigit():
            out[int(seed)] = path
    return dict(sorted(out.items()))
